"""Peer baselines: four general-purpose optimisers on the swarms' waypoint encoding.

``cma-es`` (pycma's ``CMAEvolutionStrategy``), ``ngopt`` (Nevergrad's
``NGOpt``), ``pyswarms`` (PySwarms' ``GlobalBestPSO``) and ``de``
(``scipy.optimize.differential_evolution``): the optimisers a reviewer would
try instead of the toolkit's planners, each run with its library's
documented defaults on the same problem the swarms of :mod:`solvers.pso`
solve. The libraries are the optional extra ``peers``
(``pip install "trajopt_sat[peers]"``; scipy is a core dependency), imported
only when a peer plans; a peer whose library is missing raises
:class:`MissingExtraError` naming the extra when it is constructed.

Encoding (shared with the swarms)
---------------------------------
A candidate is the team's waypoints ``(U, J, 2)`` m flattened to a vector of
``N = 2 U J`` numbers, waypoint ``j`` due at step
:func:`solvers.waypoints.waypoint_steps` ``(K, waypoint_every)[j]``; it is
flown into a flyable plan by :func:`solvers.waypoints.repair_geometric`
(constant speed, turn rate clipped, kept in the region), exactly as a
particle of ``pso`` / ``mpso`` is. Every candidate is scored by the
evaluator on the problem's score sets (:meth:`PlanningProblem.score_positions`,
the mean over the sets, as the swarms' global best is), in batches of a
generation; the optimisers maximise that score. The bounds of every
coordinate are the region's (``scenario.bounds``).

Start
-----
The pattern plans of the option ``patterns`` (default ``("ladder",
"trail")``, the starts ``mpso-nlp`` ranks for its refinement; a pattern that
does not apply to the scenario is skipped) and a ``warm_start`` when given
are scored on the score sets; the best is the optimiser's start (its
positions at the waypoint steps: CMA-ES's and NGOpt's initial mean, the
first member of the PySwarms swarm and of the DE population) and the first
best plan, so a peer never returns a plan scoring below its start on the
score sets. The rest of the PySwarms swarm and of the DE population are the
swarms' random initial particles (:func:`solvers.pso.initial_swarm`,
flyable random walks from the UAVs' starts), not points drawn uniformly in
the region.

Budget
------
A peer checks the :class:`~trajopt_sat.planning.Budget`'s seconds and
evaluations (plans x score sets) before every batch it scores, so it stops
at the first limit passed, overshooting it by at most one chunk of
:attr:`Search.chunk` plans (the patterns of the start are not
interrupted: the trail pattern takes ~5 s on this 2-core machine), and
returns the best plan scored so far with TIME_LIMIT or EVALUATION_LIMIT;
``Budget(iterations=...)`` caps the library's own iteration count (a
generation of CMA-ES and DE, a swarm iteration of PySwarms, a batch of
``num_workers`` candidates of NGOpt) and stops it with MAX_ITERATIONS. A
library that stops by its own rule (CMA-ES's and DE's convergence tests)
returns SUCCESS. Without a budget a peer runs to its library's own limits,
which can take hours: give it ``Budget(seconds=...)``.

Randomness
----------
Every draw comes from ``rng``: scipy takes the Generator; pycma and PySwarms
draw from numpy's global random state, which a peer seeds from ``rng`` for
the length of the call and restores afterwards; Nevergrad draws from its
parametrisation's ``random_state``, seeded from ``rng``. With a budget of
evaluations or iterations one seed gives one plan for all four. With a
budget of seconds the plan depends on how many batches fit in the time,
and NGOpt's choice of algorithm depends on the number of candidates it is
told to expect, which is then estimated from the measured time of a batch.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from trajopt_sat.paths import Path, Plan
from trajopt_sat.planning import (Planner, PlanningProblem, PlanResult, Status, Termination, get_planner,
                                  nonnegative, positive_int)

from .pso import initial_swarm
from .waypoints import repair_geometric, waypoint_steps

#: the extra that installs the peers' libraries
EXTRA = "peers"


class MissingExtraError(ImportError, ValueError):
    """A peer's library is not installed (an ImportError, and a ValueError for the command line)."""


def require(module: str, planner: str, package: str) -> None:
    """Raise :class:`MissingExtraError` naming the extra unless ``module`` is importable."""
    if importlib.util.find_spec(module) is None:
        raise MissingExtraError(f"planner {planner!r} needs the package {package!r} (module {module!r}), which is "
                                f"not installed: install the optional extra with pip install 'trajopt_sat[{EXTRA}]'")


class _Spent(Exception):
    """Raised inside a library's loop when the budget is spent: carries the status."""

    def __init__(self, status: Status) -> None:
        super().__init__(status.value)
        self.status = status


@contextlib.contextmanager
def global_numpy_seed(seed: int):
    """Seed numpy's global random state with ``seed`` for the block; restore the caller's state after it."""
    saved = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(saved)


def one_blas_thread():
    """A context limiting BLAS to one thread (threadpoolctl; a no-op without it).

    pycma decomposes its N x N covariance (``numpy.linalg.eigh``) every few
    generations: with OpenBLAS's threads competing for a loaded 2-core
    machine one 160 x 160 decomposition was measured at 0.79 s, on one
    thread at 0.011 s.
    """
    try:
        from threadpoolctl import threadpool_limits  # noqa: PLC0415 - part of the peers extra
    except ModuleNotFoundError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


# ---------------------------------------------------------------------------
# the objective every library sees


class Search:
    """The evaluator on flattened waypoint vectors, with the budget and the best plan so far.

    problem : the planning problem (scored on its score sets); every : steps
    between waypoints; termination : the running budget; progress : called
    as ``progress(batches, best_score)`` after every batch. ``dim`` is ``N =
    2 U J``, ``lower`` / ``upper`` (N,) m the region's bounds per coordinate.
    A batch is scored in chunks of ``chunk`` plans, the budget checked before
    each (a DE generation holds thousands of plans).
    """

    chunk = 128

    def __init__(self, problem: PlanningProblem, every: int, termination: Termination,
                 progress: Callable[[int, float], None] | None = None) -> None:
        sc = problem.scenario
        self.problem, self.termination, self.progress, self.every = problem, termination, progress, int(every)
        self.steps = waypoint_steps(sc.n_steps, every)
        self.shape = (len(sc.vehicles), self.steps.size, 2)
        self.dim = int(np.prod(self.shape))
        xmin, xmax, ymin, ymax = sc.bounds
        self.lower = np.tile([xmin, ymin], self.dim // 2).astype(float)
        self.upper = np.tile([xmax, ymax], self.dim // 2).astype(float)
        self.evaluations = 0
        self.batches = 0
        self.batch_seconds = math.nan  # wall time of the last batch scored, s
        self.best_score = -math.inf
        self.best_plan: Plan | None = None
        self.history: list[float] = []

    def encode(self, plan: Plan) -> np.ndarray:
        """(N,) the plan's positions at the waypoint steps."""
        return np.asarray(plan.positions, dtype=float)[:, self.steps].reshape(-1)

    def decode(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (B, U, K, 2) m and headings (B, U, K) rad of the flown candidates X (B, N)."""
        wps = np.asarray(X, dtype=float).reshape((-1,) + self.shape)
        return repair_geometric(self.problem.scenario, wps, self.steps)

    def spend(self, n: int) -> None:
        self.evaluations += n
        self.termination.spend(n)

    def start(self, plan: Plan, score: float) -> None:
        """Record the start plan (already scored on the score sets) as the first best."""
        self.best_score, self.best_plan = float(score), plan
        self.history.append(self.best_score)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Scores (B,) of the candidates X (B, N); raises :class:`_Spent` when the budget is spent."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        t0 = time.perf_counter()
        scores = np.concatenate([self._score(X[i:i + self.chunk]) for i in range(0, X.shape[0], self.chunk)])
        self.batches += 1
        self.batch_seconds = time.perf_counter() - t0
        if self.progress is not None:
            self.progress(self.batches, self.best_score)
        return scores

    def _score(self, X: np.ndarray) -> np.ndarray:
        stop = self.termination.reason()
        if stop is not None:
            raise _Spent(stop)
        pos, head = self.decode(X)
        self.spend(X.shape[0] * len(self.problem.score_sets))
        scores = self.problem.score_positions(pos)
        b = int(np.argmax(scores))
        if scores[b] > self.best_score:
            sc = self.problem.scenario
            self.best_score = float(scores[b])
            self.best_plan = Plan(tuple(Path(sc.times, pos[b, u], head[b, u]) for u in range(self.shape[0])),
                                  sc.team.names)
        self.history.append(self.best_score)
        return scores


# ---------------------------------------------------------------------------
# the base class


@dataclass(frozen=True)
class PeerOptions:
    """Options every peer has.

    waypoint_every : steps between waypoints (the swarms' encoding, 6 by
        default as ``pso``); patterns : pattern planners whose best plan on
        the score sets is the start (a name or a ``(name, options)`` pair);
    iterations : cap on the library's own iterations (None: the library's
        default limit).
    """

    waypoint_every: int = 6
    patterns: tuple = ("ladder", "trail")
    iterations: int | None = None


class PeerPlanner(Planner):
    """A general-purpose optimiser on the swarms' waypoint encoding (see the module docstring)."""

    takes_warm_start = True
    anytime = True
    Options = PeerOptions
    #: (module, PyPI package) the planner imports
    library: tuple[str, str] = ("", "")

    def __init__(self, **options: Any) -> None:
        require(self.library[0], self.name, self.library[1])
        super().__init__(**options)

    def _validate(self, o) -> None:
        positive_int("waypoint_every", o.waypoint_every)
        if o.iterations is not None:
            positive_int("iterations", o.iterations)
        self.pattern_planners()

    def pattern_planners(self) -> list[tuple[str, Planner]]:
        """The ``patterns`` option as ``(label, planner)`` pairs (ValueError naming a bad entry)."""
        p = self.options.patterns
        out = []
        for e in ((p,) if isinstance(p, str) else tuple(p or ())):
            pair = isinstance(e, (tuple, list)) and len(e) == 2
            name, opts = (e, {}) if isinstance(e, str) else (tuple(e) if pair else (e, None))
            if not isinstance(name, str) or not isinstance(opts, dict):
                raise ValueError(f"option patterns: each entry must be a planner name or a (name, options) pair, "
                                 f"got {e!r}")
            planner = get_planner(name, **opts)
            if not planner.is_pattern:
                raise ValueError(f"option patterns: {name!r} is not a pattern planner")
            out.append((name if not opts else f"{name}{opts}", planner))
        return out

    def iteration_cap(self, termination: Termination, default: int | None) -> int | None:
        """The iterations the library may run: the option, else ``default``, capped by the budget."""
        own = self.options.iterations if self.options.iterations is not None else default
        b = termination.budget.iterations
        return b if own is None else (own if b is None else min(own, int(b)))

    def _start(self, problem: PlanningProblem, rng, warm_start: Plan | None, search: Search) -> str:
        """Score the patterns (and the warm start) on the score sets; the best becomes the start."""
        cands: list[tuple[str, Plan, float]] = []
        if warm_start is not None:
            search.spend(len(problem.score_sets))
            cands.append(("warm_start", warm_start, problem.score_plan(warm_start)))
        for label, planner in self.pattern_planners():
            before = search.termination.evaluations
            try:  # the pattern's own scoring (the trail pattern ranks its variants) is spent from the budget
                res = planner.plan(problem, rng=rng, termination=search.termination)
            except ValueError:  # the pattern does not apply to this scenario (e.g. no trails)
                continue
            search.evaluations += search.termination.evaluations - before
            search.spend(len(problem.score_sets))  # its score on the score sets
            cands.append((label, res.plan, res.score))
        if not cands:
            raise ValueError(f"planner {self.name!r}: no start: give a warm_start or patterns that apply to "
                             f"scenario {problem.scenario.name!r} (option patterns={self.options.patterns!r})")
        label, plan, score = max(cands, key=lambda c: c[2])
        search.start(plan, score)
        return label

    def _plan(self, problem: PlanningProblem, *, rng, warm_start: Plan | None, initial, termination: Termination,
              progress) -> PlanResult:
        t0 = time.perf_counter()
        sc = problem.scenario
        for v in sc.vehicles:
            v.check_start(sc.bounds)
        if warm_start is not None and np.asarray(warm_start.positions).shape != (len(sc.vehicles), sc.n_steps, 2):
            raise ValueError(f"warm start has positions of shape {np.asarray(warm_start.positions).shape}; the "
                             f"problem grid needs ({len(sc.vehicles)}, {sc.n_steps}, 2)")
        search = Search(problem, self.options.waypoint_every, termination, progress)
        gen = np.random.default_rng(rng)
        start = self._start(problem, gen, warm_start, search)
        x0 = np.clip(search.encode(search.best_plan), search.lower, search.upper)
        extra: dict = {}
        try:
            if termination.reason() is not None:  # the start spent the budget
                raise _Spent(termination.reason())
            with one_blas_thread():
                status = self._search(search, x0, gen, termination, extra)
        except _Spent as spent:
            status = spent.status
        return self._finish(self.name, problem, search.best_plan, status, search.history, t0, search.evaluations,
                            search.batches, start=start, dimension=search.dim, **extra)

    def _search(self, search: Search, x0: np.ndarray, gen: np.random.Generator, termination: Termination,
                extra: dict) -> Status:  # pragma: no cover - overridden
        """Run the library from ``x0``; return the status when it stops by itself (``extra``: its statistics)."""
        raise NotImplementedError

    @staticmethod
    def seed_of(gen: np.random.Generator) -> int:
        """A positive 31-bit seed drawn from ``gen`` (for a library that takes an integer seed)."""
        return int(gen.integers(1, 2**31 - 1))


def initial_population(search: Search, size: int, x0: np.ndarray, gen: np.random.Generator) -> np.ndarray:
    """(size, N): the swarms' random initial particles (:func:`solvers.pso.initial_swarm`), ``x0`` first."""
    pop = initial_swarm(search.problem.scenario, size, gen, waypoint_every=search.every).reshape(size, -1)
    pop[0] = x0
    return np.clip(pop, search.lower, search.upper)


# ---------------------------------------------------------------------------
# the four peers


@dataclass(frozen=True)
class CMAOptions(PeerOptions):
    """``cma-es``: sigma0, CMA-ES's initial step size in metres (3 km: about a footprint radius)."""

    sigma0: float = 3000.0


class CMAESPlanner(PeerPlanner):
    """CMA-ES (pycma) from the best pattern plan, σ₀ = ``sigma0`` m, pycma's default options otherwise.

    Defaults kept: the population size ``4 + floor(3 ln N)`` (19 for the
    160 coordinates of two UAVs at 120 samples/h), the recombination
    weights, the step-size and covariance adaptation, the termination
    tests (``tolfun``, ``tolx``, ... ; a stop by one of them is SUCCESS),
    the default maximum of iterations; the bounds are the region's,
    handled by pycma's default ``BoundTransform``. Choices: ``sigma0`` (the
    initial standard deviation of every coordinate, 3 km by default: about
    one sensor footprint radius (park 3.2 km, Chapter 3 2.1 km typical and
    2.6 km at most; the distance flown between waypoints is 4.0 and 9.3 km), so the first
    generations move passes onto other targets while staying near the
    start, which is far better than a random plan; pycma's advice of a
    quarter of the search range, ~25 km here, samples random-looking plans),
    the seed from ``rng`` and no output (``verbose=-9``, ``verb_log=0``: pycma
    writes ``outcmaes/`` files by default).
    """

    name = "cma-es"
    Options = CMAOptions
    iteration_unit = "generation"
    library = ("cma", "cma")

    def _validate(self, o) -> None:
        super()._validate(o)
        if not (nonnegative("sigma0", o.sigma0) > 0):
            raise ValueError(f"option sigma0 must be a positive length in metres, got {o.sigma0!r}")

    def _search(self, search, x0, gen, termination, extra):
        import cma  # noqa: PLC0415 - the optional extra

        opts = {"bounds": [search.lower.tolist(), search.upper.tolist()], "seed": self.seed_of(gen),
                "verbose": -9, "verb_log": 0, "verb_disp": 0}
        cap = self.iteration_cap(termination, None)
        if cap is not None:
            opts["maxiter"] = cap
        with global_numpy_seed(opts["seed"]):
            es = cma.CMAEvolutionStrategy(x0, float(self.options.sigma0), opts)
            extra["popsize"] = int(es.popsize)
            while not es.stop():
                X = es.ask()
                es.tell(X, (-search(np.asarray(X))).tolist())
        why = es.stop()
        extra.update(stop=",".join(sorted(why)), sigma=float(es.sigma))
        return Status.MAX_ITERATIONS if "maxiter" in why else Status.SUCCESS


@dataclass(frozen=True)
class NGOptOptions(PeerOptions):
    """``ngopt``: sigma (m), the parametrisation's mutation scale; num_workers, candidates per batch
    (None: CMA-ES's default population size for the dimension)."""

    sigma: float = 3000.0
    num_workers: int | None = None


class NGOptPlanner(PeerPlanner):
    """Nevergrad's NGOpt (its algorithm selector) from the best pattern plan.

    The parametrisation is an ``ng.p.Array`` initialised at the start, with
    the region as bounds (Nevergrad's default ``bouncing``) and a mutation
    scale ``sigma`` (3 km, as CMA-ES's σ₀); NGOpt chooses its algorithm
    from the dimension, the bounds, ``num_workers`` and ``budget``, with its
    defaults throughout. Choices: candidates are asked and scored in
    batches of ``num_workers`` (default ``4 + floor(3 ln N)``, CMA-ES's
    population; the evaluator scores a batch ~15 times faster per plan than
    one plan at a time, and NGOpt then picks parallel-capable algorithms);
    ``budget`` (the candidates NGOpt plans for) is the budget's evaluations
    over the score sets, else ``iterations`` batches, else the seconds left
    over the measured time of one batch (a batch of copies of the start,
    scored first; wall-time dependent: a budget of seconds alone does not
    give one plan per seed); with none of these, 100 batches. It keeps
    asking past its budget while the call's budget lasts.
    """

    name = "ngopt"
    Options = NGOptOptions
    iteration_unit = "batch of num_workers candidates"
    library = ("nevergrad", "nevergrad")

    def _validate(self, o) -> None:
        super()._validate(o)
        if not (nonnegative("sigma", o.sigma) > 0):
            raise ValueError(f"option sigma must be a positive length in metres, got {o.sigma!r}")
        if o.num_workers is not None:
            positive_int("num_workers", o.num_workers)

    def workers(self, dim: int) -> int:
        w = self.options.num_workers
        return int(w) if w is not None else 4 + int(3 * math.log(dim))

    def planned_candidates(self, search: Search, workers: int, termination: Termination) -> int:
        """NGOpt's ``budget``: evaluations, else iterations, else seconds at the first batch's pace."""
        S = len(search.problem.score_sets)
        cap = self.iteration_cap(termination, None)
        if termination.budget.evaluations is not None:
            n = int(termination.remaining_evaluations()) // S
            return max(workers, n if cap is None else min(n, cap * workers))
        if cap is not None:
            return cap * workers
        if termination.budget.seconds is not None:
            return max(workers, int(termination.remaining_seconds() / search.batch_seconds * workers))
        return 100 * workers

    def _search(self, search, x0, gen, termination, extra):
        import nevergrad as ng  # noqa: PLC0415 - the optional extra

        w = self.workers(search.dim)
        seed = self.seed_of(gen)
        cap = self.iteration_cap(termination, None)
        if termination.budget.evaluations is None and cap is None and termination.budget.seconds is not None:
            search(np.repeat(x0[None], w, axis=0))  # times one batch, for the budget NGOpt plans for
        budget = self.planned_candidates(search, w, termination)
        unlimited = termination.budget.seconds is None and termination.budget.evaluations is None
        done = 0
        with global_numpy_seed(seed):
            param = ng.p.Array(init=x0, lower=search.lower, upper=search.upper).set_mutation(
                sigma=float(self.options.sigma))
            param.random_state = np.random.RandomState(seed)
            opt = ng.optimizers.NGOpt(parametrization=param, budget=budget, num_workers=w)
            extra.update(num_workers=w, ngopt_budget=budget, algorithm=_ngopt_choice(opt))
            while (cap is None or done < cap) and not (unlimited and cap is None and opt.num_tell >= budget):
                cands = [opt.ask() for _ in range(w)]
                scores = search(np.array([c.value for c in cands]))
                for c, s in zip(cands, scores):
                    opt.tell(c, -float(s))
                done += 1
        return Status.MAX_ITERATIONS if cap is not None and done >= cap else Status.SUCCESS


def _ngopt_choice(opt) -> str:
    """The name of the algorithm NGOpt chose (its ``optim``, followed through nested selectors)."""
    inner = opt
    for _ in range(10):
        nxt = getattr(inner, "optim", None)
        if nxt is None or nxt is inner:
            break
        inner = nxt
    return type(inner).__name__ if inner is not opt else type(opt).__name__


@dataclass(frozen=True)
class PySwarmsOptions(PeerOptions):
    """``pyswarms``: particles, c1, c2, w (PySwarms has no defaults for them: its documentation's values)."""

    particles: int = 32
    c1: float = 0.5
    c2: float = 0.3
    w: float = 0.9


class PySwarmsPlanner(PeerPlanner):
    """PySwarms' ``GlobalBestPSO`` from the best pattern plan (particle 0) and the swarms' random particles.

    PySwarms has no default for the swarm size or the coefficients: ``c1 =
    0.5``, ``c2 = 0.3``, ``w = 0.9`` are the values of its documentation's
    basic example, ``particles = 32`` the size of the solver comparison's
    small swarms. Defaults kept: the star topology, the velocity handler
    (``unmodified``), no velocity clamp, no ``ftol``, the initial
    velocities. Choices: the bounds are the region's with
    ``bh_strategy="nearest"`` (its default ``periodic`` wraps a waypoint to
    the far side of the region, which the repair then flies across), the
    initial swarm is the swarms' (:func:`initial_population`), 1,000
    iterations when nothing else limits it (``iters`` has no default), and
    PySwarms' reporter is kept from configuring the root logger and writing
    ``report.log`` in the working directory (its ``LOG_CFG`` hook).
    """

    name = "pyswarms"
    Options = PySwarmsOptions
    iteration_unit = "swarm iteration"
    library = ("pyswarms", "pyswarms")

    def _validate(self, o) -> None:
        super()._validate(o)
        positive_int("particles", o.particles)
        for k in ("c1", "c2", "w"):
            nonnegative(k, getattr(o, k))

    def _search(self, search, x0, gen, termination, extra):
        o = self.options
        init = initial_population(search, o.particles, x0, gen)
        iters = self.iteration_cap(termination, 1000)
        extra["particles"] = int(o.particles)
        with global_numpy_seed(self.seed_of(gen)), _quiet_pyswarms_logging():
            from pyswarms.single.global_best import GlobalBestPSO  # noqa: PLC0415 - the optional extra

            opt = GlobalBestPSO(o.particles, search.dim, {"c1": float(o.c1), "c2": float(o.c2), "w": float(o.w)},
                                bounds=(search.lower, search.upper), bh_strategy="nearest", init_pos=init)
            opt.optimize(lambda X: -search(X), iters, verbose=False)
        return Status.MAX_ITERATIONS


@contextlib.contextmanager
def _quiet_pyswarms_logging():
    """Point PySwarms' ``LOG_CFG`` at an incremental logging config (no handler, no report.log) for the block."""
    import os  # noqa: PLC0415
    import tempfile  # noqa: PLC0415

    with tempfile.TemporaryDirectory() as d:
        cfg = os.path.join(d, "log.yaml")
        with open(cfg, "w") as f:
            f.write("version: 1\nincremental: true\n")
        old = os.environ.get("LOG_CFG")
        os.environ["LOG_CFG"] = cfg
        try:
            yield
        finally:
            if old is None:
                os.environ.pop("LOG_CFG", None)
            else:
                os.environ["LOG_CFG"] = old


@dataclass(frozen=True)
class DEOptions(PeerOptions):
    """``de``: popsize, scipy's population multiplier (15, its default: 15 N members)."""

    popsize: int = 15


class DEPlanner(PeerPlanner):
    """scipy's ``differential_evolution`` from the best pattern plan (the population's first member).

    Defaults kept: ``strategy="best1bin"``, ``popsize=15`` (15 N = 2,400
    members for 160 coordinates), ``mutation=(0.5, 1)``,
    ``recombination=0.7``, ``tol=0.01``, ``atol=0``, ``maxiter=1000`` (a
    stop by its convergence test is SUCCESS). Choices: the bounds are the
    region's; the initial population is the swarms' random particles with
    the start first (:func:`initial_population`; scipy's default Latin
    hypercube over the region gives random zig-zags); ``vectorized=True``
    with ``updating="deferred"`` so a generation is one batch for the
    evaluator; ``polish=False`` (the default L-BFGS-B polish takes
    finite-difference gradients of a piecewise-constant score: N + 1 plans
    a gradient, and no move); the Generator from ``rng``.
    """

    name = "de"
    Options = DEOptions
    iteration_unit = "generation"
    library = ("scipy", "scipy")

    def _validate(self, o) -> None:
        super()._validate(o)
        positive_int("popsize", o.popsize)

    def _search(self, search, x0, gen, termination, extra):
        from scipy.optimize import differential_evolution  # noqa: PLC0415

        size = int(self.options.popsize) * search.dim
        init = initial_population(search, size, x0, gen)
        maxiter = self.iteration_cap(termination, 1000)
        extra["population"] = size
        res = differential_evolution(lambda X: -search(X.T), list(zip(search.lower, search.upper)), maxiter=maxiter,
                                     popsize=int(self.options.popsize), init=init, rng=gen, polish=False,
                                     vectorized=True, updating="deferred")
        extra["message"] = str(res.message)
        return Status.MAX_ITERATIONS if res.nit >= maxiter else Status.SUCCESS


__all__ = ["EXTRA", "MissingExtraError", "require", "Search", "PeerOptions", "PeerPlanner", "initial_population",
           "global_numpy_seed", "CMAESPlanner", "NGOptPlanner", "PySwarmsPlanner", "DEPlanner"]
