"""The planning contract: one problem type, one result type, one budget, one registry.

Every planner of the toolkit (the built-in ones in :mod:`solvers`, and any
third-party one) is a subclass of :class:`Planner`:

* it is constructed with its options (validated: an unknown option raises
  :class:`UnknownOptionError` naming it, a bad value a ValueError naming the
  option and the value);
* it declares what it can do as class attributes (:attr:`Planner.uses_guide_sets`,
  :attr:`~Planner.takes_warm_start`, :attr:`~Planner.takes_initial_swarm`,
  :attr:`~Planner.anytime`, :attr:`~Planner.is_pattern`,
  :attr:`~Planner.iteration_unit`), so callers ask the planner instead of
  keeping lists of names or probing signatures;
* it is called as ``planner.plan(problem, rng=..., warm_start=..., initial=...,
  budget=..., progress=...)`` and returns a :class:`PlanResult`: the best
  flyable plan (also on failure), a canonical :class:`Status`, the score
  history scored by the evaluator (:func:`trajopt_sat.evaluation.score_batch`,
  never a planner's own surrogate) and :class:`SolveStats`.

A :class:`Budget` (iterations, seconds, evaluations) is passed in, as OMPL
passes a termination condition to ``Planner::solve``; the planner stops at
whichever limit comes first and says which in its status. The budget comes
on top of the planner's own options: ``Budget(iterations=...)`` caps the
iterations an option sets, it never raises them.

Registry. Planners are found by name through the package entry-point group
``trajopt_sat.planners`` (``name = "module:Class"``), so a planner installed
by another package is found like a built-in one, and :func:`register` adds a
class at run time (a notebook, a test). This module imports nothing of
:mod:`solvers`: the built-in planners are loaded through their entry points,
on demand.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field, fields
from importlib import metadata
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from .evaluation import G1_OBJECTIVE, Objective, score_batch
from .scenario import Scenario
from .targets import TargetSet
from .paths import Path, Plan, check_plan, plan_on_grid
from .steering import steer_to_waypoints

#: the entry-point group planners register under
ENTRY_POINT_GROUP = "trajopt_sat.planners"


class Status(str, enum.Enum):
    """Canonical planner statuses."""

    SUCCESS = "success"  # converged / finished its budget normally
    MAX_ITERATIONS = "max_iterations"  # stopped at the iteration limit without meeting a tolerance
    TIME_LIMIT = "time_limit"
    EVALUATION_LIMIT = "evaluation_limit"  # stopped at the budget's evaluator calls
    NOT_IMPROVED = "not_improved"  # a local solve did not beat its warm start; the warm start is returned
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"

    @property
    def ok(self) -> bool:
        return self in (Status.SUCCESS, Status.MAX_ITERATIONS, Status.TIME_LIMIT, Status.EVALUATION_LIMIT,
                        Status.NOT_IMPROVED)


class UnknownOptionError(TypeError, ValueError):
    """An option a planner does not know (a TypeError, and a ValueError for CLI handling)."""


@dataclass(frozen=True)
class SolveStats:
    planner: str
    wall_time: float
    evaluations: int
    iterations: int
    extra: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------
# budget


@dataclass(frozen=True)
class Budget:
    """Limits of one planning call; ``None`` is no limit.

    iterations : the planner's own iterations (what one is:
        :attr:`Planner.iteration_unit`), capping the count its options set;
    seconds : wall time from the start of :meth:`Planner.plan`;
    evaluations : evaluator calls, counted as plans scored on one target set.

    A planner checks the seconds and evaluations between its steps (an
    iteration of a swarm, a recorded iterate of an NLP solve, a round of a
    polish), so it may overshoot them by one step; when a limit stops it,
    its status says which (TIME_LIMIT, EVALUATION_LIMIT, MAX_ITERATIONS).
    """

    iterations: int | None = None
    seconds: float | None = None
    evaluations: int | None = None

    def __post_init__(self) -> None:
        for name in ("iterations", "evaluations"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0):
                raise ValueError(f"budget {name} must be an integer >= 0 or None, got {v!r}")
        v = self.seconds
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating))
                              or not v > 0 or math.isnan(float(v))):
            raise ValueError(f"budget seconds must be a positive number or None, got {v!r}")

    @property
    def unlimited(self) -> bool:
        return self.iterations is None and self.seconds is None and self.evaluations is None

    def start(self) -> "Termination":
        """A running budget starting now."""
        return Termination(self)


class Termination:
    """A running :class:`Budget`: the clock and the evaluations spent so far.

    One object is shared by the stages of a composite planner (a swarm, then
    a refinement, then a polish), so the seconds and the evaluations are the
    whole call's.
    """

    def __init__(self, budget: Budget | None = None) -> None:
        self.budget = budget if budget is not None else Budget()
        self.t0 = time.perf_counter()
        self.evaluations = 0

    def spend(self, evaluations: int) -> None:
        """Count ``evaluations`` evaluator calls (plans scored on one target set)."""
        self.evaluations += int(evaluations)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def remaining_seconds(self) -> float:
        s = self.budget.seconds
        return math.inf if s is None else float(s) - self.elapsed()

    @property
    def deadline(self) -> float | None:
        """The ``time.perf_counter()`` instant the budget's seconds run out (None: no time limit)."""
        s = self.budget.seconds
        return None if s is None else self.t0 + float(s)

    def remaining_evaluations(self) -> float:
        e = self.budget.evaluations
        return math.inf if e is None else float(e - self.evaluations)

    def iterations(self, default: int) -> int:
        """``default`` (the planner's option) capped by the budget's iterations."""
        b = self.budget.iterations
        return int(default) if b is None else min(int(default), int(b))

    def reason(self) -> Status | None:
        """Why the budget is exhausted (TIME_LIMIT or EVALUATION_LIMIT), or None while it is not."""
        if self.budget.seconds is not None and self.elapsed() >= self.budget.seconds:
            return Status.TIME_LIMIT
        if self.budget.evaluations is not None and self.evaluations >= self.budget.evaluations:
            return Status.EVALUATION_LIMIT
        return None

    @property
    def exhausted(self) -> bool:
        return self.reason() is not None


# ---------------------------------------------------------------------------
# problem and result


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """What to plan (immutable).

    scenario : the mission, on the time grid the planner works on (e.g.
        120 samples/h while optimising).
    guide_sets : target sets a planner may use to *generate* paths (the
        modified PSO's attraction, NLP surrogates).
    score_sets : target sets used to *score* candidates with the evaluator;
        must be different samples from the guide sets (the seed: guiding
        and scoring with the same sample over-fits).
    objective : the value maximised (G / G_s or CDP).
    seed : common-random-number seed of the evaluator's detection draws.
    """

    scenario: Scenario
    guide_sets: tuple[TargetSet, ...]
    score_sets: tuple[TargetSet, ...]
    objective: Objective = G1_OBJECTIVE
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "guide_sets", tuple(self.guide_sets))
        object.__setattr__(self, "score_sets", tuple(self.score_sets))
        if not self.score_sets:
            raise ValueError("problem needs at least one score set")
        K = self.scenario.n_steps
        for name, sets in (("guide_sets", self.guide_sets), ("score_sets", self.score_sets)):
            for i, s in enumerate(sets):
                if s.n_steps != K:
                    raise ValueError(f"{name}[{i}] has {s.n_steps} steps, the scenario grid has {K}")
        for gi, g in enumerate(self.guide_sets):
            for si, s in enumerate(self.score_sets):
                if g is s or (g.n == s.n and np.array_equal(g.ids, s.ids) and np.array_equal(g.positions[0], s.positions[0])):
                    raise ValueError(
                        f"guide_sets[{gi}] is the same sample as score_sets[{si}]: guide and score targets must be "
                        "different samples (guiding and scoring with one sample over-fits the plan to it)")

    @classmethod
    def sample(cls, scenario: Scenario, *, n_targets: int = 500, n_guide: int = 3, n_score: int = 3,
               objective: Objective = G1_OBJECTIVE, seed: int = 0) -> "PlanningProblem":
        """The seed's scheme: ``n_guide`` + ``n_score`` independent sets of ``n_targets`` targets."""
        ss = np.random.SeedSequence(seed)
        children = ss.spawn(n_guide + n_score)
        sets = [scenario.sample_targets(n_targets, np.random.default_rng(c), id_offset=i * n_targets)
                for i, c in enumerate(children)]
        return cls(scenario, tuple(sets[:n_guide]), tuple(sets[n_guide:]), objective, seed)

    def for_planning(self) -> "PlanningProblem":
        """This problem on :meth:`Scenario.for_planning <trajopt_sat.scenario.Scenario.for_planning>`: the turn
        rates a planner plans with, ``(1 - turn_margin) * max_turn_rate`` (itself when the margin is 0)."""
        view = self.scenario.for_planning()
        if view is self.scenario:
            return self
        return PlanningProblem(view, self.guide_sets, self.score_sets, self.objective, self.seed)

    def score_positions(self, positions: np.ndarray, set_index: int | None = None) -> np.ndarray:
        """Evaluator scores (B,) of candidate positions (B, U, K, 2): mean over score sets, or one set."""
        need_info = self.objective.metric != "CDP"
        sets = self.score_sets if set_index is None else (self.score_sets[set_index],)
        tot = np.zeros(positions.shape[0])
        for s in sets:
            sc = score_batch(positions, self.scenario, s, objective=self.objective, seed=self.seed,
                             information=need_info)
            tot += sc.score(self.objective)
        return tot / len(sets)

    def score_plan(self, plan: Plan) -> float:
        return float(self.score_positions(plan.positions[None])[0])


@dataclass(frozen=True, eq=False)
class PlanResult:
    """What a planner returns (never written into its inputs).

    plan : the best flyable plan found (also on failure; at worst the warm
    start or the initial guess); score : its evaluator score on the
    problem's score sets; history : best score after each iteration
    (iteration 0 = the initial population/guess).
    """

    plan: Plan
    status: Status
    score: float
    history: tuple[float, ...]
    stats: SolveStats
    message: str = ""

    @property
    def success(self) -> bool:
        return self.status.ok


# ---------------------------------------------------------------------------
# planner


class Planner:
    """Base class of every planner: subclasses declare ``name``, an ``Options`` dataclass and their abilities.

    Subclasses implement :meth:`_plan`; :meth:`plan` checks the call
    against the declared abilities first (a warm start given to a planner
    that takes none is an error, not silently ignored) and starts the
    budget's clock.
    """

    name: ClassVar[str] = "planner"
    #: the planner draws paths toward the problem's guide sets (it needs ``n_guide >= 1``)
    uses_guide_sets: ClassVar[bool] = False
    #: ``plan(..., warm_start=PLAN)`` is used (as a particle, a start of a local ascent, ...)
    takes_warm_start: ClassVar[bool] = False
    #: ``plan(..., initial=SWARM)`` replaces the random initial swarm
    takes_initial_swarm: ClassVar[bool] = False
    #: stops at a budget's seconds or evaluations and returns the best plan found so far
    anytime: ClassVar[bool] = False
    #: builds its plan from the scenario alone (no search, no targets): usable as a start for others
    is_pattern: ClassVar[bool] = False
    #: what one of ``Budget.iterations`` is for this planner, singular ("swarm iteration"; None: it has none)
    iteration_unit: ClassVar[str | None] = None
    #: the plural of :attr:`iteration_unit` ("swarm iterations"); None: texts avoid the plural
    iteration_units: ClassVar[str | None] = None

    @dataclass(frozen=True)
    class Options:
        pass

    def __init__(self, **options: Any) -> None:
        known = {f.name for f in fields(self.Options)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise UnknownOptionError(
                f"planner {self.name!r}: unknown option(s) {unknown}; known options: {sorted(known)}")
        self.options = self.Options(**options)
        self._validate(self.options)

    def _validate(self, options) -> None:  # pragma: no cover - overridden
        pass

    @classmethod
    def abilities(cls) -> dict[str, Any]:
        """The declared abilities, by name."""
        return {k: getattr(cls, k) for k in ("uses_guide_sets", "takes_warm_start", "takes_initial_swarm",
                                             "anytime", "is_pattern", "iteration_unit", "iteration_units")}

    @classmethod
    def iterations_text(cls, n: int | None = None) -> str | None:
        """``n`` iterations in words ("1 swarm iteration", "3 swarm iterations"); without ``n``, what they count.

        Uses the declared singular and plural (:attr:`iteration_unit`,
        :attr:`iteration_units`); a planner that declares no plural gets a
        text without one ("3 x tour", "iterations, each one tour"). None
        when the planner has no iterations.
        """
        one, many = cls.iteration_unit, cls.iteration_units
        if one is None:
            return None
        if n is None:
            return many if many is not None else f"iterations, each one {one}"
        if n == 1:
            return f"1 {one}"
        return f"{n} {many}" if many is not None else f"{n} x {one}"

    def plan(self, problem: PlanningProblem, *, rng: np.random.Generator | int | None = None,
             warm_start: Plan | None = None, initial: np.ndarray | None = None, budget: Budget | None = None,
             progress: Callable[[int, float], None] | None = None,
             termination: Termination | None = None) -> PlanResult:
        """Plan ``problem``.

        rng : Generator or seed of every random draw (the same seed gives the same plan).
        warm_start : a flyable plan (planners with ``takes_warm_start``) on the problem's grid, or on one
            that nests in it (same start and end, one step a whole multiple of the other): it is resampled
            exactly (:func:`~trajopt_sat.paths.plan_on_grid`); another grid is a ValueError naming both.
        initial : an initial swarm (planners with ``takes_initial_swarm``; its shape is the planner's).
        budget : limits of this call (:class:`Budget`); ``termination`` instead shares a running one
            (a composite planner passes its own to its stages).
        progress : called as ``progress(iteration, best_score)``.
        """
        if not isinstance(problem, PlanningProblem):
            raise TypeError(f"planner {self.name!r}: problem must be a PlanningProblem, got {type(problem).__name__}")
        if warm_start is not None and not self.takes_warm_start:
            raise ValueError(f"planner {self.name!r} takes no warm start")
        if warm_start is not None and not isinstance(warm_start, Plan):
            raise TypeError(f"planner {self.name!r}: warm_start must be a trajopt_sat.paths.Plan on the problem's "
                            f"grid, got {type(warm_start).__name__}" + (
                                " (a heading array becomes one with Plan.from_headings(problem.scenario.vehicles, "
                                "headings, problem.scenario.dt))" if isinstance(warm_start, np.ndarray) else ""))
        if warm_start is not None:
            sc = problem.scenario
            warm_start = plan_on_grid(warm_start, sc.vehicles, sc.dt, sc.n_steps, float(sc.times[0]),
                                      what=f"planner {self.name!r}: the warm start", target="the problem")
        if initial is not None and not self.takes_initial_swarm:
            raise ValueError(f"planner {self.name!r} takes no initial swarm")
        if self.uses_guide_sets and not problem.guide_sets:
            raise ValueError(f"planner {self.name!r} needs guide target sets: the problem has none "
                             "(build it with PlanningProblem.sample(..., n_guide>=1))")
        if budget is not None and not isinstance(budget, Budget):
            raise TypeError(f"budget must be a Budget, got {type(budget).__name__}")
        if budget is not None and termination is not None:
            raise ValueError("give a budget or a running termination, not both")
        term = termination if termination is not None else Termination(budget)
        problem = problem.for_planning()
        if warm_start is not None:
            warm_start = _within_planning_limit(warm_start, problem.scenario)
        return self._plan(problem, rng=rng, warm_start=warm_start, initial=initial, termination=term,
                          progress=progress)

    def _plan(self, problem: PlanningProblem, *, rng, warm_start: Plan | None, initial, termination: Termination,
              progress) -> PlanResult:  # pragma: no cover - overridden
        raise NotImplementedError

    # helpers for subclasses -------------------------------------------------
    @staticmethod
    def _finish(name: str, problem: PlanningProblem, plan: Plan, status: Status, history: Sequence[float],
                t0: float, evaluations: int, iterations: int, message: str = "", **extra) -> PlanResult:
        feas = check_plan(plan, problem.scenario.vehicles, problem.scenario.bounds, tol=1e-6)
        if not feas.ok:
            raise AssertionError(f"planner {name!r} produced a plan that is not flyable: {feas.summary()}")
        score = problem.score_plan(plan)
        return PlanResult(plan=plan, status=status, score=score, history=tuple(float(h) for h in history),
                          stats=SolveStats(name, time.perf_counter() - t0, evaluations + 1, iterations, dict(extra)),
                          message=message)


def _within_planning_limit(plan: Plan, scenario: Scenario) -> Plan:
    """``plan`` if it is flyable at ``scenario``'s (planning) turn rates, else re-flown through its own samples.

    A warm start made at the full turn rate (an older plan file, a mission's
    previous plan re-steered from the vehicles' states) turns faster than
    the planning limit; :func:`~trajopt_sat.steering.steer_to_waypoints`
    flies it again through its samples, each due at its step, at the
    planning limit (flyable and inside the region by construction).
    """
    if plan.positions.shape[:2] != (len(scenario.vehicles), scenario.n_steps) or check_plan(
            plan, scenario.vehicles, scenario.bounds, tol=1e-6).ok:
        return plan  # a plan off the grid is the planner's to refuse, with its own message
    team = scenario.team
    K = scenario.n_steps
    H, P = steer_to_waypoints(team.starts, team.headings, plan.positions[:, 1:], np.arange(1, K), K,
                              speed=team.speeds, max_turn_rate=team.turn_rates, dt=scenario.dt,
                              bounds=scenario.bounds)
    return Plan(tuple(Path(plan.times, P[i], H[i]) for i in range(len(scenario.vehicles))), plan.names)


def option_value(text: str):
    """A planner option's value from text (``--option k=v``): an int, a float, true/false, none/null, or the text."""
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    return None if low in ("none", "null") else text


def positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"option {name} must be a positive integer, got {value!r}")
    return int(value)


def nonnegative_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"option {name} must be an integer >= 0, got {value!r}")
    return int(value)


def nonnegative(name: str, value: Any) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"option {name} must be a non-negative number, got {value!r}")
    return v


# ---------------------------------------------------------------------------
# registry

_REGISTERED: dict[str, type[Planner]] = {}  # added at run time by register()
_LOADED: dict[str, type[Planner]] = {}  # loaded from entry points


def register(cls: type[Planner]) -> type[Planner]:
    """Add a planner class at run time (usable as a decorator); its ``name`` must be new or its own."""
    if not (isinstance(cls, type) and issubclass(cls, Planner)):
        raise TypeError(f"register needs a Planner subclass, got {cls!r}")
    name = cls.name
    if not isinstance(name, str) or not name or name == Planner.name:
        raise ValueError(f"planner class {cls.__qualname__} needs its own name, got {name!r}")
    old = _REGISTERED.get(name) or _LOADED.get(name)
    if old is not None and old is not cls:
        raise ValueError(f"a planner named {name!r} is already registered ({old.__module__}.{old.__qualname__})")
    _REGISTERED[name] = cls
    return cls


def unregister(name: str) -> None:
    """Remove a planner added by :func:`register` (entry-point planners stay)."""
    _REGISTERED.pop(name, None)


def _entry_points() -> dict[str, metadata.EntryPoint]:
    eps: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        eps.setdefault(ep.name, ep)
    return eps


def available_planners() -> list[str]:
    """Names of every planner: the entry points' and the ones added by :func:`register`."""
    return sorted(set(_entry_points()) | set(_REGISTERED))


def planner_class(name: str) -> type[Planner]:
    """The planner class registered as ``name`` (ValueError naming the available ones when there is none)."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name in _LOADED:
        return _LOADED[name]
    eps = _entry_points()
    if name not in eps:
        avail = sorted(set(eps) | set(_REGISTERED))
        hint = "" if avail else (" (no planner is registered: install the package, e.g. `pip install -e .`, "
                                 f"so that its {ENTRY_POINT_GROUP!r} entry points exist)")
        raise ValueError(f"unknown planner {name!r}; available: {avail}{hint}")
    cls = eps[name].load()
    if not (isinstance(cls, type) and issubclass(cls, Planner)):
        raise TypeError(f"entry point {name!r} ({eps[name].value}) is not a Planner subclass")
    if cls.name != name:
        raise ValueError(f"entry point {name!r} ({eps[name].value}) loads a planner named {cls.name!r}")
    _LOADED[name] = cls
    return cls


def get_planner(name: str, **options: Any) -> Planner:
    """A planner by name, constructed with ``options``."""
    return planner_class(name)(**options)


def _source_digest(module_name: str) -> str:
    """SHA-256 (16 hex) of the ``*.py`` files of ``module_name``'s top-level package (or its one file)."""
    import hashlib
    import importlib.util
    from pathlib import Path

    top = module_name.split(".")[0]
    spec = importlib.util.find_spec(top)
    h = hashlib.sha256()
    if spec is None:
        h.update(f"{top}:missing".encode())
    elif spec.submodule_search_locations:
        for root in sorted(spec.submodule_search_locations):
            for f in sorted(Path(root).rglob("*.py")):
                h.update(f"{f.relative_to(root).as_posix()}\0".encode() + f.read_bytes())
    elif spec.origin and Path(spec.origin).is_file():
        h.update(Path(spec.origin).read_bytes())
    return h.hexdigest()[:16]


def planner_provenance(name: str) -> dict[str, str | None]:
    """Where the planner ``name`` comes from: its class, distribution, version and a digest of its source.

    ``{"planner", "class" ("module:QualName"), "distribution", "version",
    "code"}``; ``distribution`` and ``version`` are None for a planner added
    by :func:`register` (no entry point). ``code`` hashes the source files of
    the class's top-level package, so a result computed by another version of
    the planner is told apart (studies put this in their tasks' fingerprints).
    """
    cls = planner_class(name)
    ep = _entry_points().get(name) if name not in _REGISTERED else None
    dist = getattr(ep, "dist", None) if ep is not None else None
    return {"planner": name, "class": f"{cls.__module__}:{cls.__qualname__}",
            "distribution": None if dist is None else dist.metadata["Name"],
            "version": None if dist is None else dist.version,
            "code": _source_digest(cls.__module__)}


__all__ = ["ENTRY_POINT_GROUP", "Status", "UnknownOptionError", "SolveStats", "Budget", "Termination",
           "PlanningProblem", "PlanResult", "Planner", "positive_int", "nonnegative_int", "nonnegative",
           "register", "unregister", "available_planners", "planner_class", "get_planner", "planner_provenance"]
