"""The CasADi NLP as a path repairer and refiner, and the planners built on it.

* :func:`repair_positions` / :func:`repair_plan` -- the flyable team path
  nearest (least squares) to time-stamped waypoints: constant speed, bounded
  turn rate, inside the region, outside threats, from the start state. The
  NLP is separable over the UAVs and is solved one UAV at a time in
  stage-wise form (:mod:`solvers.nlp_repair`, FATROP), or as one team NLP.
* :func:`refine` -- a local ascent, from a flyable warm start, of a smooth
  surrogate of the problem's objective (CDP, or G with constant or decaying
  importance) over the problem's *guide* targets. The result is scored by
  the evaluator on the *score* sets and is never worse than the warm start:
  a solve that does not beat it returns the warm start with
  :attr:`Status.NOT_IMPROVED`.
* planners ``nlp-refine`` (a given warm start, or a ladder) and ``mpso-nlp``
  (the modified PSO with NLP repair, then refinement of its best particle).

The model (variables, constraints, surrogates, back ends) is in
:mod:`solvers.nlp_model`. Models are built once per scenario and settings
and reused from a :class:`~solvers.nlp_model.ModelCache` (per scenario
object), so repeated repairs in a PSO loop or a planner's later plans only
re-solve. Each planner owns its cache (``planner.models``); the functions
take one as ``models=`` and otherwise use :data:`DEFAULT_MODELS`.

Every returned path is re-integrated exactly from its headings with
:func:`trajopt_sat.paths.integrate_headings` (turns clipped to the limit
if rounding exceeded it) and checked with
:func:`trajopt_sat.paths.check_plan` at tolerance 1e-6.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np

from trajopt_sat.evaluation import Objective, kill_steps
from trajopt_sat.scenario import Scenario
from trajopt_sat.targets import TargetSet
from trajopt_sat.paths import Plan, Path, check_plan, integrate_headings
from trajopt_sat.steering import steer_to_waypoints

from trajopt_sat.planning import (Planner, PlanningProblem, PlanResult, Status, Termination, available_planners,
                                  get_planner, nonnegative_int, planner_class, positive_int)
from .nlp_model import OBJECTIVES, ModelCache, default_footprint_order, check_solver, starts_of, target_columns

#: the models built by :func:`repair_positions`, :func:`repair_plan` and :func:`refine` when they are not given
#: a cache (``models=None``); they live as long as their scenario object. Planners use their own
#: (``planner.models``).
DEFAULT_MODELS = ModelCache()

REPAIR_DEFAULTS: dict[str, Any] = {"expand": True, "mu_strategy": "adaptive", "max_iter": 300}


# ---------------------------------------------------------------------------
# start-state checks


def check_start_feasible(scenario: Scenario, *, ends: np.ndarray | None = None, end_radius: float | None = None) -> None:
    """Raise ValueError naming the vehicle when no flyable path can exist from its start.

    * a threat whose kill radius covers the start (active at t = 0);
    * a start heading into the region's edge closer than the turn allows:
      turning hard left and hard right both leave the region;
    * an end constraint farther than the vehicle can fly in the mission.
    """
    xmin, xmax, ymin, ymax = scenario.bounds
    K, dt = scenario.n_steps, scenario.dt
    for u, v in enumerate(scenario.vehicles):
        s = np.asarray(v.start, float)
        for i, th in enumerate(scenario.threats):
            if th.appears_at <= 0 and math.hypot(*(s - np.asarray(th.position))) < th.radius:
                raise ValueError(
                    f"vehicle {v.name!r} starts inside threat {i} at {th.position} m (radius {th.radius:g} m): "
                    "no path from that start avoids it")
        lim = v.max_turn_rate * dt
        n = min(K, int(math.ceil(math.pi / lim)) + 2)
        ok_any = False
        for sign in (1.0, -1.0):
            h = v.heading + sign * lim * np.arange(n)
            p = integrate_headings(s, h, v.speed, dt)
            tol = 1e-6 * v.speed * dt
            if np.all((p[:, 0] >= xmin - tol) & (p[:, 0] <= xmax + tol) & (p[:, 1] >= ymin - tol) & (p[:, 1] <= ymax + tol)):
                ok_any = True
                break
        if not ok_any:
            raise ValueError(
                f"vehicle {v.name!r} starts at {v.start} m heading {v.heading:.4g} rad toward the region's edge "
                f"closer than its turn radius {v.turn_radius:.4g} m allows (turn rate <= {v.max_turn_rate:.4g} rad/s): "
                "every turn leaves the region")
        if ends is not None:
            e = np.asarray(ends, float)[u]
            reach = v.speed * dt * (K - 1) + (end_radius or 0.0)
            d = float(math.hypot(*(e - s)))
            if d > reach:
                raise ValueError(
                    f"vehicle {v.name!r}: end point {tuple(e)} m is {d:.6g} m from its start, farther than it can fly "
                    f"in the mission ({reach:.6g} m): the end constraint is unreachable")


# ---------------------------------------------------------------------------
# exact re-integration


def make_flyable(scenario: Scenario, headings: np.ndarray, starts: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Re-integrate headings (U, K) exactly from the starts (turns clipped to the limit).

    Returns positions (U, K, 2) m, headings (U, K) rad and whether the result
    is flyable (check_plan at 1e-6, start included) and clear of every threat.
    """
    st = starts_of(scenario) if starts is None else np.asarray(starts, float)
    h = np.asarray(headings, float).copy()
    U, K = h.shape
    out_p = np.empty((U, K, 2))
    for u, v in enumerate(scenario.vehicles):
        lim = v.max_turn_rate * scenario.dt * (1 - 1e-9)
        d = np.clip(np.diff(h[u]), -lim, lim)
        h[u] = st[u, 2] + np.concatenate([[0.0], np.cumsum(d)])
        out_p[u] = integrate_headings(st[u, :2], h[u], v.speed, scenario.dt)
    plan = _plan(scenario, out_p, h)
    ok = check_plan(plan, scenario.vehicles, scenario.bounds, tol=1e-6).ok and _clear_of_threats(scenario, out_p)
    return out_p, h, ok


def random_flyable_positions(scenario: Scenario, n: int, rng: np.random.Generator, *, waypoints: int = 8
                             ) -> np.ndarray:
    """(n, U, K, 2) m random flyable team paths, e.g. to check how a surrogate ranks paths.

    Each UAV pursues ``waypoints`` random points scattered around a random
    centre with a random spread (5-50 % of the region's width), flown by
    :func:`trajopt_sat.steering.steer_to_waypoints` from its start state.
    """
    B, U, K, J = positive_int("n", n), len(scenario.vehicles), scenario.n_steps, waypoints
    steps = np.linspace(K / J, K - 1, J).astype(int)
    xmin, xmax, ymin, ymax = scenario.bounds
    c = rng.uniform([xmin, ymin], [xmax, ymax], size=(B, U, 1, 2))
    s = rng.uniform(0.05, 0.5, size=(B, U, 1, 1)) * (xmax - xmin)
    wps = np.clip(c + s * rng.uniform(-1, 1, size=(B, U, J, 2)), xmin, xmax)
    st = starts_of(scenario)
    _, P = steer_to_waypoints(np.tile(st[:, :2], (B, 1)), np.tile(st[:, 2], B), wps.reshape(B * U, J, 2), steps, K,
                              speed=np.tile(scenario.team.speeds, B),
                              max_turn_rate=np.tile(scenario.team.turn_rates, B),
                              dt=scenario.dt, bounds=scenario.bounds)
    return P.reshape(B, U, K, 2)


def perturbed_flyable_positions(scenario: Scenario, plan: Plan, n: int, scale: float, rng: np.random.Generator, *,
                                waypoint_every: int = 6, correlation: float = 3.0) -> np.ndarray:
    """(n, U, K, 2) m flyable team paths near ``plan``: small moves, the regime a local refiner works in.

    The plan's positions every ``waypoint_every`` steps are displaced by a
    smooth random field (independent Gaussian offsets smoothed along the
    path with a Gaussian kernel of ``correlation`` waypoints, rescaled to an
    RMS displacement of ``scale`` metres per UAV) and flown from the start
    state by :func:`trajopt_sat.steering.steer_to_waypoints`.
    """
    from .waypoints import repair_geometric, waypoint_steps

    B = positive_int("n", n)
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive distance in m, got {scale!r}")
    steps = waypoint_steps(scenario.n_steps, waypoint_every)
    base = np.asarray(plan.positions, float)[:, steps]  # (U, J, 2)
    U, J = base.shape[:2]
    noise = rng.standard_normal((B, U, J, 2))
    if correlation > 0:
        j = np.arange(J)
        ker = np.exp(-0.5 * ((j[:, None] - j[None, :]) / correlation) ** 2)
        noise = np.einsum("ij,bujc->buic", ker, noise)
    rms = np.sqrt((noise ** 2).sum(axis=-1).mean(axis=2, keepdims=True))[..., None]
    wps = base[None] + scale * noise / np.maximum(rms, 1e-12)
    xmin, xmax, ymin, ymax = scenario.bounds
    wps[..., 0] = np.clip(wps[..., 0], xmin, xmax)
    wps[..., 1] = np.clip(wps[..., 1], ymin, ymax)
    pos, _ = repair_geometric(scenario, wps, steps)
    return pos


def _clear_of_threats(scenario: Scenario, positions: np.ndarray) -> bool:
    """Whether paths (..., K, 2) m on the scenario's grid stay outside every kill radius while it is active.

    The evaluator's own test (:func:`trajopt_sat.evaluation.kill_steps`).
    """
    p = np.asarray(positions, float)
    K = p.shape[-2]
    ks, _ = kill_steps(p.reshape(-1, 1, K, 2), scenario, scenario.times)
    return bool(np.all(ks == K))


def _plan(scenario: Scenario, positions: np.ndarray, headings: np.ndarray) -> Plan:
    t = scenario.times
    return Plan(tuple(Path(t, positions[u], headings[u]) for u in range(len(scenario.vehicles))),
                scenario.team.names)


# ---------------------------------------------------------------------------
# repair


def _check_steps(scenario: Scenario, wp_steps) -> tuple[int, ...]:
    steps = np.asarray(wp_steps)
    K = scenario.n_steps
    if steps.ndim != 1 or steps.size < 1 or not np.all(np.mod(steps, 1) == 0):
        raise ValueError(f"wp_steps must be a 1-D array of integer step indices, got {wp_steps!r}")
    steps = steps.astype(int)
    if np.any(np.diff(steps) <= 0) or steps[0] < 1 or steps[-1] > K - 1:
        raise ValueError(f"wp_steps must increase strictly within 1..{K - 1}, got {steps.tolist()}")
    return tuple(int(s) for s in steps)


def repair_positions(scenario: Scenario, waypoints: np.ndarray, wp_steps, *, solver: str | None = None,
                     options: Mapping[str, Any] | None = None, method: str = "uav",
                     jit: bool | None = None, models: ModelCache | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The flyable team paths nearest (least squares) to time-stamped waypoints.

    waypoints : (B, U, J, 2) m, ``waypoints[b, u, j]`` is where UAV ``u`` of
    candidate ``b`` should be at step ``wp_steps[j]``; wp_steps : (J,)
    strictly increasing step indices in 1..K-1 of ``scenario``'s grid.
    Returns positions (B, U, K, 2) m and headings (B, U, K) rad; every
    candidate is flyable (check_plan at 1e-6) from the vehicles' start states.
    Every NLP is started from the pursuit path of
    :func:`trajopt_sat.steering.steer_to_waypoints`. The NLP is separable
    over the UAVs, so the choice is made per UAV: if its solve fails (a
    failed ``"uav"`` solve is retried once with a larger initial barrier
    parameter), its re-integrated path is not flyable or meets a threat, or it
    is farther from that UAV's waypoints than its pursuit path (while the
    pursuit path is clear of threats), that UAV keeps its pursuit path. So no
    candidate is farther from its waypoints than its pursuit path unless that
    pursuit path meets a threat; a candidate is clear of threats unless a
    UAV's pursuit path meets one and its NLP solve failed twice.

    method : ``"uav"`` (default) solves the repair NLP one UAV at a time in
    stage-wise form (:mod:`solvers.nlp_repair`; the NLP is separable over
    the UAVs, so the optimum is the same), ``"team"`` solves the lifted team
    NLP of :class:`~solvers.nlp_model.TeamNLP` once per candidate.
    solver : CasADi NLP plugin; default ``"fatrop"`` for ``"uav"`` (it
    exploits the stage structure) and ``"ipopt"`` for ``"team"``.
    options : the solver's options (added to the defaults).
    jit : compile the ``"uav"`` model to C (None: when gcc is on the PATH);
    see :class:`solvers.nlp_repair.UavRepairNLP`.
    models : the cache the models are built in and reused from (None:
    :data:`DEFAULT_MODELS`).
    """
    from .nlp_repair import DEFAULTS, UavRepairNLP, check_jit, check_method, solve_batch

    check_method(method)
    jit_on = check_jit(jit)
    wps = np.asarray(waypoints, dtype=float)
    U = len(scenario.vehicles)
    if wps.ndim != 4 or wps.shape[1] != U or wps.shape[3] != 2:
        raise ValueError(f"waypoints must have shape (B, {U}, J, 2), got {wps.shape}")
    if not np.all(np.isfinite(wps)):
        raise ValueError("waypoints contain NaN or infinite values")
    steps = _check_steps(scenario, wp_steps)
    if len(steps) != wps.shape[2]:
        raise ValueError(f"{wps.shape[2]} waypoints per UAV but {len(steps)} wp_steps")
    check_start_feasible(scenario)
    B, K = wps.shape[0], scenario.n_steps
    models = DEFAULT_MODELS if models is None else models
    st = starts_of(scenario)
    speed = scenario.team.speeds
    wmax = scenario.team.turn_rates
    H, P = steer_to_waypoints(np.tile(st[:, :2], (B, 1)), np.tile(st[:, 2], B), wps.reshape(B * U, -1, 2),
                              np.asarray(steps), K, speed=np.tile(speed, B), max_turn_rate=np.tile(wmax, B),
                              dt=scenario.dt, bounds=scenario.bounds)
    H = H.reshape(B, U, K)
    P = P.reshape(B, U, K, 2)
    if method == "uav":
        solver = solver or "fatrop"
        opts = dict(DEFAULTS.get(solver, {"expand": True}))
        opts.update(options or {})
        key = ("uav", steps, solver, jit_on, tuple(sorted((k, repr(v)) for k, v in opts.items())))
        model = models.get(scenario, key, lambda: UavRepairNLP(scenario, steps, solver=solver, options=opts, jit=jit))
        ropts = dict(opts, mu_init=10.0 * float(opts.get("mu_init", 0.1)))  # a more cautious barrier path
        rkey = key[:4] + (tuple(sorted((k, repr(v)) for k, v in ropts.items())),)

        def retry() -> UavRepairNLP:
            return models.get(scenario, rkey,
                              lambda: UavRepairNLP(scenario, steps, solver=solver, options=ropts, jit=jit))

        heads, usable = solve_batch(model, scenario, st, wps, H, P,
                                    retry=retry if solver in ("fatrop", "ipopt") else None)
    else:
        solver = solver or "ipopt"
        opts = dict(REPAIR_DEFAULTS)
        opts.update(options or {})
        nlp = models.team(scenario, kind="repair", wp_steps=steps, solver=solver, options=opts)
        heads, usable = np.empty_like(H), np.zeros((B, U), dtype=bool)
        for b in range(B):
            sol = nlp.solve(nlp.layout.pack(H[b], P[b]), nlp.params(st, waypoints=wps[b]))
            heads[b] = sol.headings
            usable[b] = sol.status.ok or sol.max_violation <= 1e-3
    # per UAV (the problem is separable): the NLP path when it is flyable, clear of threats and
    # not farther from that UAV's waypoints than its pursuit path (or that pursuit path meets a threat)
    out_p, out_h = P.copy(), H.copy()
    idx = np.asarray(steps)
    t = scenario.times
    for b in range(B):
        if not usable[b].any():
            continue
        pos, hd, _ = make_flyable(scenario, heads[b], st)
        for u, v in enumerate(scenario.vehicles):
            if not usable[b, u]:
                continue
            one = Plan((Path(t, pos[u], hd[u]),), (v.name,))
            if not (check_plan(one, [v], scenario.bounds, tol=1e-6).ok and _clear_of_threats(scenario, pos[u])):
                continue
            r_new = float(((pos[u, idx] - wps[b, u]) ** 2).sum())
            r_old = float(((P[b, u, idx] - wps[b, u]) ** 2).sum())
            if r_new <= r_old * (1 + 1e-9) or not _clear_of_threats(scenario, P[b, u]):
                out_p[b, u], out_h[b, u] = pos[u], hd[u]
    return out_p, out_h


def repair_plan(scenario: Scenario, waypoints: np.ndarray, wp_steps=None, *, solver: str | None = None,
                options: Mapping[str, Any] | None = None, method: str = "uav", models: ModelCache | None = None
                ) -> Plan:
    """The flyable plan nearest (least squares) to ``waypoints``.

    waypoints : (U, J, 2) m at ``wp_steps`` (J,), or (U, K, 2) m -- a
    position per step of the scenario's grid (e.g. a rough or hand-drawn
    path) -- when ``wp_steps`` is None (the fixed start, step 0, is then
    ignored). Returns a :class:`~trajopt_sat.paths.Plan` that passes
    check_plan at 1e-6. solver, options, method, models : as :func:`repair_positions`.
    """
    w = np.asarray(waypoints, dtype=float)
    K = scenario.n_steps
    if wp_steps is None:
        if w.ndim != 3 or w.shape[1] != K:
            raise ValueError(f"without wp_steps, waypoints must have shape (U, {K}, 2), got {w.shape}")
        w, wp_steps = w[:, 1:], np.arange(1, K)
    pos, hd = repair_positions(scenario, w[None], wp_steps, solver=solver, options=options, method=method,
                               models=models)
    return _plan(scenario, pos[0], hd[0])


# ---------------------------------------------------------------------------
# refine


def objective_kind(objective: Objective) -> str:
    """Surrogate for an evaluator objective: ``"cdp"``, ``"g2"`` (decaying importance) or ``"g1"``."""
    if objective.metric == "CDP":
        return "cdp"
    return "g2" if objective.importance == "decaying" else "g1"


def guide_targets(problem: PlanningProblem, max_targets: int, rng: np.random.Generator
                  ) -> tuple[TargetSet, np.ndarray]:
    """The problem's guide targets as one set (at most ``max_targets``, drawn by ``rng``) and weights (N,).

    Weights sum to 1 (each guide set counts equally).
    """
    sets = problem.guide_sets
    if not sets:
        raise ValueError("refinement needs guide targets (problem.guide_sets is empty)")
    per = [np.full(s.n, 1.0 / (len(sets) * s.n)) for s in sets]
    allw = np.concatenate(per)
    n_all = allw.size
    parts = [s for s in sets]
    if n_all > max_targets:
        pick = np.sort(rng.choice(n_all, size=max_targets, replace=False))
    else:
        pick = np.arange(n_all)
    offs = np.cumsum([0] + [s.n for s in parts])
    chosen = []
    for i, s in enumerate(parts):
        loc = pick[(pick >= offs[i]) & (pick < offs[i + 1])] - offs[i]
        if loc.size:
            chosen.append(s.subset(loc))
    ts = TargetSet(
        times=chosen[0].times,
        positions=np.concatenate([c.positions for c in chosen], axis=1),
        terrain=np.concatenate([c.terrain for c in chosen], axis=1),
        on_road=np.concatenate([c.on_road for c in chosen]),
        ids=np.concatenate([c.ids for c in chosen]),
        speeds=np.concatenate([c.speeds for c in chosen]),
    )
    w = allw[pick]
    return ts, w / w.sum()


def prior_guide_targets(scenario: Scenario, *, coarsen: int = 1) -> tuple[TargetSet, np.ndarray]:
    """The prior itself as guide targets: one stationary point per (block of) map cell(s), weighted by its mass.

    For stationary targets the surrogate's expectation over the prior is a
    sum over cells; using it instead of a sample of guide targets removes
    the sampling noise a refiner would otherwise fit. coarsen : blocks of
    ``coarsen x coarsen`` cells are merged into one point at their
    mass-weighted centroid (terrain and road flag of the block's heaviest
    cell). Returns the targets (positions constant over the scenario's grid)
    and weights (N,) summing to 1. Raises ValueError when the scenario's
    targets move.
    """
    c = positive_int("coarsen", coarsen)
    if scenario.motion.max_speed > 0:
        raise ValueError(f"prior guide targets need stationary targets; scenario {scenario.name!r} has targets "
                         f"moving at up to {scenario.motion.max_speed:.3g} m/s (use guide='samples')")
    world = scenario.world
    d = np.asarray(scenario.density(), float)
    H, W = d.shape
    cs = world.cell_size
    ii, jj = np.nonzero(d > 0)
    m = d[ii, jj]
    blk = (ii // c) * ((W + c - 1) // c) + (jj // c)
    ub, inv = np.unique(blk, return_inverse=True)
    mass = np.bincount(inv, weights=m)
    x = np.bincount(inv, weights=m * (jj + 0.5) * cs) / mass
    y = np.bincount(inv, weights=m * (ii + 0.5) * cs) / mass
    heavy = np.zeros(ub.size, dtype=np.int64)  # index of each block's heaviest cell
    order = np.lexsort((-m, inv))
    first = np.concatenate([[True], inv[order][1:] != inv[order][:-1]])
    heavy[inv[order][first]] = order[first]
    terr = world.terrain[ii[heavy], jj[heavy]].astype(np.int8)
    road = world.road_mask[ii[heavy], jj[heavy]]
    K, N = scenario.n_steps, ub.size
    pos = np.broadcast_to(np.stack([x, y], axis=1).astype(np.float32)[None], (K, N, 2))
    ts = TargetSet(times=scenario.times, positions=np.ascontiguousarray(pos),
                   terrain=np.ascontiguousarray(np.broadcast_to(terr[None], (K, N))), on_road=road.astype(bool),
                   ids=np.arange(N, dtype=np.int64), speeds=np.zeros(N))
    return ts, mass / mass.sum()


@dataclass(frozen=True)
class RefineSettings:
    """Settings of :func:`refine` (see :class:`~solvers.nlp_model.TeamNLP` for the model ones).

    solver : CasADi NLP plugin (``"ipopt"``, ``"sqpmethod"``, ...);
    solver_options : passed through (validated); max_iter : NLP iterations
    in all, over at most ``rounds`` trust-region rounds (each round gets an
    equal share, ``ceil(max_iter / rounds)``, and ends earlier when the solver
    converges); confirm_every : iterates scored by the evaluator (on the
    score sets) every this many iterations, plus each round's last;
    trust_radius : m, initial half-width (per axis) of the box around the
    centre plan's positions that a round may move in (0: the first round is
    unbounded, as a refinement from a rough plan needs); a round whose best
    confirmed iterate is not its last, or that confirms no improvement,
    sets the region to half the largest move of its last iterate;
    min_trust_radius : m, stop when the region has shrunk below it;
    objective : ``"auto"`` (from the problem) or one of ``"cdp"``, ``"g1"``,
    ``"g2"``, ``"g1info"`` (:mod:`solvers.nlp_model`); max_guide_targets : at
    most this many guide targets drawn from the guide sets; guide : ``"samples"`` (the problem's guide sets) or
    ``"prior"`` (stationary targets only: the prior's cell masses,
    :func:`prior_guide_targets`, merged in blocks of ``prior_coarsen`` cells);
    cutoff : drop, per round, the guide targets no UAV can
    see from anywhere in the trust region (:func:`visible_targets`: their
    smooth-footprint weight is below 1e-9 at every look the region allows,
    so their surrogate terms are constant), so larger guide sets cost less; footprint_order (None: by
    the sensor, :func:`solvers.nlp_model.default_footprint_order`), margin,
    smoothing : model settings; seed : draws the guide subsample.
    """

    solver: str = "ipopt"
    solver_options: Mapping[str, Any] | None = None
    max_iter: int = 100
    rounds: int = 2
    confirm_every: int = 5
    trust_radius: float = 0.0
    min_trust_radius: float = 200.0
    objective: str = "auto"
    max_guide_targets: int = 1500
    guide: str = "samples"
    prior_coarsen: int = 1
    cutoff: bool = True
    footprint_order: int | None = None
    margin: float = 5.0
    smoothing: float = 1e-5
    seed: int = 0

    def __post_init__(self) -> None:
        check_solver(self.solver)
        positive_int("max_iter", self.max_iter)
        positive_int("rounds", self.rounds)
        positive_int("confirm_every", self.confirm_every)
        positive_int("max_guide_targets", self.max_guide_targets)
        if self.footprint_order is not None:
            positive_int("footprint_order", self.footprint_order)
        if self.objective != "auto" and self.objective not in OBJECTIVES[1:]:
            raise ValueError(f"objective must be 'auto' or one of {OBJECTIVES[1:]}, got {self.objective!r}")
        for name in ("margin", "trust_radius", "min_trust_radius"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"option {name} must be a finite number >= 0 (m), got {v!r}")
        if not (self.smoothing >= 0 and math.isfinite(self.smoothing)):
            raise ValueError(f"smoothing must be >= 0, got {self.smoothing!r}")
        if self.guide not in ("samples", "prior"):
            raise ValueError(f"option guide must be 'samples' or 'prior', got {self.guide!r}")
        positive_int("prior_coarsen", self.prior_coarsen)
        if not isinstance(self.cutoff, bool):
            raise ValueError(f"option cutoff must be true or false, got {self.cutoff!r}")


@dataclass(frozen=True, eq=False)
class RefineResult:
    """What :func:`refine` returns.

    plan : the best flyable plan the evaluator confirmed (at worst the warm
    start); status : the last solve's canonical status, or NOT_IMPROVED when
    the warm start is returned; score, warm_score : evaluator scores on the
    score sets; surrogate_before / surrogate_after : the surrogate
    (diagnostic only, never a score); iterations, solve_time (s),
    build_time (s, 0 when the models were cached); return_status : the back
    end's own code (last solve); rounds : trust-region rounds run;
    confirmed : iterates scored by the evaluator; final_not_best : rounds
    whose last iterate was not the best confirmed one of the round;
    history : best confirmed score after each round; trust_radius : m,
    the region's half-width at the end; guide_targets : guide targets per
    round after the cut-off; recorded_per_round : the iterates each round
    recorded (its last one included); confirmed_per_round : those of them
    that were flyable and clear of every threat once re-integrated (or
    repaired, see :func:`_confirmable`), and so scored by the evaluator;
    repaired_per_round : those of them the repair made.
    """

    plan: Plan
    status: Status
    score: float
    warm_score: float
    surrogate_before: float
    surrogate_after: float
    iterations: int
    solve_time: float
    build_time: float
    return_status: str
    message: str = ""
    rounds: int = 0
    confirmed: int = 0
    final_not_best: int = 0
    history: tuple = ()
    trust_radius: float = 0.0
    guide_targets: tuple = ()
    confirmed_per_round: tuple = ()
    recorded_per_round: tuple = ()
    repaired_per_round: tuple = ()

    @property
    def improved(self) -> bool:
        return self.score > self.warm_score


def _solver_opts(settings: RefineSettings) -> dict:
    import casadi as ca

    opts = dict(settings.solver_options or {})
    if settings.solver == "ipopt" or "max_iter" in ca.nlpsol_options(settings.solver):
        opts.setdefault("max_iter", settings.max_iter)
    return opts


#: the guide-target cut-off drops a target only when no look from the trust region can give it a footprint
#: weight above this (see :func:`visible_targets`)
CUTOFF_TAIL = 1e-9


def footprint_reach(order: int, tail: float = CUTOFF_TAIL) -> float:
    """Distance in footprint radii beyond which the smooth footprint ``exp(-ln 2 (d/r)^(2 order))`` is below ``tail``.

    ``(ln(1/tail) / ln 2) ** (1 / (2 order))``: 2.34 for order 2 and 1.24 for
    order 8 at the default tail 1e-9; at least 1 for every tail below 1/2.
    """
    m = positive_int("footprint_order", order)
    if not (0.0 < tail < 0.5):
        raise ValueError(f"tail must lie in (0, 1/2), got {tail!r}")
    return float((math.log(1.0 / tail) / math.log(2.0)) ** (1.0 / (2 * m)))


def visible_targets(scenario: Scenario, targets: TargetSet, centre: np.ndarray, radius: float, *,
                    footprint_order: int | None = None, tail: float = CUTOFF_TAIL) -> np.ndarray:
    """Indices of ``targets`` some look from a path within ``radius`` m (per axis) of ``centre`` could weigh.

    centre : (U, K, 2) m. The trust region is the refiner's box: UAV ``u``
    at step ``k`` anywhere within ``radius`` m per axis of ``centre[u, k]``
    and inside the scenario's bounds (the NLP's own bounds lie inside both).
    A target is kept when, at some step, the nearest point of some UAV's
    box to it is closer than ``rho * r + 1 m``, with ``r`` that look's
    footprint radius (the sensor's range from the UAV's height above the
    target's terrain, as in :func:`solvers.nlp_model.target_columns`) and
    ``rho = footprint_reach(footprint_order, tail)`` (footprint_order None:
    :func:`solvers.nlp_model.default_footprint_order`). So a dropped target
    gets a smooth-footprint weight of at most ``tail`` from every look any
    path of the region can make (its surrogate term is constant to that
    order), and, as ``rho >= 1``, the evaluator's footprint reaches it from
    no point of the region: no path there can look at it. The test is exact
    for the box (its nearest point, not a disc around the centre); the 1 m
    covers rounding and the solver's bound relaxation.
    """
    order = default_footprint_order(scenario) if footprint_order is None else footprint_order
    rho = footprint_reach(order, tail)
    c = np.asarray(centre, float)
    R = float(radius)
    if not R >= 0:
        raise ValueError(f"radius must be >= 0 m, got {radius!r}")
    xmin, xmax, ymin, ymax = scenario.bounds
    tp = targets.positions.astype(float)  # (K, N, 2), the values the surrogate's columns hold
    K, N = tp.shape[:2]
    talt = scenario.world.altitude_at(tp.reshape(-1, 2)).reshape(K, N)
    alts = scenario.team.altitudes
    keep = np.zeros(N, dtype=bool)
    for u in range(c.shape[0]):
        for k0 in range(0, K, 64):
            k1 = min(K, k0 + 64)
            cu = c[u, k0:k1]  # (k, 2)
            lo = np.stack([np.maximum(cu[:, 0] - R, xmin), np.maximum(cu[:, 1] - R, ymin)], axis=1)
            hi = np.stack([np.minimum(cu[:, 0] + R, xmax), np.minimum(cu[:, 1] + R, ymax)], axis=1)
            t = tp[k0:k1]  # (k, N, 2)
            near = np.clip(t, lo[:, None], hi[:, None])
            d = np.sqrt(((t - near) ** 2).sum(axis=-1))  # (k, N) m, target to the box
            r = scenario.sensor.detection_range(alts[u] - talt[k0:k1])
            keep |= (d < rho * r + 1.0).any(axis=0)
    return np.flatnonzero(keep)


def _confirmable(sc: Scenario, nlp, sol, starts: np.ndarray, models: ModelCache
                 ) -> tuple[list[Plan], int, int, str]:
    """The flyable, threat-clear plans of a solve's recorded iterates and its last one, the index of the last
    one's among them (-1: none), how many of them the repair made, and a message (an iterate that could not
    be made flyable).

    An iterate is re-integrated exactly from its headings. A solver's
    iterates before convergence do not meet the arc constraints, so on the
    way the re-integrated path drifts from the iterate's positions (by
    kilometres on Chapter 3), and on a map with threats it enters kill radii
    the iterate's positions keep out of. Such an iterate (and the last one
    whatever the reason) is confirmed as the iterate's own positions made
    flyable by the repair NLP (:func:`repair_plan`: least squares to them
    under the same keep-out, ``margin`` included), when that is clear of
    every threat.
    """
    cands, final_idx, repaired, msg = [], -1, 0, ""
    for it, wv in sol.iterates + [(sol.iterations, None)]:
        hd, at = (sol.headings, sol.positions) if wv is None else nlp.layout.unpack(wv)
        pos, hd, ok = make_flyable(sc, hd, starts)
        plan = _plan(sc, pos, hd) if ok else None
        if plan is None and (wv is None or sc.threats):
            try:
                rep = repair_plan(sc, at, models=models)
                plan = rep if _clear_of_threats(sc, rep.positions[None]) else None
                repaired += plan is not None
            except ValueError as exc:
                msg = f"iterate could not be made flyable: {exc}"
        if plan is not None:
            cands.append(plan)
            if wv is None:
                final_idx = len(cands) - 1
    return cands, final_idx, repaired, msg


def _padded(n: int) -> int:
    """Model size for ``n`` active guide targets: a multiple of 250 (few distinct models, each built once)."""
    return max(250, int(math.ceil(n / 250.0)) * 250)


def _pad_columns(cols: np.ndarray, weights: np.ndarray, n_model: int, K: int, U: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Columns and weights padded to ``n_model`` with weightless targets far outside any region."""
    n = cols.shape[1]
    if n == n_model:
        return cols, weights
    pad = np.zeros((cols.shape[0], n_model - n))
    pad[:2 * K] = 1e5  # km: a hundred thousand kilometres away
    pad[2 * K:2 * K + U * K] = cols[2 * K:2 * K + U * K, :1] if n else 1.0  # valid 1/r^2
    # the look (and observation) weights below stay 0
    return np.concatenate([cols, pad], axis=1), np.concatenate([weights, np.zeros(n_model - n)])


def refine(problem: PlanningProblem, warm_start: Plan, settings: RefineSettings | None = None, *,
           termination: Termination | None = None, models: ModelCache | None = None) -> RefineResult:
    """Local ascent of the smooth surrogate from a flyable ``warm_start``, with confirmed iterates.

    Trust-region rounds: each round solves the NLP (the surrogate over the
    guide targets some UAV can see from the region) with every position
    within ``trust_radius`` of the centre plan, records an iterate every
    ``confirm_every`` iterations, makes each one flyable (exact
    re-integration) and scores them all with the evaluator on the score
    sets. The best confirmed iterate becomes the next centre; a round whose
    best confirmed iterate is not its last one, or in which no iterate beats
    the centre, bounds the next round to half the largest move of its last
    iterate (so a finite region never grows).
    ``termination`` (a running :class:`trajopt_sat.planning.Termination`):
    a solve stops at the budget's seconds (at its next iteration), no round
    starts once its seconds or evaluations are spent, and every confirmed
    iterate counts one evaluation per score set; the status is then the
    budget's (TIME_LIMIT, EVALUATION_LIMIT) unless nothing improved.
    The result never scores below ``warm_start`` on the score sets (then it
    *is* the warm start, status NOT_IMPROVED). Raises ValueError for a warm
    start that is not flyable or a start state from which no flyable path
    exists. models : the cache the NLP models (and the repair's, for an
    iterate the exact re-integration cannot make flyable) are built in and
    reused from (None: :data:`DEFAULT_MODELS`); ``build_time`` counts the
    models this call built.
    """
    s = settings or RefineSettings()
    models = DEFAULT_MODELS if models is None else models
    sc = problem.scenario
    feas = check_plan(warm_start, sc.vehicles, sc.bounds, tol=1e-6)
    if not feas.ok:
        raise ValueError(f"warm start is not flyable: {feas.summary()} (repair it first with repair_plan)")
    check_start_feasible(sc)
    if termination is not None and termination.exhausted:  # no round could start: spare the set-up
        w = problem.score_plan(warm_start)
        termination.spend(len(problem.score_sets))
        return RefineResult(warm_start, Status.NOT_IMPROVED, w, w, math.nan, math.nan, 0, 0.0, 0.0, "",
                            f"the budget was spent before the refinement ({termination.reason().value}); warm start "
                            "returned")
    kind = objective_kind(problem.objective) if s.objective == "auto" else s.objective
    rng = np.random.default_rng(s.seed)
    if s.guide == "prior":
        pool, pool_w = prior_guide_targets(sc, coarsen=s.prior_coarsen)
    else:
        pool, pool_w = guide_targets(problem, s.max_guide_targets, rng)
    order = s.footprint_order if s.footprint_order is not None else default_footprint_order(sc)
    pool_cols = target_columns(sc, pool, kind, footprint_order=order)
    st = starts_of(sc)
    K = sc.n_steps
    opts = _solver_opts(s)
    warm_score = problem.score_plan(warm_start)
    S = len(problem.score_sets)
    if termination is not None:
        termination.spend(S)
    deadline = None if termination is None else termination.deadline
    stopped_by = None
    per_round = int(math.ceil(s.max_iter / s.rounds))
    radius = float(s.trust_radius) if s.trust_radius > 0 else math.inf
    best_plan, best_score = warm_start, warm_score
    status, rs, iters, t_solve, build_time, msg = Status.NOT_IMPROVED, "", 0, 0.0, 0.0, ""
    n_conf, not_best, hist, n_active = 0, 0, [], []
    # per round: iterates recorded, those flyable and clear of threats, and those of them the repair made
    recorded, confirmed, repaired = [], [], []
    sur0 = sur1 = float("nan")
    rounds_run = 0
    while rounds_run < s.rounds and iters < s.max_iter and radius >= s.min_trust_radius:
        if termination is not None and termination.exhausted:
            stopped_by = termination.reason()
            break
        rounds_run += 1
        centre = best_plan
        bounded = math.isfinite(radius)
        if s.cutoff and bounded:
            act = visible_targets(sc, pool, centre.positions, radius, footprint_order=order)
        else:
            act = np.arange(pool.n)
        n_active.append(int(act.size))
        if act.size == 0:
            msg = "no guide target is visible from the trust region"
            radius *= 2.0
            hist.append(best_score)
            recorded.append(0)
            confirmed.append(0)
            repaired.append(0)
            continue
        n_model = _padded(act.size) if (s.cutoff and bounded) else pool.n
        n_before = models.count(sc)
        nlp = models.team(sc, kind=kind, n_targets=n_model, solver=s.solver, options=opts,
                          footprint_order=order, margin=s.margin, smoothing=s.smoothing)
        if models.count(sc) > n_before:
            build_time += nlp.build_time
        cols, w = _pad_columns(pool_cols[:, act], pool_w[act], n_model, K, len(sc.vehicles))
        w_sum = float(pool_w[act].sum())
        w = w / max(w_sum, 1e-300)
        sur_c = float(nlp.surrogate(centre.positions[None], cols, w, gradient=False)[0][0])
        if rounds_run == 1:
            sur0 = sur_c * w_sum
        scale = 100.0 / max(abs(sur_c), 1e-12) if kind != "cdp" else 100.0
        p = nlp.params(st, columns=cols, weights=w, scale=scale)
        w0 = nlp.layout.pack(centre.headings, centre.positions)
        if nlp.layout.n_extra:
            w0[nlp.variables["hazard"]] = nlp.hazards(w0, p)
        lbx, ubx = nlp.position_bounds(centre.positions, radius) if bounded else (None, None)
        sol = nlp.solve(w0, p, lbx=lbx, ubx=ubx, record_every=s.confirm_every,
                        max_iter=min(per_round, s.max_iter - iters), deadline=deadline)
        iters += sol.iterations
        t_solve += sol.solve_time
        rs = sol.return_status
        # candidates: the recorded iterates and the last one, each made flyable
        cands, final_idx, n_rep, msg_c = _confirmable(sc, nlp, sol, st, models)
        msg = msg_c or msg
        repaired.append(n_rep)
        step = float(np.abs(sol.positions - centre.positions).max())  # largest move of the last iterate, m
        recorded.append(len(sol.iterates) + 1)
        confirmed.append(len(cands))
        if not cands:
            radius = 0.5 * min(radius, step)
            hist.append(best_score)
            continue
        scores = problem.score_positions(np.stack([c.positions for c in cands]))
        n_conf += len(cands)
        if termination is not None:
            termination.spend(len(cands) * S)
        i_best = int(np.argmax(scores))
        if final_idx >= 0 and scores[final_idx] < scores[i_best]:
            not_best += 1
        if scores[i_best] > best_score:
            best_plan, best_score = cands[i_best], float(scores[i_best])
            status = sol.status
            if i_best != final_idx:  # the surrogate led past the confirmed best: trust it less far
                radius = 0.5 * min(radius, step)
            sur1 = float(nlp.surrogate(best_plan.positions[None], cols, w, gradient=False)[0][0]) * w_sum
        else:
            radius = 0.5 * min(radius, step)
        hist.append(best_score)
        if not sol.status.ok:
            msg = msg or f"solver reported {rs}"
    if stopped_by is not None and best_plan is not warm_start:
        status = stopped_by
    if best_plan is warm_start:
        status = Status.NOT_IMPROVED
        msg = msg or f"no confirmed iterate ({rs}) beat the warm start by the evaluator; warm start returned"
        sur1 = sur0
    return RefineResult(best_plan, status, best_score, warm_score, sur0, sur1, iters, t_solve, build_time, rs, msg,
                        rounds=rounds_run, confirmed=n_conf, final_not_best=not_best, history=tuple(hist),
                        trust_radius=radius, guide_targets=tuple(n_active), confirmed_per_round=tuple(confirmed),
                        recorded_per_round=tuple(recorded), repaired_per_round=tuple(repaired))


# ---------------------------------------------------------------------------
# planners


def move_sets(moves, option: str = "polish_moves") -> tuple[tuple[str, ...], ...]:
    """The ``polish_moves`` option as move selections: one selection (a name or a sequence of names) or a
    sequence of selections (run i of the polish uses selection ``i mod len``). Raises ValueError naming
    the option (``option``: its name in the message)."""
    from .polish import PolishSettings

    if moves is None:
        return (PolishSettings().moves,)
    if isinstance(moves, str):
        sel = ((moves,),)
    else:
        try:
            items = tuple(moves)
        except TypeError:
            raise ValueError(f"option {option} must be move names or a sequence of move selections, got "
                             f"{moves!r}") from None
        if not items or isinstance(moves, Mapping) or any(isinstance(m, Mapping) for m in items):
            raise ValueError(f"option {option} must be move names or a sequence of move selections (not empty, "
                             f"no mappings), got {moves!r}")
        if all(isinstance(m, str) for m in items):
            sel = (items,)
        elif all(not isinstance(m, str) for m in items):
            sel = tuple(tuple(m) for m in items)
        else:
            raise ValueError(f"option {option} must be move names or a sequence of move selections (not a mix), "
                             f"got {moves!r}")
    for m in sel:
        try:
            PolishSettings(moves=m)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"option {option}: {exc}") from None
    return sel


def _polish_step(problem: PlanningProblem, plan: Plan | Sequence[Plan], evaluations: int, n_targets: int, rng,
                 termination: Termination | None = None, *, upsample: int = 1, moves=None, runs: int = 1,
                 select_targets: int = 100_000, workers: int = 1, finish: int = 0,
                 finish_moves=("loop",), rounds: int = 1) -> tuple[Plan, dict]:
    """:func:`solvers.polish.polish` of ``plan`` with ``evaluations`` candidates scored on ``n_targets`` fresh
    targets (0 evaluations: the plan as it is), on the grid ``upsample`` times finer, with the move kinds
    ``moves`` (None: the polish's default; a sequence of selections: one per run, cycled). With ``runs`` > 1,
    that many independent runs (each its own polish sample and move stream; for an integer seed, run 0 is the
    single run's) and
    :func:`solvers.polish.polish_best_of` picks the best of them and the input on ``select_targets`` fresh
    targets, the runs spread over ``workers`` processes (without a limited ``termination`` the result does not
    depend on it). ``finish`` > 0:
    one more run of that many candidates with the moves ``finish_moves`` (the loop move alone by default; its
    own polish sample), from the picked plan, kept only if it beats it on the selection sample. ``plan`` may be
    several plans (at most ``runs``): the runs are cycled over them and the pick is among all of them and the
    runs. ``rounds`` > 1: that many rounds of ``runs`` runs, each
    further round from the plan kept so far, on polish samples of its own (see
    :func:`solvers.polish.polish_best_of`), before the finish. Returns the plan and its figures for
    ``stats.extra``."""
    plans = (plan,) if isinstance(plan, Plan) else tuple(plan)
    plan = plans[0]
    if len(plans) > 1 and (evaluations <= 0 or runs < len(plans)):
        raise ValueError(f"polishing from {len(plans)} plans needs evaluations > 0 and runs >= {len(plans)}, got "
                         f"evaluations={evaluations}, runs={runs}")
    if evaluations <= 0:
        return plan, {}
    if not all(_clear_of_threats(problem.scenario, p.positions[None]) for p in plans):
        # e.g. a pattern warm start that crosses a kill radius and that no refinement beat: the polish needs a
        # threat-clear plan to move from
        return plan, {"polish_status": "skipped", "polish_message": "the plan to polish is not clear of threats"}
    from .polish import PolishSettings, polish, polish_best_of

    sets = move_sets(moves)
    settings = [PolishSettings(n_targets=n_targets, max_evaluations=evaluations, upsample=upsample,
                               moves=sets[i % len(sets)]) for i in range(runs)]
    seeded = rng is None or isinstance(rng, (int, np.integer))

    def stream(*tag: int) -> np.random.Generator:  # the polish's streams of an integer seed
        return np.random.default_rng([0 if rng is None else int(rng), 0x9015, *tag])

    if runs == 1 and finish <= 0 and rounds <= 1:
        r = polish(problem, plan, settings[0], rng=stream() if seeded else rng, termination=termination)
        return r.plan, {"polish_status": r.status.value, "polish_gain": r.gain, "polish_evaluations": r.evaluations,
                        "polish_accepted": r.accepted, "polish_time": r.wall_time}
    t0 = time.perf_counter()
    if seeded:  # run 0 is the single run's stream
        rngs = [stream(*([i] if i else [])) for i in range(runs)]
        select_rng, finish_rng = stream(0x5E1EC7), stream(0xF1)
        round_rngs = [[stream(0x40D, rd, i) for i in range(runs)] for rd in range(1, rounds)]
    else:
        *rngs, select_rng, finish_rng = rng.spawn(runs + 2)
        round_rngs = [rng.spawn(runs) for _ in range(1, rounds)]
    fin = PolishSettings(n_targets=n_targets, max_evaluations=finish, upsample=upsample,
                         moves=move_sets(finish_moves)[0]) if finish > 0 else None
    b = polish_best_of(problem, plans, settings, rngs=rngs, select_rng=select_rng,
                       select_targets=select_targets, termination=termination, workers=workers, finish=fin,
                       finish_rng=finish_rng, round_rngs=round_rngs)
    picked = b.returned  # the run whose plan is returned (None: an input plan)
    more = {} if rounds <= 1 else {"polish_rounds": len(b.rounds) + 1,
                                   "polish_round_scores": [list(x) for x in b.round_scores],
                                   "polish_round_picked": list(b.round_picked)}
    extra = {} if fin is None else {"polish_finish_score": b.finish_score, "polish_finish_kept": b.finish_kept,
                                    "polish_finish_accepted": b.finish.accepted}
    return b.plan, {"polish_status": (picked.status if picked is not None else Status.NOT_IMPROVED).value,
                    "polish_gain": picked.gain if picked is not None else 0.0,
                    "polish_evaluations": sum(r.evaluations for r in b.runs)
                    + sum(r.evaluations for got in b.rounds for r in got) + (b.finish.evaluations if fin else 0),
                    "polish_accepted": picked.accepted if picked is not None else 0,
                    "polish_time": time.perf_counter() - t0, "polish_runs": runs, "polish_picked": b.picked,
                    "polish_select_scores": list(b.scores), "polish_select_input": b.input_score,
                    **({"polish_select_inputs": list(b.input_scores), "polish_input_picked": b.input_picked}
                       if len(plans) > 1 else {}),
                    "polish_select_targets": b.n_select, **more, **extra}


def _refine_stats(res: RefineResult) -> dict:
    """The refinement's trust-region figures for a planner's ``stats.extra``."""
    return {"refine_rounds": res.rounds, "confirmed_iterates": res.confirmed, "final_not_best": res.final_not_best,
            "trust_radius_end": res.trust_radius, "guide_targets_active": max(res.guide_targets, default=0),
            "confirmed_per_round": list(res.confirmed_per_round), "recorded_per_round": list(res.recorded_per_round),
            "repaired_per_round": list(res.repaired_per_round)}


def _refine_settings(o: RefineSettings) -> RefineSettings:
    """The plain :class:`RefineSettings` part of a planner's options (which extend it)."""
    return RefineSettings(**{f.name: getattr(o, f.name) for f in fields(RefineSettings)})


def _validate_polish_options(o) -> None:
    nonnegative_int("polish_evaluations", o.polish_evaluations)
    positive_int("polish_targets", o.polish_targets)
    positive_int("polish_upsample", o.polish_upsample)
    positive_int("polish_runs", o.polish_runs)
    positive_int("polish_select_targets", o.polish_select_targets)
    positive_int("polish_workers", o.polish_workers)
    nonnegative_int("polish_finish", o.polish_finish)
    positive_int("polish_rounds", o.polish_rounds)
    if len(move_sets(o.polish_finish_moves, "polish_finish_moves")) != 1:
        raise ValueError(f"option polish_finish_moves must be one selection of move names, got "
                         f"{o.polish_finish_moves!r}")
    n_sel = len(move_sets(o.polish_moves))
    if n_sel > o.polish_runs:
        raise ValueError(f"option polish_moves gives {n_sel} move selections for polish_runs={o.polish_runs}: "
                         f"the extra selections would never run (set polish_runs >= {n_sel})")


def _validate_refine_options(o: RefineSettings) -> None:
    """Checks beyond :meth:`RefineSettings.__post_init__`: the solver options' type and names."""
    if o.solver_options is not None and not isinstance(o.solver_options, Mapping):
        raise ValueError(f"option solver_options must be a mapping, got {type(o.solver_options).__name__}")
    # validate the back-end options now (unknown ones raise naming them)
    from .nlp_model import solver_options as _so

    _so(o.solver, _solver_opts(_refine_settings(o)), hessian="limited-memory")


class NLPRefinePlanner(Planner):
    """Refine a warm start (given, or a ladder) by the CasADi NLP; see :func:`refine`.

    Options: those of :class:`RefineSettings`, ``warm``: the pattern used
    when no warm start is given (``"ladder"`` or ``"ladder-noprior"``), and
    ``polish_evaluations`` / ``polish_targets`` / ``polish_upsample`` /
    ``polish_moves``: an evaluator-level polish of the refined plan
    (:func:`solvers.polish.polish`; 0 evaluations, the default, skips it);
    ``polish_runs`` / ``polish_select_targets`` / ``polish_workers``: that
    many independent polish runs (``polish_moves`` may give one move
    selection per run, cycled), the best of them and the refined plan kept
    on a fresh selection sample, the runs spread over that many processes
    (:func:`solvers.polish.polish_best_of`); ``polish_finish``: candidates
    of a last run with the moves ``polish_finish_moves`` (the loop move
    alone by default) from the kept plan, itself kept only if it also wins
    on the selection sample (0: none); ``polish_rounds``: rounds of
    ``polish_runs`` runs, each further round from the plan kept so far on
    polish samples of its own, its best run kept if it wins on the
    selection sample (before the finish).
    """

    name = "nlp-refine"
    uses_guide_sets = True
    takes_warm_start = True
    anytime = True
    iteration_unit = "NLP iteration"
    iteration_units = "NLP iterations"

    @dataclass(frozen=True)
    class Options(RefineSettings):
        warm: str = "ladder"
        polish_evaluations: int = 0
        polish_targets: int = 10_000
        polish_upsample: int = 1
        polish_moves: tuple = ("shift", "swing", "turn")
        polish_runs: int = 1
        polish_select_targets: int = 100_000
        polish_workers: int = 1
        polish_finish: int = 0
        polish_finish_moves: tuple = ("loop",)
        polish_rounds: int = 1

    def __init__(self, **options: Any) -> None:
        super().__init__(**options)
        #: the NLP models this planner built, reused by its later plans
        self.models = ModelCache()

    def _validate(self, o) -> None:
        if o.warm not in ("ladder", "ladder-noprior"):
            raise ValueError(f"option warm must be 'ladder' or 'ladder-noprior', got {o.warm!r}")
        _validate_refine_options(o)
        _validate_polish_options(o)

    def _plan(self, problem: PlanningProblem, *, rng, warm_start: Plan | None, initial, termination: Termination,
              progress) -> PlanResult:
        from .patterns import ladder_plan

        t0 = time.perf_counter()
        warm = warm_start if warm_start is not None else ladder_plan(problem.scenario,
                                                                     use_prior=self.options.warm == "ladder")
        settings = _refine_settings(self.options)
        settings = replace(settings, max_iter=termination.iterations(settings.max_iter))
        res = refine(problem, warm, settings, termination=termination, models=self.models)
        o = self.options
        plan, pol = _polish_step(problem, res.plan, o.polish_evaluations, o.polish_targets, rng, termination,
                                 upsample=o.polish_upsample, moves=o.polish_moves, runs=o.polish_runs,
                                 select_targets=o.polish_select_targets, workers=o.polish_workers,
                                 finish=o.polish_finish, finish_moves=o.polish_finish_moves,
                                 rounds=o.polish_rounds)
        if progress is not None:
            progress(1, res.score)
        out = self._finish(self.name, problem, plan, res.status, [res.warm_score, res.score], t0, 2,
                           res.iterations, res.message, return_status=res.return_status,
                           solve_time=res.solve_time, build_time=res.build_time,
                           surrogate_before=res.surrogate_before, surrogate_after=res.surrogate_after,
                           **_refine_stats(res), **pol)
        return out


__all__ = ["prior_guide_targets", "visible_targets", "footprint_reach", "CUTOFF_TAIL", "random_flyable_positions", "perturbed_flyable_positions", "repair_positions", "repair_plan", "refine", "RefineSettings", "RefineResult", "make_flyable",
           "check_start_feasible", "objective_kind", "guide_targets", "NLPRefinePlanner"]


#: s of the starts' share a budget needs per 128 swarm particles for ``mpso-nlp`` to run its swarm: on
#: Chapter 3 the first iteration of 128 particles took 1.7 s of CPU in the planner's process, plus the C
#: compilation of its repair model by gcc the first time (68 s wall on a machine loaded ten times over), and
#: the three iterations 11.9-31.6 s wall in main-job runs with the machine loaded
SWARM_SECONDS = 8.0
#: s of the screening's share a budget needs for ``mpso-nlp`` to screen its starts: its three 25-iteration
#: refinements took 41-76 s wall in main-job runs on Chapter 3 with the machine loaded, of the 70.7 s of CPU
#: that the swarm, the screening and the full refinement took together
SCREEN_SECONDS = 12.0
#: selection targets per minute of a seconds budget (anytime polish rounds)
SELECT_PER_MINUTE = 20_000


class MPSONLPPlanner(Planner):
    """The modified PSO with NLP repair (``mpso``, ``repair="nlp"``), then :func:`refine` of its best particle.

    Options: particles, iterations, waypoint_every (the swarm), pso_options
    (any other option of ``mpso``, passed through and validated by it), and
    the refinement options of ``nlp-refine`` (solver, solver_options,
    max_iter, rounds, objective, max_guide_targets, footprint_order, margin,
    smoothing, seed), and ``patterns``: pattern planners (e.g. ``"ladder"``,
    ``"trail"``, or a name with options: ``("ladder", {"quantile": 0.1})``,
    named ``ladder(quantile=0.1)`` in the stats) whose plans compete with the
    swarm's best particle for the refinement: the evaluator ranks them and the best ``refine_starts`` (3)
    are each refined for ``screen_iter`` (25) iterations; the best of those
    is refined with the full budget (successive halving: the plan that scores
    best is not always the best start -- on Chapter 3 the refined informed
    ladder beats the refined swarm's best by 10 % on fresh targets). With
    ``screen_iter=0`` every start gets the full budget. Ranking and the refinement's
    confirmed iterates use ``confirm_targets`` (5,000) fresh targets drawn
    from the scenario, not the score sets: the swarm's best was selected on
    the score sets, which therefore over-rate it (on Chapter 3 a
    128-particle swarm's best scored above the informed ladder refined by
    the NLP on the score sets and 18 % below it on fresh targets).
    ``confirm_targets=0`` ranks and confirms on the score sets; with
    ``polish_evaluations=0`` too, the result is then never worse (on the
    score sets) than the best pattern or the swarm. A pattern planner that cannot plan the
    scenario (e.g. ``trail`` on a map without trails) is skipped and named
    in the result's ``stats.extra["patterns_skipped"]``. The history is the
    swarm's best score per iteration followed by the refined score.

    Last, the refined plan is polished at the evaluator's level
    (:func:`solvers.polish.polish`: ``polish_evaluations`` candidate moves,
    scored on ``polish_targets`` fresh targets drawn from the scenario, a
    larger sample than the score sets; 0 evaluations skips it), with the move
    kinds ``polish_moves`` and scored on the grid ``polish_upsample`` times
    finer than the problem's (set it to the evaluator's looks per planning
    step when planning on a coarser grid than the sensor looks: the main job
    plans at 30 s and is scored at 10 s, and sets 3). The polish
    never returns a plan worse than its input on its own sample, which is the
    larger and independent one, so the final plan may score a little lower
    than the refined one on the score sets.
    ``polish_runs`` > 1 polishes that many times independently (each run its
    own polish sample and move stream, ``polish_moves`` cycled over the runs
    when it gives several selections) and keeps the best of the runs and
    the refined plan on ``polish_select_targets`` fresh targets; the runs
    go to ``polish_workers`` processes (the same plan for any number, when
    the budget has no evaluation limit).
    ``polish_rounds`` > 1 repeats the runs from the plan kept so far, each
    round on polish samples of its own, and keeps a round's best run if it
    wins on the selection sample: one run stalls on its own sample, a
    further round on fresh samples goes on gaining.
    ``polish_finish`` > 0 adds a last run of that many candidates with the
    moves ``polish_finish_moves`` (by default the loop move alone: it cuts a
    whole turn the runs left, or inserts a loop) from the kept plan, on its
    own polish sample, itself kept only if it also wins on the selection
    sample.
    ``extra_objectives`` (surrogate objectives, e.g. ``("g1info",)``): the
    start that went on to the full refinement is also refined in full with
    each of them, and the polish runs are cycled over the refined plans
    (run 0 from the first refinement, run 1 from the next, ...); the
    selection sample picks among all of them (so ``polish_runs`` must be at
    least one more than the extra objectives, and the polish must run).

    ``budget_split="auto"`` (the default): given a :class:`~trajopt_sat.planning.Budget` with seconds or
    evaluations, the planner divides it over its stages itself (:mod:`solvers.anytime`): the starts (the
    patterns, and the swarm when its share pays for its first iteration), the screening and the full
    refinement each under a share of the budget, then rounds of polish runs
    (:meth:`anytime_polish_settings`, :func:`solvers.polish.polish_rounds`) from the plan kept so far until
    the budget is spent; ``stats.extra`` then holds ``stage_times`` (s per stage) and the rounds' figures
    (``polish_round_scores``, ``polish_round_kept``, ``polish_round_times``). The polish options above
    (rounds, finish, runs' moves) are then not used, but ``polish_evaluations`` and ``polish_targets`` (each
    run's candidates and sample) and ``polish_select_targets`` are. ``budget_split="off"``, or no budget:
    the stages the options give, each stopped by the budget as it runs (the swarm may then use it all).

    The swarm (128 particles, 3 iterations by default) repairs its 16 best
    particles of each step by the NLP and the others geometrically
    (``nlp_elites=16``; the NLP repair of a particle costs ~40-70 ms, so a
    128-particle swarm runs in the wall time a 16-particle swarm with every
    particle NLP-repaired took). It uses the waypoint form of the attraction
    (:data:`SWARM_DEFAULTS`: ``attraction="uncovered"``, ``max_velocity=2``,
    the attraction clipped with the PSO terms, not fading) unless ``pso_options`` says
    otherwise: with the path form (``mpso``'s default) the small NLP-repaired
    swarm reached higher scores on the planning sets that generalised worse
    (Chapter 3, 5 seeds, 16 x 3 + 100 iterations: G 3.30e9 on the evaluation
    targets against 3.50e9 with the waypoint form).
    """

    name = "mpso-nlp"
    uses_guide_sets = True
    takes_warm_start = True
    anytime = True
    iteration_unit = "swarm iteration"
    iteration_units = "swarm iterations"
    #: options of the internal ``mpso`` swarm that differ from ``mpso``'s defaults
    SWARM_DEFAULTS = MappingProxyType({"attraction": "uncovered", "max_velocity": 2.0, "clip_attraction": True,
                                       "attraction_decay": 1.0, "nlp_elites": 16})

    @dataclass(frozen=True)
    class Options(RefineSettings):
        particles: int = 128
        iterations: int = 3
        waypoint_every: int = 6
        pso_options: Mapping[str, Any] | None = None
        patterns: tuple = ("ladder", "trail")
        polish_evaluations: int = 1000
        polish_targets: int = 10_000
        polish_upsample: int = 1
        polish_moves: tuple = ("shift", "swing", "turn")
        polish_runs: int = 1
        polish_select_targets: int = 100_000
        polish_workers: int = 1
        polish_finish: int = 0
        polish_finish_moves: tuple = ("loop",)
        polish_rounds: int = 1
        refine_starts: int = 3
        screen_iter: int = 25
        confirm_targets: int = 5000
        extra_objectives: tuple = ()
        budget_split: str = "auto"

    def __init__(self, **options: Any) -> None:
        #: the NLP models this planner (its swarm's repairs and its refinements) built, reused by its later plans
        self.models = ModelCache()
        super().__init__(**options)

    @property
    def pattern_specs(self) -> tuple[tuple[str, dict], ...]:
        """The ``patterns`` option as ``(planner name, options)`` pairs: an entry is a name or a
        ``(name, options mapping)`` pair."""
        p = self.options.patterns
        if isinstance(p, Mapping):
            raise ValueError(f"option patterns must be a sequence of planner names or (name, options) pairs, got a "
                             f"mapping {dict(p)!r}: write [(name, options), ...]")
        out = []
        for e in ((p,) if isinstance(p, str) else tuple(p or ())):
            if isinstance(e, str):
                out.append((e, {}))
            elif (isinstance(e, (tuple, list)) and len(e) == 2 and isinstance(e[0], str)
                  and isinstance(e[1], Mapping)):
                out.append((e[0], dict(e[1])))
            else:
                raise ValueError(f"option patterns: each entry must be a planner name or a (name, options) pair, "
                                 f"got {e!r}")
        return tuple(out)

    @staticmethod
    def pattern_label(name: str, options: Mapping) -> str:
        """``name`` or ``name(k=v; ...)``: how a pattern start is named in the result's stats (no comma: the stats
        join the starts with commas)."""
        def text(v):
            return repr(v.item() if isinstance(v, np.generic) else v)

        return name if not options else \
            f"{name}({'; '.join(f'{k}={text(v)}' for k, v in sorted(options.items(), key=lambda kv: str(kv[0])))})"

    def _validate(self, o) -> None:
        _validate_refine_options(o)
        _validate_polish_options(o)
        if o.budget_split not in ("auto", "off"):
            raise ValueError(f"option budget_split must be 'auto' or 'off', got {o.budget_split!r}")
        positive_int("refine_starts", o.refine_starts)
        nonnegative_int("screen_iter", o.screen_iter)
        nonnegative_int("confirm_targets", o.confirm_targets)
        self.extra_objective_list()
        for name, popts in self.pattern_specs:
            if name not in available_planners() or not planner_class(name).is_pattern:
                raise ValueError(f"option patterns: {name!r} is not a pattern planner (pattern planners: "
                                 f"{[n for n in available_planners() if planner_class(n).is_pattern]})")
            try:
                get_planner(name, **popts)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"option patterns: {self.pattern_label(name, popts)}: {exc}") from None
        if o.pso_options is not None and not isinstance(o.pso_options, Mapping):
            raise ValueError(f"option pso_options must be a mapping, got {type(o.pso_options).__name__}")
        self._swarm()  # validates the swarm options (unknown ones raise naming them)

    def extra_objective_list(self) -> tuple[str, ...]:
        """The ``extra_objectives`` option, checked: surrogate objectives (``"auto"`` or
        :data:`solvers.nlp_model.OBJECTIVES` but ``"repair"``), each a further full refinement to polish from."""
        o = self.options
        e = o.extra_objectives
        items = (e,) if isinstance(e, str) else e
        if isinstance(items, Mapping) or not isinstance(items, (tuple, list)):
            raise ValueError(f"option extra_objectives must be a sequence of surrogate objectives, got {e!r}")
        out = tuple(items)
        for k in out:
            if k != "auto" and k not in OBJECTIVES[1:]:
                raise ValueError(f"option extra_objectives: {k!r} is not 'auto' or one of {OBJECTIVES[1:]}")
        if out and (o.polish_evaluations <= 0 or o.polish_runs < 1 + len(out)):
            raise ValueError(f"option extra_objectives gives {len(out)} more refinements to polish from: set "
                             f"polish_evaluations > 0 and polish_runs >= {1 + len(out)} (got "
                             f"polish_evaluations={o.polish_evaluations}, polish_runs={o.polish_runs})")
        return out

    def _swarm(self) -> Planner:
        o = self.options
        given = dict(o.pso_options or {})
        for k in ("repair", "particles", "iterations", "waypoint_every"):
            if k in given:
                raise ValueError(f"option pso_options must not set {k!r}: it is set by planner {self.name!r}")
        extra = {**self.SWARM_DEFAULTS, **given}
        swarm = get_planner("mpso", repair="nlp", particles=o.particles, iterations=o.iterations,
                            waypoint_every=o.waypoint_every, **extra)
        swarm.models = self.models  # the swarm repairs on this planner's models
        return swarm

    def _starts(self, problem: PlanningProblem, rng, warm_start: Plan | None, termination: Termination, progress,
                swarm: bool = True) -> tuple[PlanResult | None, list[tuple[str, Plan]], dict[str, str]]:
        """The swarm's result, the starts (the swarm's best, then the pattern plans, then a warm start when
        there is no swarm to take it) and the patterns skipped (``swarm=False``: no swarm, result None)."""
        starts: list[tuple[str, Plan]] = []
        res = None
        if swarm:
            res = self._swarm().plan(problem, rng=rng, warm_start=warm_start, progress=progress,
                                     termination=termination)
            # the swarm's best competes with the pattern plans for the refinement
            starts.append(("swarm", res.plan))
        skipped: dict[str, str] = {}
        for name, popts in self.pattern_specs:
            label = self.pattern_label(name, popts)
            try:
                starts.append((label, get_planner(name, **popts).plan(problem, rng=rng).plan))
            except ValueError as exc:  # the pattern does not apply to this scenario
                skipped[label] = str(exc)
        if not swarm and warm_start is not None:
            starts.append(("warm start", warm_start))
        return res, starts, skipped

    def _swarm_affordable(self, problem: PlanningProblem, termination: Termination) -> bool:
        """Whether the starts' share of the budget pays for the swarm's first iteration: ``SWARM_SECONDS``
        per 128 particles of a seconds budget, or its evaluations (every particle on every score set, twice)
        of an evaluation budget; a planner without patterns always runs its swarm."""
        from .anytime import SECONDS_SHARES, EVALUATION_SHARES

        if not self.pattern_specs:
            return True
        b, P, S = termination.budget, self.options.particles, len(problem.score_sets)
        if b.seconds is not None and SECONDS_SHARES["starts"] * b.seconds < SWARM_SECONDS * P / 128:
            return False
        return b.evaluations is None or EVALUATION_SHARES["starts"] * b.evaluations >= 2 * P * S

    def _screen_affordable(self, termination: Termination) -> bool:
        """Whether the screening's share of a seconds budget is at least ``SCREEN_SECONDS``."""
        from .anytime import SECONDS_SHARES

        b = termination.budget
        return b.seconds is None or SECONDS_SHARES["screen"] * b.seconds >= SCREEN_SECONDS

    def _judge(self, problem: PlanningProblem, rng) -> PlanningProblem:
        """The problem whose score set ranks the starts and confirms the iterates: ``confirm_targets`` fresh
        targets (the swarm's best was selected on the score sets, so those sets over-rate it against any other
        plan), or the problem itself (``confirm_targets=0``)."""
        o = self.options
        if o.confirm_targets <= 0:
            return problem
        from .polish import polish_sample

        crng = np.random.default_rng([0 if not isinstance(rng, (int, np.integer)) else int(rng), 0xC0F])
        confirm = polish_sample(problem, o.confirm_targets, crng)
        return PlanningProblem(problem.scenario, problem.guide_sets, (confirm,), problem.objective, problem.seed)

    def _refinements(self, judge: PlanningProblem, ranked: list[tuple[str, Plan]], screen_term: Termination,
                     full_term) -> tuple[list, list[Plan]]:
        """The refinements of the ranked starts: ``(name, start score, RefineResult)`` each, and the plan each
        refinement started from. Successive halving when there are several starts and ``screen_iter`` > 0: a
        short refinement of every start (under ``screen_term``), then the best one goes on with the full budget
        (under ``full_term``, or what it returns when it is a callable: a stage whose clock starts then); else
        every start gets the full budget."""
        o = self.options
        full_of = full_term if callable(full_term) else (lambda: full_term)
        results = []
        if len(ranked) > 1 and o.screen_iter > 0:
            short = replace(_refine_settings(o), max_iter=o.screen_iter, rounds=1)
            screened = [(name, judge.score_plan(start), refine(judge, start, short, termination=screen_term,
                                                                models=self.models))
                        for name, start in ranked]
            results += screened
            name, s0, first = max(screened, key=lambda t: t[2].score)
            results.append((name, s0, refine(judge, first.plan, _refine_settings(o), termination=full_of(),
                                             models=self.models)))
            # where each result's refinement started (a screened one: its own plan, which went no further)
            return results, [r.plan for *_, r in screened] + [first.plan]
        full = full_of()
        for name, start in ranked:
            results.append((name, judge.score_plan(start),
                            refine(judge, start, _refine_settings(o), termination=full, models=self.models)))
        return results, [start for _, start in ranked]

    def _plan(self, problem: PlanningProblem, *, rng, warm_start: Plan | None, initial, termination: Termination,
              progress) -> PlanResult:
        from .anytime import is_limited

        if self.options.budget_split == "auto" and is_limited(termination.budget):
            return self._plan_anytime(problem, rng=rng, warm_start=warm_start, termination=termination,
                                      progress=progress)
        t0 = time.perf_counter()
        swarm, starts, skipped = self._starts(problem, rng, warm_start, termination, progress)
        o = self.options
        judge = self._judge(problem, rng)
        ranked = sorted(starts, key=lambda t: -judge.score_plan(t[1]))[:o.refine_starts]
        results, full_from = self._refinements(judge, ranked, termination, termination)
        i_best = max(range(len(results)), key=lambda i: results[i][2].score)
        start_name, start_score, res = results[i_best]
        kinds = self.extra_objective_list()
        extra = [refine(judge, full_from[i_best], replace(_refine_settings(o), objective=k),
                        termination=termination, models=self.models) for k in kinds]
        refinements = [r for *_, r in results] + extra
        plan, pol = _polish_step(problem, [res.plan] + [r.plan for r in extra], o.polish_evaluations,
                                 o.polish_targets, rng, termination,
                                 upsample=o.polish_upsample, moves=o.polish_moves, runs=o.polish_runs,
                                 select_targets=o.polish_select_targets, workers=o.polish_workers,
                                 finish=o.polish_finish, finish_moves=o.polish_finish_moves,
                                 rounds=o.polish_rounds)
        refined_score = problem.score_plan(res.plan)
        if progress is not None:
            progress(len(swarm.history), refined_score)
        status = res.status if res.status is not Status.NOT_IMPROVED else swarm.status
        if res.status is Status.NOT_IMPROVED and not swarm.status.ok:
            status = swarm.status
        return self._finish(self.name, problem, plan, status, list(swarm.history) + [refined_score], t0,
                            swarm.stats.evaluations + 2, swarm.stats.iterations + sum(r.iterations for r in refinements),
                            res.message, swarm_score=swarm.score, swarm_status=swarm.status.value,
                            refine_status=res.status.value, refined_from=start_name, refined_from_score=start_score,
                            refined_starts=",".join(n for n, *_ in results), patterns_skipped=skipped,
                            confirm_targets=o.confirm_targets,
                            return_status=res.return_status, refine_time=sum(r.solve_time for r in refinements),
                            build_time=sum(r.build_time for r in refinements),
                            surrogate_before=res.surrogate_before, surrogate_after=res.surrogate_after,
                            **({"extra_objectives": list(kinds),
                                "extra_refined_scores": [r.score for r in extra],
                                "extra_refine_status": [r.status.value for r in extra]} if extra else {}),
                            **_refine_stats(res), **pol)

    def _plan_anytime(self, problem: PlanningProblem, *, rng, warm_start: Plan | None, termination: Termination,
                      progress) -> PlanResult:
        """The pipeline under a budget of seconds or evaluations, divided over its stages
        (:mod:`solvers.anytime`): each stage runs under its share, and the polish rounds go on from the plan
        kept so far until the budget is spent (:func:`solvers.polish.polish_rounds`)."""
        from .anytime import Stopwatch, stage

        t0 = time.perf_counter()
        clock = Stopwatch()
        o = self.options
        swarm, starts, skipped = self._starts(problem, rng, warm_start, stage(termination, "starts"), progress,
                                              swarm=self._swarm_affordable(problem, termination))
        judge = self._judge(problem, rng)
        ranked = sorted(starts, key=lambda t: -judge.score_plan(t[1]))[:o.refine_starts]
        clock.lap("starts")
        screen = stage(termination, "screen")
        if not self._screen_affordable(termination):
            ranked = ranked[:1]  # too short a share to screen: the best-ranked start gets the refinement
        results, _ = self._refinements(judge, ranked, screen, lambda: stage(termination, "refine"))
        clock.lap("refine")
        i_best = max(range(len(results)), key=lambda i: results[i][2].score)
        start_name, start_score, res = results[i_best]
        plan, pol = self._anytime_polish(problem, res.plan, rng, termination)
        clock.lap("polish")
        refined_score = problem.score_plan(res.plan)
        history = list(swarm.history) if swarm is not None else []
        if progress is not None:
            progress(len(history), refined_score)
        reason = termination.reason()
        status = reason if reason is not None else Status(pol.get("polish_stopped", res.status.value))
        return self._finish(self.name, problem, plan, status, history + [refined_score], t0,
                            termination.evaluations,
                            (swarm.stats.iterations if swarm is not None else 0) + sum(r.iterations for *_, r in results),
                            res.message, swarm_score=swarm.score if swarm is not None else None,
                            swarm_status=swarm.status.value if swarm is not None else "skipped",
                            refine_status=res.status.value, refined_from=start_name, refined_from_score=start_score,
                            refined_starts=",".join(n for n, *_ in results), patterns_skipped=skipped,
                            confirm_targets=o.confirm_targets, return_status=res.return_status,
                            refine_time=sum(r.solve_time for *_, r in results),
                            build_time=sum(r.build_time for *_, r in results),
                            surrogate_before=res.surrogate_before, surrogate_after=res.surrogate_after,
                            stage_times=clock.times, budget_seconds=termination.budget.seconds,
                            budget_evaluations=termination.budget.evaluations,
                            **_refine_stats(res), **pol)

    def anytime_polish_settings(self, problem: PlanningProblem) -> tuple:
        """The polish runs of one anytime round (:class:`solvers.polish.PolishSettings` each).

        ``polish_runs`` runs (at least two: one with the bump and waypoint
        moves, one also with the loop move, as ``MAIN_JOB_MOVES`` of the
        main job) of ``polish_evaluations`` candidates on ``polish_targets``
        fresh targets, scored on the sensor's looks: ``polish_upsample`` is
        raised to the looks per planning step (the problem's step over the
        sensor's ``period``, when it is a whole number) -- the evaluator
        scores a plan at every look.
        """
        from .polish import PolishSettings

        o = self.options
        sc = problem.scenario
        period = getattr(sc.sensor, "period", None)
        m = o.polish_upsample
        if period and period > 0:
            r = sc.dt / float(period)
            if abs(r - round(r)) < 1e-9 and round(r) > m:
                m = int(round(r))
        given = move_sets(o.polish_moves)
        sets = given if len(given) > 1 else (given[0] + tuple(x for x in ("waypoint",) if x not in given[0]),
                                             given[0] + tuple(x for x in ("waypoint", "loop") if x not in given[0]))
        runs = max(2, o.polish_runs)
        return tuple(PolishSettings(n_targets=o.polish_targets, max_evaluations=o.polish_evaluations, upsample=m,
                                    moves=sets[i % len(sets)]) for i in range(runs))

    def _anytime_polish(self, problem: PlanningProblem, plan: Plan, rng, termination: Termination
                        ) -> tuple[Plan, dict]:
        """Polish rounds until the budget is spent; the plan and its figures for ``stats.extra``."""
        import os

        from .polish import polish_rounds

        o = self.options
        if o.polish_evaluations <= 0 or not _clear_of_threats(problem.scenario, plan.positions[None]):
            return plan, {}
        seed = 0 if not isinstance(rng, (int, np.integer)) else int(rng)
        if isinstance(rng, np.random.Generator):
            base = rng.spawn(1)[0]
            round_rng = lambda r, n: [np.random.default_rng([int(base.integers(2**63)), r, i]) for i in range(n)]  # noqa: E731
        else:
            round_rng = lambda r, n: [np.random.default_rng([seed, 0xA11, r, i]) for i in range(n)]  # noqa: E731
        settings = self.anytime_polish_settings(problem)
        workers = max(1, min(len(settings), o.polish_workers if o.polish_workers > 1 else (os.cpu_count() or 1)))
        T = termination.budget.seconds
        # the selection sample grows with a seconds budget, 20,000 targets a minute (one at least), up to the option
        n_sel = o.polish_select_targets if T is None else min(o.polish_select_targets,
                                                              SELECT_PER_MINUTE * max(1, int(round(T / 60))))
        t = time.perf_counter()
        r = polish_rounds(problem, plan, settings, round_rng=lambda k: round_rng(k, len(settings)),
                          select_rng=np.random.default_rng([seed, 0x5E1EC7]),
                          select_targets=n_sel, termination=termination, workers=workers)
        return r.plan, {"polish_rounds": len(r.round_scores), "polish_round_scores": [list(x) for x in r.round_scores],
                        "polish_round_kept": list(r.round_kept), "polish_select_input": r.input_score,
                        "polish_select_score": r.score, "polish_evaluations": r.evaluations,
                        "polish_round_times": list(r.round_times), "polish_time": time.perf_counter() - t,
                        "polish_stopped": r.stopped.value, "polish_upsample": settings[0].upsample}


__all__ += ["MPSONLPPlanner"]
