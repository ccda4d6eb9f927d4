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
and reused (cached per scenario object), so repeated repairs in a PSO loop or
receding-horizon re-plans only re-solve.

Every returned path is re-integrated exactly from its headings with
:func:`trajopt_sat.vehicles.integrate_headings` (turns clipped to the limit
if rounding exceeded it) and checked with
:func:`trajopt_sat.vehicles.check_plan` at tolerance 1e-6.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from trajopt_sat.evaluation import Objective
from trajopt_sat.scenario import Scenario
from trajopt_sat.targets import TargetSet
from trajopt_sat.vehicles import Plan, Path, check_plan, integrate_headings, steer_to_waypoints

from .base import Planner, PlanningProblem, PlanResult, Status, positive_int, register
from .nlp_model import OBJECTIVES, TeamNLP, check_solver, starts_of, target_columns

# ---------------------------------------------------------------------------
# model cache: one dict of built models per scenario object

_MODELS: "weakref.WeakKeyDictionary[Scenario, dict]" = weakref.WeakKeyDictionary()

REPAIR_DEFAULTS: dict[str, Any] = {"expand": True, "mu_strategy": "adaptive", "max_iter": 300}


def _model(scenario: Scenario, **kw: Any) -> TeamNLP:
    opts = kw.get("options") or {}
    key = tuple(sorted((k, repr(v)) for k, v in kw.items() if k != "options")) + (
        tuple(sorted((k, repr(v)) for k, v in opts.items())),)
    per = _MODELS.setdefault(scenario, {})
    if key not in per:
        per[key] = TeamNLP(scenario, **kw)
    return per[key]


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
    :func:`trajopt_sat.vehicles.steer_to_waypoints` from its start state.
    """
    B, U, K, J = positive_int("n", n), len(scenario.vehicles), scenario.n_steps, waypoints
    steps = np.linspace(K / J, K - 1, J).astype(int)
    xmin, xmax, ymin, ymax = scenario.bounds
    c = rng.uniform([xmin, ymin], [xmax, ymax], size=(B, U, 1, 2))
    s = rng.uniform(0.05, 0.5, size=(B, U, 1, 1)) * (xmax - xmin)
    wps = np.clip(c + s * rng.uniform(-1, 1, size=(B, U, J, 2)), xmin, xmax)
    st = starts_of(scenario)
    _, P = steer_to_waypoints(np.tile(st[:, :2], (B, 1)), np.tile(st[:, 2], B), wps.reshape(B * U, J, 2), steps, K,
                              speed=np.tile([v.speed for v in scenario.vehicles], B),
                              max_turn_rate=np.tile([v.max_turn_rate for v in scenario.vehicles], B),
                              dt=scenario.dt, bounds=scenario.bounds)
    return P.reshape(B, U, K, 2)


def _clear_of_threats(scenario: Scenario, positions: np.ndarray) -> bool:
    for th in scenario.threats:
        act = scenario.times >= th.appears_at - 1e-9
        d2 = ((positions[..., 0] - th.position[0]) ** 2 + (positions[..., 1] - th.position[1]) ** 2)[..., act]
        if np.any(d2 < th.radius ** 2):
            return False
    return True


def _plan(scenario: Scenario, positions: np.ndarray, headings: np.ndarray) -> Plan:
    t = scenario.times
    return Plan(tuple(Path(t, positions[u], headings[u]) for u in range(len(scenario.vehicles))),
                tuple(v.name for v in scenario.vehicles))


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
                     jit: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The flyable team paths nearest (least squares) to time-stamped waypoints.

    waypoints : (B, U, J, 2) m, ``waypoints[b, u, j]`` is where UAV ``u`` of
    candidate ``b`` should be at step ``wp_steps[j]``; wp_steps : (J,)
    strictly increasing step indices in 1..K-1 of ``scenario``'s grid.
    Returns positions (B, U, K, 2) m and headings (B, U, K) rad; every
    candidate is flyable (check_plan at 1e-6) from the vehicles' start states.
    Every NLP is started from the pursuit path of
    :func:`trajopt_sat.vehicles.steer_to_waypoints`. The NLP is separable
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
    st = starts_of(scenario)
    speed = np.array([v.speed for v in scenario.vehicles])
    wmax = np.array([v.max_turn_rate for v in scenario.vehicles])
    H, P = steer_to_waypoints(np.tile(st[:, :2], (B, 1)), np.tile(st[:, 2], B), wps.reshape(B * U, -1, 2),
                              np.asarray(steps), K, speed=np.tile(speed, B), max_turn_rate=np.tile(wmax, B),
                              dt=scenario.dt, bounds=scenario.bounds)
    H = H.reshape(B, U, K)
    P = P.reshape(B, U, K, 2)
    if method == "uav":
        solver = solver or "fatrop"
        opts = dict(DEFAULTS.get(solver, {"expand": True}))
        opts.update(options or {})
        per = _MODELS.setdefault(scenario, {})
        key = ("uav", steps, solver, jit_on, tuple(sorted((k, repr(v)) for k, v in opts.items())))
        if key not in per:
            per[key] = UavRepairNLP(scenario, steps, solver=solver, options=opts, jit=jit)
        ropts = dict(opts, mu_init=10.0 * float(opts.get("mu_init", 0.1)))  # a more cautious barrier path
        rkey = key[:4] + (tuple(sorted((k, repr(v)) for k, v in ropts.items())),)

        def retry() -> UavRepairNLP:
            if rkey not in per:
                per[rkey] = UavRepairNLP(scenario, steps, solver=solver, options=ropts, jit=jit)
            return per[rkey]

        heads, usable = solve_batch(per[key], scenario, st, wps, H, P,
                                    retry=retry if solver in ("fatrop", "ipopt") else None)
    else:
        solver = solver or "ipopt"
        opts = dict(REPAIR_DEFAULTS)
        opts.update(options or {})
        nlp = _model(scenario, kind="repair", wp_steps=steps, solver=solver, options=opts)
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
                options: Mapping[str, Any] | None = None, method: str = "uav") -> Plan:
    """The flyable plan nearest (least squares) to ``waypoints``.

    waypoints : (U, J, 2) m at ``wp_steps`` (J,), or (U, K, 2) m -- a
    position per step of the scenario's grid (e.g. a rough or hand-drawn
    path) -- when ``wp_steps`` is None (the fixed start, step 0, is then
    ignored). Returns a :class:`~trajopt_sat.vehicles.Plan` that passes
    check_plan at 1e-6. solver, options, method : as :func:`repair_positions`.
    """
    w = np.asarray(waypoints, dtype=float)
    K = scenario.n_steps
    if wp_steps is None:
        if w.ndim != 3 or w.shape[1] != K:
            raise ValueError(f"without wp_steps, waypoints must have shape (U, {K}, 2), got {w.shape}")
        w, wp_steps = w[:, 1:], np.arange(1, K)
    pos, hd = repair_positions(scenario, w[None], wp_steps, solver=solver, options=options, method=method)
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


@dataclass(frozen=True)
class RefineSettings:
    """Settings of :func:`refine` (see :class:`~solvers.nlp_model.TeamNLP` for the model ones).

    solver : CasADi NLP plugin (``"ipopt"``, ``"sqpmethod"``, ...);
    solver_options : passed through (validated); max_iter : iterations per
    round; rounds : solves in a row, each from the best flyable iterate so
    far; objective : ``"auto"`` (from the problem) or one of
    ``"cdp"``, ``"g1"``, ``"g2"``; max_guide_targets : at most this many
    guide targets in the surrogate; footprint_order, margin, smoothing : model
    settings; seed : draws the guide subsample.
    """

    solver: str = "ipopt"
    solver_options: Mapping[str, Any] | None = None
    max_iter: int = 100
    rounds: int = 1
    objective: str = "auto"
    max_guide_targets: int = 1000
    footprint_order: int = 2
    margin: float = 5.0
    smoothing: float = 1e-5
    seed: int = 0

    def __post_init__(self) -> None:
        check_solver(self.solver)
        positive_int("max_iter", self.max_iter)
        positive_int("rounds", self.rounds)
        positive_int("max_guide_targets", self.max_guide_targets)
        positive_int("footprint_order", self.footprint_order)
        if self.objective != "auto" and self.objective not in OBJECTIVES[1:]:
            raise ValueError(f"objective must be 'auto' or one of {OBJECTIVES[1:]}, got {self.objective!r}")
        if not (self.margin >= 0 and math.isfinite(self.margin)):
            raise ValueError(f"margin must be >= 0 m, got {self.margin!r}")
        if not (self.smoothing >= 0 and math.isfinite(self.smoothing)):
            raise ValueError(f"smoothing must be >= 0, got {self.smoothing!r}")


@dataclass(frozen=True, eq=False)
class RefineResult:
    """What :func:`refine` returns.

    plan : the best flyable plan (at worst the warm start); status : the
    solver's canonical status, or NOT_IMPROVED when the warm start is
    returned; score, warm_score : evaluator scores on the score sets;
    surrogate_before / surrogate_after : the surrogate (diagnostic only, never
    a score); iterations, solve_time (s), build_time (s, 0 when the model
    was cached); return_status : the back end's own code.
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

    @property
    def improved(self) -> bool:
        return self.score > self.warm_score


def _solver_opts(settings: RefineSettings) -> dict:
    import casadi as ca

    opts = dict(settings.solver_options or {})
    if settings.solver == "ipopt" or "max_iter" in ca.nlpsol_options(settings.solver):
        opts.setdefault("max_iter", settings.max_iter)
    return opts


def refine(problem: PlanningProblem, warm_start: Plan, settings: RefineSettings | None = None) -> RefineResult:
    """Local ascent of the smooth surrogate from a flyable ``warm_start``.

    The surrogate uses the problem's guide targets only; the result is
    scored by the evaluator on the score sets and never scores below
    ``warm_start`` (then it *is* the warm start, status NOT_IMPROVED).
    Raises ValueError for a warm start that is not flyable or a start state
    from which no flyable path exists.
    """
    s = settings or RefineSettings()
    sc = problem.scenario
    feas = check_plan(warm_start, sc.vehicles, sc.bounds, tol=1e-6)
    if not feas.ok:
        raise ValueError(f"warm start is not flyable: {feas.summary()} (repair it first with repair_plan)")
    check_start_feasible(sc)
    kind = objective_kind(problem.objective) if s.objective == "auto" else s.objective
    rng = np.random.default_rng(s.seed)
    targets, weights = guide_targets(problem, s.max_guide_targets, rng)
    n_before = len(_MODELS.get(sc, {}))
    nlp = _model(sc, kind=kind, n_targets=targets.n, solver=s.solver, options=_solver_opts(s),
                 footprint_order=s.footprint_order, margin=s.margin, smoothing=s.smoothing)
    build_time = nlp.build_time if len(_MODELS.get(sc, {})) > n_before else 0.0
    cols = target_columns(sc, targets, kind)
    st = starts_of(sc)
    warm_score = problem.score_plan(warm_start)
    sur0 = float(nlp.surrogate(warm_start.positions[None], cols, weights, gradient=False)[0][0])
    scale = 100.0 / max(abs(sur0), 1e-12) if kind != "cdp" else 100.0
    p = nlp.params(st, columns=cols, weights=weights, scale=scale)
    best_plan, best_score, best_sur = warm_start, warm_score, sur0
    status, rs, iters, t_solve, msg = Status.NOT_IMPROVED, "", 0, 0.0, ""
    cur = warm_start
    for _ in range(s.rounds):
        w0 = nlp.layout.pack(cur.headings, cur.positions)
        if nlp.layout.n_extra:
            w0[nlp.layout.n_path:] = nlp.hazards(w0, p)
        sol = nlp.solve(w0, p)
        iters += sol.iterations
        t_solve += sol.solve_time
        rs = sol.return_status
        pos, hd, ok = make_flyable(sc, sol.headings, st)
        if not ok:
            try:
                cand = repair_plan(sc, sol.positions)
            except ValueError as exc:
                msg = f"iterate could not be made flyable: {exc}"
                break
        else:
            cand = _plan(sc, pos, hd)
        sc_new = problem.score_plan(cand)
        if sc_new > best_score:
            best_plan, best_score = cand, sc_new
            best_sur = float(nlp.surrogate(cand.positions[None], cols, weights, gradient=False)[0][0])
            status = sol.status
            cur = cand
        else:
            break
    if best_plan is warm_start:
        status = Status.NOT_IMPROVED
        msg = msg or f"the solve ({rs}) did not beat the warm start by the evaluator; warm start returned"
    return RefineResult(best_plan, status, best_score, warm_score, sur0, best_sur, iters, t_solve, build_time, rs, msg)


# ---------------------------------------------------------------------------
# planners


def _refine_settings(o: RefineSettings) -> RefineSettings:
    """The plain :class:`RefineSettings` part of a planner's options (which extend it)."""
    return RefineSettings(**{f.name: getattr(o, f.name) for f in fields(RefineSettings)})


def _validate_refine_options(o: RefineSettings) -> None:
    """Checks beyond :meth:`RefineSettings.__post_init__`: the solver options' type and names."""
    if o.solver_options is not None and not isinstance(o.solver_options, Mapping):
        raise ValueError(f"option solver_options must be a mapping, got {type(o.solver_options).__name__}")
    # validate the back-end options now (unknown ones raise naming them)
    from .nlp_model import solver_options as _so

    _so(o.solver, _solver_opts(_refine_settings(o)), hessian="limited-memory")


@register
class NLPRefinePlanner(Planner):
    """Refine a warm start (given, or a ladder) by the CasADi NLP; see :func:`refine`.

    Options: solver, solver_options, max_iter, rounds, objective,
    max_guide_targets, footprint_order, margin, smoothing, seed (as in
    :class:`RefineSettings`) and ``warm``: the pattern used when no warm
    start is given (``"ladder"`` or ``"ladder-noprior"``).
    """

    name = "nlp-refine"

    @dataclass(frozen=True)
    class Options(RefineSettings):
        warm: str = "ladder"

    def _validate(self, o) -> None:
        if o.warm not in ("ladder", "ladder-noprior"):
            raise ValueError(f"option warm must be 'ladder' or 'ladder-noprior', got {o.warm!r}")
        _validate_refine_options(o)

    def plan(self, problem: PlanningProblem, *, rng=None, warm_start: Plan | None = None, progress=None) -> PlanResult:
        from .patterns import ladder_plan

        t0 = time.perf_counter()
        warm = warm_start if warm_start is not None else ladder_plan(problem.scenario,
                                                                     use_prior=self.options.warm == "ladder")
        res = refine(problem, warm, _refine_settings(self.options))
        if progress is not None:
            progress(1, res.score)
        out = self._finish(self.name, problem, res.plan, res.status, [res.warm_score, res.score], t0, 2,
                           res.iterations, res.message, return_status=res.return_status,
                           solve_time=res.solve_time, build_time=res.build_time,
                           surrogate_before=res.surrogate_before, surrogate_after=res.surrogate_after)
        return out


__all__ = ["random_flyable_positions", "repair_positions", "repair_plan", "refine", "RefineSettings", "RefineResult", "make_flyable",
           "check_start_feasible", "objective_kind", "guide_targets", "NLPRefinePlanner"]


@register
class MPSONLPPlanner(Planner):
    """The modified PSO with NLP repair (``mpso``, ``repair="nlp"``), then :func:`refine` of its best particle.

    Options: particles, iterations, waypoint_every (the swarm), pso_options
    (any other option of ``mpso``, passed through and validated by it), and
    the refinement options of ``nlp-refine`` (solver, solver_options,
    max_iter, rounds, objective, max_guide_targets, footprint_order, margin,
    smoothing, seed), and ``patterns``: pattern planners (e.g. ``"ladder"``,
    ``"trail"``) whose plans compete with the swarm's best particle for the
    refinement -- the evaluator scores all of them on the score sets and the
    best is refined, so the result is never worse (on the score sets) than
    the best pattern or the swarm. A pattern planner that cannot plan the
    scenario (e.g. ``trail`` on a map without trails) is skipped and named
    in the result's ``stats.extra["patterns_skipped"]``. The history is the
    swarm's best score per iteration followed by the refined score.

    The swarm uses the waypoint form of the attraction
    (:data:`SWARM_DEFAULTS`: ``attraction="uncovered"``, ``max_velocity=2``,
    the attraction clipped with the PSO terms, not fading) unless ``pso_options`` says
    otherwise: with the path form (``mpso``'s default) the small NLP-repaired
    swarm reached higher scores on the planning sets that generalised worse
    (Chapter 3, 5 seeds, 16 x 3 + 100 iterations: G 3.30e9 on the evaluation
    targets against 3.50e9 with the waypoint form).
    """

    name = "mpso-nlp"
    #: options of the internal ``mpso`` swarm that differ from ``mpso``'s defaults
    SWARM_DEFAULTS = MappingProxyType({"attraction": "uncovered", "max_velocity": 2.0, "clip_attraction": True,
                                       "attraction_decay": 1.0})

    @dataclass(frozen=True)
    class Options(RefineSettings):
        particles: int = 32
        iterations: int = 5
        waypoint_every: int = 6
        pso_options: Mapping[str, Any] | None = None
        patterns: tuple = ("ladder", "trail")

    @property
    def pattern_names(self) -> tuple[str, ...]:
        """The ``patterns`` option as a tuple of planner names."""
        p = self.options.patterns
        return (p,) if isinstance(p, str) else tuple(p or ())

    def _validate(self, o) -> None:
        _validate_refine_options(o)
        from .base import available_planners

        for name in self.pattern_names:
            if name not in available_planners() or name in ("mpso-nlp", "nlp-refine", "pso", "mpso"):
                raise ValueError(f"option patterns: {name!r} is not a pattern planner")
        if o.pso_options is not None and not isinstance(o.pso_options, Mapping):
            raise ValueError(f"option pso_options must be a mapping, got {type(o.pso_options).__name__}")
        self._swarm()  # validates the swarm options (unknown ones raise naming them)

    def _swarm(self) -> Planner:
        from .base import get_planner

        o = self.options
        given = dict(o.pso_options or {})
        for k in ("repair", "particles", "iterations", "waypoint_every"):
            if k in given:
                raise ValueError(f"option pso_options must not set {k!r}: it is set by planner {self.name!r}")
        extra = {**self.SWARM_DEFAULTS, **given}
        return get_planner("mpso", repair="nlp", particles=o.particles, iterations=o.iterations,
                           waypoint_every=o.waypoint_every, **extra)

    def plan(self, problem: PlanningProblem, *, rng=None, warm_start: Plan | None = None, progress=None) -> PlanResult:
        from .base import get_planner

        t0 = time.perf_counter()
        swarm = self._swarm().plan(problem, rng=rng, warm_start=warm_start, progress=progress)
        # the swarm's best competes with the pattern plans for the refinement
        start, start_score, start_name = swarm.plan, swarm.score, "swarm"
        skipped: dict[str, str] = {}
        for name in self.pattern_names:
            try:
                pat = get_planner(name).plan(problem, rng=rng)
            except ValueError as exc:  # the pattern does not apply to this scenario
                skipped[name] = str(exc)
                continue
            if pat.score > start_score:
                start, start_score, start_name = pat.plan, pat.score, name
        res = refine(problem, start, _refine_settings(self.options))
        if progress is not None:
            progress(len(swarm.history), res.score)
        status = res.status if res.status is not Status.NOT_IMPROVED else swarm.status
        if res.status is Status.NOT_IMPROVED and not swarm.status.ok:
            status = swarm.status
        return self._finish(self.name, problem, res.plan, status, list(swarm.history) + [res.score], t0,
                            swarm.stats.evaluations + 2, swarm.stats.iterations + res.iterations, res.message,
                            swarm_score=swarm.score, swarm_status=swarm.status.value, refine_status=res.status.value,
                            refined_from=start_name, refined_from_score=start_score, patterns_skipped=skipped,
                            return_status=res.return_status, refine_time=res.solve_time, build_time=res.build_time,
                            surrogate_before=res.surrogate_before, surrogate_after=res.surrogate_after)


__all__ += ["MPSONLPPlanner"]
