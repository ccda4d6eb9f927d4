"""Evaluator-level polish: a derivative-free local search on a flyable plan.

:func:`polish` improves a flyable, threat-clear team plan as scored by the
evaluator itself (:func:`trajopt_sat.evaluation.score_batch`, never a
surrogate). The decision variables are the per-step heading increments of
every UAV (rad per step, clipped to the turn limit). A candidate move adds a
smooth raised-cosine perturbation over a window of steps of one UAV:

* ``"shift"`` -- a local sideways displacement of the track by about ``A``
  metres (heading perturbation ``y'/v`` for a bump ``y`` of height ``A``);
  the track returns to its old heading after the window;
* ``"swing"`` -- a heading bump over the window: the rest of the track is
  shifted sideways by about ``A`` metres;
* ``"turn"`` -- a turn-rate bump: the rest of the track is rotated so that
  the point one window later moves by about ``A`` metres;
* ``"waypoint"`` (not in the default selection) -- the track's own
  positions every ``waypoint_every`` steps are its waypoints; one run of
  them (as many as the window holds, raised-cosine weights) is moved by
  ``A`` metres in a random direction, and the UAV is flown from the waypoint
  before the run through the moved and the remaining waypoints by the
  pursuit steering of :func:`trajopt_sat.vehicles.steer_to_waypoints`
  (the track before that waypoint is kept);
* ``"loop"`` (not in the default selection) -- a whole loop at a constant
  turn rate (1, 1.5 or 2 times the tightest loop's duration) is inserted
  at a step, so the UAV loiters there and flies the rest of its track
  later (its last samples are dropped); or, at random instead, the track
  is cut from a step to where its turns first add up to a whole turn (a
  step drawn among those whose cut has a chord within the step length
  ``A`` plus a turn radius; a loop is inserted when there is none): the
  rest of the track comes earlier with its headings kept, and the freed
  samples at the end circle at the turn limit. These moves change *when* the track
  is flown, which the bump moves cannot: on G1, seeing a target for longer
  is worth more than one pass (with Chapter 3's tracker and 3 m looks
  every 10 s, a 10-minute stare from the start adds up to 1.7 times the
  information of a one-minute pass).

Every candidate is re-integrated exactly from the start state
(:func:`trajopt_sat.paths.integrate_headings`, constant-speed arcs);
candidates that leave the region or enter a threat's kill radius (while it
is active) are discarded before scoring.

Optional guards against fitting the polish sample's noise: ``min_z`` accepts
a gain only beyond that many standard errors of the paired difference to the
incumbent (estimated from 100 groups of the sample's targets), and
``check_targets`` draws a second fresh sample on which the best improving
candidates (``check_top``) must also beat the incumbent.

The scheme is a (1+lambda) evolution strategy with a success rule on the
step length ``A``: each round scores ``batch_size`` candidates around the
incumbent (plus sums of the best improving moves, which often act on
different UAVs or windows), accepts the best if it beats the incumbent,
grows the step on success and shrinks it on failure. It stops at the
evaluation budget, the minimum step or the wall-time budget.

Candidates are scored on a *polish sample*: by default a fresh sample of
``n_targets`` targets drawn from the scenario (ids above every id of the
problem's own sets), with the problem's objective and common-random-number
seed, so that comparisons between candidates are low-noise. The returned plan
is never worse than the input on the polish sample.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, fields, replace
from typing import Sequence

import numpy as np

from trajopt_sat.evaluation import kill_steps, score_batch
from trajopt_sat.scenario import Scenario
from trajopt_sat.targets import TargetSet
from trajopt_sat.paths import Path, Plan, check_plan, integrate_headings
from trajopt_sat.steering import steer_to_waypoints

from trajopt_sat.planning import Planner, PlanningProblem, PlanResult, Status, Termination, get_planner
from .nlp_model import starts_of
from .waypoints import waypoint_steps

MOVES = ("shift", "swing", "turn", "waypoint", "loop")
#: the move kinds used unless the settings say otherwise
DEFAULT_MOVES = ("shift", "swing", "turn")
#: target groups of the paired standard error behind ``min_z``
Z_GROUPS = 100


def _check_positive_int(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"polish setting {name} must be a positive integer, got {value!r}")
    return int(value)


def _check_positive(name: str, value, *, allow_none: bool = False, allow_inf: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"polish setting {name} must be a positive number, got {value!r}")
    v = float(value)
    if not (v > 0) or (math.isinf(v) and not allow_inf) or math.isnan(v):
        raise ValueError(f"polish setting {name} must be a positive {'' if allow_inf else 'finite '}number, "
                         f"got {value!r}")
    return v


@dataclass(frozen=True)
class PolishSettings:
    """Settings of :func:`polish` (validated: a bad value raises ValueError naming the field).

    n_targets : size of the default polish sample (targets drawn fresh from
        the scenario); ignored when the caller passes its own target sets.
    batch_size : random candidates per round (lambda).
    max_evaluations : budget of scored candidate plans (the input counts one).
    max_seconds : wall-time budget in s (None: none); checked between rounds,
        so a round in progress finishes. A run stopped by it depends on the
        machine's speed; the other stops are deterministic.
    initial_step : first step length A in m (None: half the sensor's
        largest detection range).
    min_step : when the step falls below this many m (None:
        ``initial_step / 50``) the search restarts from ``initial_step``
        around the incumbent, or stops once ``restarts`` restarts are used.
    restarts : restarts allowed after the step has collapsed (0: stop at the
        first collapse).
    max_step : the step never grows beyond this many m (None:
        ``4 * initial_step``).
    grow, shrink : step factors after an accepted / a failed round
        (grow > 1, 0 < shrink < 1).
    widths : window lengths of the moves in s (each at least two steps of
        the scenario's grid once rounded).
    moves : the move kinds used (see the module docstring), drawn uniformly.
    combine : at most this many of a round's improving moves are summed
        into extra candidates (top 2, top 3, ...); 1 disables combining.
    min_gain : a candidate is accepted only if it beats the incumbent by more
        than this (in the objective's units; 0: any strict improvement).
    waypoint_every : spacing in steps of the waypoints of the ``"waypoint"``
        move (its run covers ``round(window / waypoint_every)`` waypoints, at
        least one).
    check_targets : size of a second fresh sample (ids above the polish
        sample's) on which a round's best improving candidates must also
        beat the incumbent to be accepted (0: no check).
    check_top : how many of a round's best improving candidates are tried on
        the check sample, best first; the first that passes is accepted.
    min_z : accept a gain only when it exceeds ``min_z`` standard errors of
        the paired difference to the incumbent on the polish sample (0: off).
    upsample : score every candidate on the grid ``upsample`` times finer
        than the problem's (the arcs between samples are exact, so this is
        the evaluator's score of the plan when the sensor looks ``upsample``
        times per planning step); the polish sample is drawn on that grid.
        1: the problem's grid.
    resample_every : draw a new polish sample every this many rounds and
        re-score the incumbent on it (0: one sample throughout). A move is
        then accepted on targets its predecessors were not selected on, so
        the accepted moves do not accumulate the noise of one sample.
    """

    n_targets: int = 5000
    batch_size: int = 32
    max_evaluations: int = 1200
    max_seconds: float | None = None
    initial_step: float | None = None
    min_step: float | None = None
    max_step: float | None = None
    grow: float = 1.5
    shrink: float = 0.6
    widths: tuple[float, ...] = (300.0, 600.0, 1200.0, 2400.0)
    moves: tuple[str, ...] = DEFAULT_MOVES
    waypoint_every: int = 6
    combine: int = 6
    min_gain: float = 0.0
    restarts: int = 2
    check_targets: int = 0
    check_top: int = 3
    min_z: float = 0.0
    upsample: int = 1
    resample_every: int = 0

    def __post_init__(self) -> None:
        for name in ("n_targets", "batch_size", "max_evaluations", "combine", "waypoint_every", "check_top",
                     "upsample"):
            _check_positive_int(name, getattr(self, name))
        e = self.resample_every
        if isinstance(e, bool) or not isinstance(e, (int, np.integer)) or e < 0:
            raise ValueError(f"polish setting resample_every must be a non-negative integer, got {e!r}")
        c = self.check_targets
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c < 0:
            raise ValueError(f"polish setting check_targets must be a non-negative integer, got {c!r}")
        r = self.restarts
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
            raise ValueError(f"polish setting restarts must be a non-negative integer, got {r!r}")
        _check_positive("max_seconds", self.max_seconds, allow_none=True, allow_inf=True)
        for name in ("initial_step", "min_step", "max_step"):
            _check_positive(name, getattr(self, name), allow_none=True)
        if not (_check_positive("grow", self.grow) > 1):
            raise ValueError(f"polish setting grow must be > 1, got {self.grow!r}")
        if not (_check_positive("shrink", self.shrink) < 1):
            raise ValueError(f"polish setting shrink must lie in (0, 1), got {self.shrink!r}")
        w = (self.widths,) if isinstance(self.widths, (int, float, np.number)) else self.widths
        try:
            w = tuple(w)
        except TypeError:
            raise ValueError(f"polish setting widths must be positive durations in s, got {self.widths!r}") from None
        if not w:
            raise ValueError(f"polish setting widths must be positive durations in s, got {self.widths!r}")
        for x in w:
            _check_positive("widths", x)
        object.__setattr__(self, "widths", tuple(float(x) for x in w))
        mv = (self.moves,) if isinstance(self.moves, str) else tuple(self.moves)
        if not mv or any(m not in MOVES for m in mv):
            raise ValueError(f"polish setting moves must be a non-empty selection of {MOVES}, got {self.moves!r}")
        object.__setattr__(self, "moves", mv)
        z = self.min_z
        if isinstance(z, bool) or not isinstance(z, (int, float, np.integer, np.floating)) or not (
                math.isfinite(float(z)) and float(z) >= 0):
            raise ValueError(f"polish setting min_z must be a non-negative number, got {z!r}")
        g = self.min_gain
        if isinstance(g, bool) or not isinstance(g, (int, float, np.integer, np.floating)) or not (
                math.isfinite(float(g)) and float(g) >= 0):
            raise ValueError(f"polish setting min_gain must be a non-negative number, got {g!r}")
        if self.initial_step is not None:
            lo = self.min_step if self.min_step is not None else self.initial_step / 50
            hi = self.max_step if self.max_step is not None else 4 * self.initial_step
            if not (lo <= self.initial_step <= hi):
                raise ValueError(f"polish setting initial_step must lie in [min_step, max_step] = [{lo}, {hi}] m, "
                                 f"got {self.initial_step!r}")
        if self.min_step is not None and self.max_step is not None and self.min_step > self.max_step:
            raise ValueError(f"polish setting min_step {self.min_step!r} m exceeds max_step {self.max_step!r} m")


@dataclass(frozen=True, eq=False)
class PolishResult:
    """What :func:`polish` returns.

    plan : the incumbent (the input plan object itself when no move was
        accepted); status : SUCCESS (stopped at the minimum step),
        MAX_ITERATIONS (evaluation budget), TIME_LIMIT, or NOT_IMPROVED (no
        move accepted, whatever the stop); score / initial_score : the
        objective on the polish sample after / before (mean over its sets;
        with ``resample_every``, both on the last sample drawn);
        evaluations : candidate plans scored (the input included); accepted :
        moves accepted (a combined candidate counts one); rounds : rounds
        run; rejected : candidates discarded unscored (outside the region or
        inside a kill radius); history : incumbent score after each round
        (entry 0 = the input); step : the final step length in m;
        wall_time : s; n_targets : targets in the polish sample.
    """

    plan: Plan
    status: Status
    score: float
    initial_score: float
    evaluations: int
    accepted: int
    rounds: int
    rejected: int
    history: tuple[float, ...]
    step: float
    wall_time: float
    n_targets: int
    message: str = ""

    @property
    def improved(self) -> bool:
        return self.score > self.initial_score

    @property
    def gain(self) -> float:
        return self.score - self.initial_score


# ---------------------------------------------------------------------------
# helpers


def _ids_above(top: int) -> int:
    """The first id of a fresh sample whose ids must all exceed ``top - 1``: the next whole million after
    ``top``, plus a million."""
    return int(math.ceil(top / 1_000_000) * 1_000_000) + 1_000_000


def _top_id(sets: Sequence[TargetSet]) -> int:
    """One more than the largest id of ``sets`` (0 when they hold no target)."""
    return max((int(s.ids.max()) for s in sets if s.n), default=-1) + 1


def polish_sample(problem: PlanningProblem, n_targets: int, rng: np.random.Generator,
                  above: Sequence[TargetSet] = (), scenario: Scenario | None = None) -> TargetSet:
    """A fresh sample of ``n_targets`` targets on the problem's grid (or ``scenario``'s), ids above all of the
    problem's ids (and above those of the sets ``above``)."""
    offset = _ids_above(_top_id(problem.guide_sets + problem.score_sets + tuple(above)))
    return (problem.scenario if scenario is None else scenario).sample_targets(int(n_targets), rng, id_offset=offset)


def upsampled(scenario: Scenario, headings: np.ndarray, m: int) -> np.ndarray:
    """Exact positions (..., U, (K-1) m + 1, 2) m of team headings (..., U, K) rad on the grid ``m`` times finer.

    Between two samples a path is a constant-speed arc of constant turn rate,
    so its heading is linear in time there: the finer samples lie on the
    same arcs (:func:`trajopt_sat.paths.resample_plan` does the same per plan).
    """
    h = np.asarray(headings, float)
    f = np.arange(m) / m
    hf = (h[..., :-1, None] + np.diff(h, axis=-1)[..., None] * f).reshape(h.shape[:-1] + (-1,))
    hf = np.concatenate([hf, h[..., -1:]], axis=-1)
    st = starts_of(scenario)
    xy = np.broadcast_to(st[:, :2], h.shape[:-1] + (2,))
    speed = np.broadcast_to(scenario.team.speeds, h.shape[:-1])
    return integrate_headings(xy, hf, speed, scenario.dt / m)


def _turn_limits(scenario: Scenario) -> np.ndarray:
    """(U,) largest heading change per step, rad (a hair inside the limit)."""
    return scenario.team.turn_rates * scenario.dt * (1 - 1e-9)


def _integrate(scenario: Scenario, incr: np.ndarray, starts: np.ndarray, lim: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Exact positions (..., U, K, 2) m and headings (..., U, K) rad of heading increments (..., U, K-1)."""
    d = np.clip(incr, -lim[:, None], lim[:, None])
    h0 = np.broadcast_to(starts[:, 2, None], d.shape[:-1] + (1,))
    h = np.concatenate([h0, h0 + np.cumsum(d, axis=-1)], axis=-1)
    speed = np.broadcast_to(scenario.team.speeds, h.shape[:-1])
    xy = np.broadcast_to(starts[:, :2], h.shape[:-1] + (2,))
    return integrate_headings(xy, h, speed, scenario.dt), h


def _valid(scenario: Scenario, pos: np.ndarray) -> np.ndarray:
    """(B,) candidates (B, U, K, 2) inside the region and outside every active kill radius."""
    xmin, xmax, ymin, ymax = scenario.bounds
    x, y = pos[..., 0], pos[..., 1]
    ok = ((x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax)).all(axis=(1, 2))
    if scenario.threats:
        ok &= (kill_steps(pos, scenario, scenario.times)[0] == scenario.n_steps).all(axis=1)
    return ok


def _threat_hit(scenario: Scenario, positions: np.ndarray) -> str | None:
    times = scenario.times
    for i, th in enumerate(scenario.threats):
        inside = th.inside(positions, times)
        if inside.any():
            u, k = np.argwhere(inside)[0]
            return f"UAV {int(u)} is inside threat {i}'s kill radius at sample {int(k)}"
    return None


def _bump_increments(kind: str, amp: float, width: int, speed: float, dt: float) -> np.ndarray:
    """Heading increments (width,) rad per step of one move of size ``amp`` m over ``width`` steps."""
    s = (np.arange(width + 1)) / width  # 0..1 over the window, heading samples
    c = 0.5 * (1 - np.cos(2 * np.pi * s))  # raised cosine, 0 at both ends, peak 1
    T = width * dt  # window, s
    if kind == "shift":
        # lateral bump y(t) = amp * c; heading perturbation y'/v
        dy = amp * np.pi / T * np.sin(2 * np.pi * s)  # dy/dt, m/s
        psi = np.arcsin(np.clip(dy / speed, -0.999, 0.999))
        return np.diff(psi)
    if kind == "swing":
        # heading bump whose integral shifts the rest of the track by ~amp
        theta = amp / (speed * T / 2)
        psi = min(theta, math.pi / 2) * c if theta >= 0 else max(theta, -math.pi / 2) * c
        return np.diff(psi)
    # turn: a turn-rate bump of total rotation amp / (speed * T)
    theta = float(np.clip(amp / (speed * T), -math.pi / 2, math.pi / 2))
    w = c[1:] / c[1:].sum()
    return theta * w


#: loop sizes of the ``"loop"`` move, in multiples of the tightest loop's steps
LOOP_SIZES = (1.0, 1.5, 2.0)
#: a heading change counted as a whole turn by the ``"loop"`` move (2 pi, less rounding)
WHOLE_TURN = 2 * math.pi * (1 - 1e-9)


def _loop_increments(inc: np.ndarray, c0: int, size: int, insert: bool, lim: float, max_chord: float,
                     pos: np.ndarray) -> np.ndarray | None:
    """Heading increments (K-1,) rad of one UAV with a whole loop inserted at, or cut from, step ``c0``.

    insert : a loop of ``ceil(2 pi / lim) * LOOP_SIZES[size]`` steps at a
        constant turn rate (the sign of the increment at ``c0``) is flown
        from step ``c0``; the rest of the track is the same track, later by
        the loop's duration (its last steps are dropped).
    otherwise : the increments from ``c0`` on are cut up to where their sum
        first reaches a whole turn; the cut steps are replaced by one step
        turning by the remainder (or the remainder joins the next step's
        turn, when that stays within the limit), so the rest of the track
        keeps its headings and comes earlier, displaced by the chord of the
        cut (None when that chord exceeds ``max_chord`` m or no whole turn
        is reached); the freed steps at the end circle at the turn limit.
    """
    n_inc = inc.size
    if insert:
        n = int(math.ceil(2 * math.pi / lim * (1 + 1e-9) * LOOP_SIZES[size]))
        sign = 1.0 if inc[min(c0, n_inc - 1)] >= 0 else -1.0
        loop = np.full(n, sign * 2 * math.pi / n)
        return np.concatenate([inc[:c0], loop, inc[c0:]])[:n_inc]
    cum = np.cumsum(inc[c0:])
    hit = np.flatnonzero(np.abs(cum) >= WHOLE_TURN)
    if hit.size == 0:
        return None
    w = int(hit[0])  # increments c0 .. c0 + w (w + 1 of them) make a whole turn
    if np.hypot(*(pos[c0 + w + 1] - pos[c0])) > max_chord:
        return None
    rest = cum[w] - math.copysign(2 * math.pi, cum[w])
    tail = inc[c0 + w + 1:].copy()
    if tail.size and abs(tail[0] + rest) <= lim:  # the remainder joins the next step: w + 1 steps freed
        tail[0] += rest
        head = inc[:c0]
    else:  # one step turns by the remainder: w steps freed
        head = np.concatenate([inc[:c0], [rest]])
    circle = np.full(n_inc - head.size - tail.size, math.copysign(lim, inc[-1]))
    return np.concatenate([head, tail, circle])


def _loop_cuts(inc: np.ndarray, pos: np.ndarray, max_chord: float) -> np.ndarray:
    """Steps ``c0`` from which the increments ``inc`` (K-1,) first add up to a whole turn within a chord of
    ``max_chord`` m of the track ``pos`` (K, 2): where the ``"loop"`` move can cut (ascending)."""
    cum = np.concatenate([[0.0], np.cumsum(inc)])
    j = np.arange(inc.size)
    # turned[c0, k]: the increments c0 .. k (k >= c0) add up to a whole turn
    turned = (np.abs(cum[None, 1:] - cum[:-1, None]) >= WHOLE_TURN) & (j[None, :] >= j[:, None])
    first = np.argmax(turned, axis=1)  # the last increment of the first whole turn from each step
    c0 = np.flatnonzero(turned[j, first])
    chord = np.hypot(*(pos[first[c0] + 1] - pos[c0]).T)
    return c0[chord <= max_chord].astype(np.int64)


def _waypoint_increments(scenario: Scenario, u: int, pos: np.ndarray, head: np.ndarray, wp_steps: np.ndarray,
                         j: int, m: int, offset: np.ndarray, lim: float) -> np.ndarray:
    """Heading increments (K-1,) rad of UAV ``u`` re-steered through moved waypoints.

    The waypoints are the track's own positions ``pos`` (K, 2) m at the steps
    ``wp_steps``; waypoints ``j .. j+m-1`` are displaced by ``offset`` (2,) m
    (raised-cosine weights over the ``m`` waypoints). The track is kept up to
    the waypoint before ``j`` and flown from there through the remaining
    waypoints by :func:`trajopt_sat.vehicles.steer_to_waypoints` (pursuit,
    turn clipped to the limit, turning inward at the region's edge).
    """
    K = pos.shape[0]
    v = scenario.vehicles[u]
    k0 = int(wp_steps[j - 1]) if j > 0 else 0
    wps = pos[wp_steps[j:]].copy()
    wt = np.sin(np.pi * (np.arange(m) + 1) / (m + 1)) if m > 1 else np.ones(1)
    n = min(m, wps.shape[0])
    wps[:n] += wt[:n, None] * offset[None]
    H, _ = steer_to_waypoints(pos[k0][None], np.array([head[k0]]), wps[None], wp_steps[j:] - k0, K - k0,
                              speed=v.speed, max_turn_rate=v.max_turn_rate, dt=scenario.dt, bounds=scenario.bounds)
    h = np.concatenate([head[:k0 + 1], H[0, 1:]])
    return np.clip(np.diff(h), -lim, lim)


# ---------------------------------------------------------------------------
# the search


def polish(problem: PlanningProblem, plan: Plan, settings: PolishSettings | None = None, *,
           targets: TargetSet | Sequence[TargetSet] | None = None,
           rng: np.random.Generator | int | None = 0, termination: Termination | None = None,
           **overrides) -> PolishResult:
    """Improve a flyable, threat-clear ``plan`` by a derivative-free evaluator search.

    problem : the scenario (its grid), the objective and the CRN seed; its
        target sets are not used for scoring (only their ids, to keep the
        polish sample's ids apart).
    plan : flyable on the problem's grid (check_plan at 1e-6) and clear of
        every active kill radius; otherwise ValueError.
    settings : :class:`PolishSettings`; keyword ``overrides`` replace single
        fields (``polish(pb, plan, max_evaluations=500)``).
    targets : the polish sample (one set, or several: the score is their
        mean); None draws ``settings.n_targets`` fresh targets with ``rng``.
    rng : seed or Generator; the polish sample and the moves come from two
        independent streams spawned from it, so a run is reproducible.
    termination : a running budget (:class:`trajopt_sat.planning.Termination`)
        shared with the caller: its seconds and evaluations are checked
        between rounds, and every scored candidate is counted in it.

    Returns a :class:`PolishResult`; its plan passes check_plan at 1e-6 and is
    threat-clear, and its score on the polish sample is never below the input's.
    """
    t0 = time.perf_counter()
    s = settings or PolishSettings()
    if overrides:
        known = {f.name for f in fields(PolishSettings)}
        bad = sorted(set(overrides) - known)
        if bad:
            raise ValueError(f"unknown polish setting(s) {bad}; known: {sorted(known)}")
        s = PolishSettings(**{**{f.name: getattr(s, f.name) for f in fields(PolishSettings)}, **overrides})
    sc = problem.scenario
    U, K = len(sc.vehicles), sc.n_steps
    feas = check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6)
    if not feas.ok:
        raise ValueError(f"plan to polish is not flyable: {feas.summary()}")
    if plan.positions.shape[1] != K or not np.allclose(plan.times, sc.times, atol=1e-6):
        raise ValueError(f"plan has {plan.positions.shape[1]} samples (dt={plan.dt:.6g} s), the problem's grid "
                         f"{K} (dt={sc.dt:.6g} s): resample the plan first")
    hit = _threat_hit(sc, plan.positions)
    if hit:
        raise ValueError(f"plan to polish is not threat-clear: {hit}")

    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    sample_rng, move_rng = gen.spawn(2)
    m_up = int(s.upsample)
    fine = sc if m_up == 1 else sc.replace(dt=sc.dt / m_up)  # the grid candidates are scored on
    K_fine = (K - 1) * m_up + 1
    if fine.n_steps != K_fine:  # pragma: no cover - a duration that is a whole number of steps stays one
        raise ValueError(f"upsample={m_up}: the finer grid has {fine.n_steps} samples, not {K_fine}")
    if targets is None:
        sets: tuple[TargetSet, ...] = (polish_sample(problem, s.n_targets, sample_rng, scenario=fine),)
    else:
        if s.resample_every:
            raise ValueError("resample_every draws its own polish samples: pass no targets with it")
        sets = (targets,) if isinstance(targets, TargetSet) else tuple(targets)
        if not sets:
            raise ValueError("targets: need at least one target set")
        for i, ts in enumerate(sets):
            if ts.n_steps != K_fine:
                raise ValueError(f"targets[{i}] have {ts.n_steps} steps, the {'problem' if m_up == 1 else 'scoring'}"
                                 f"'s grid has {K_fine}")
    n_targets = int(sum(ts.n for ts in sets))
    need_info = problem.objective.metric != "CDP"
    check_sets: tuple[TargetSet, ...] = ()
    if s.check_targets:
        check_sets = (polish_sample(problem, s.check_targets, gen.spawn(1)[0], above=sets, scenario=fine),)

    n_groups = max(2, min(Z_GROUPS, min(ts.n for ts in sets))) if s.min_z > 0 else 1

    def scores(pos: np.ndarray, hd: np.ndarray, sets=None) -> tuple[np.ndarray, np.ndarray]:
        """(B,) scores of positions (B, U, K, 2) with headings (B, U, K) and (B, n_groups) the part of each
        score due to each group of targets (target i in group i mod n_groups); the losses of UAVs to threats
        are in the score, not in the groups. sets : None for the current polish sample."""
        sets = sample[0] if sets is None else sets
        if termination is not None:
            termination.spend(pos.shape[0] * len(sets))
        if m_up > 1:
            pos = upsampled(sc, hd, m_up)
        tot = np.zeros(pos.shape[0])
        grp = np.zeros((pos.shape[0], n_groups))
        for ts in sets:
            g = np.arange(ts.n) % n_groups
            r = score_batch(pos, fine, ts, objective=problem.objective, seed=problem.seed, information=need_info,
                            groups=g, n_groups=n_groups)
            tot += r.score(problem.objective)
            grp += r.detections / r.n_targets.sum() if problem.objective.metric == "CDP" else r.g
        return tot / len(sets), grp / len(sets)

    sample = [sets]  # the current polish sample (replaced every ``resample_every`` rounds)

    def score(pos: np.ndarray, hd: np.ndarray, sets=None) -> np.ndarray:
        return scores(pos, hd, sets)[0]

    starts = starts_of(sc)
    lim = _turn_limits(sc)
    speeds = sc.team.speeds
    inc = np.clip(np.diff(plan.headings, axis=1), -lim[:, None], lim[:, None])  # (U, K-1)
    init_all, init_grp = scores(plan.positions[None], plan.headings[None])
    init_score, best_grp = float(init_all[0]), init_grp[0]
    best_check = float(score(plan.positions[None], plan.headings[None], check_sets)[0]) if check_sets else 0.0
    best_score = init_score
    evaluations, accepted, rounds, rejected = 1, 0, 0, 0
    history = [init_score]

    step0 = s.initial_step if s.initial_step is not None else 0.5 * sc.max_detection_range()
    min_step = s.min_step if s.min_step is not None else step0 / 50
    max_step = s.max_step if s.max_step is not None else 4 * step0
    step0 = float(np.clip(step0, min_step, max_step))
    step = step0
    widths = sorted({max(2, min(K - 1, int(round(w / sc.dt)))) for w in s.widths})
    wp_steps = waypoint_steps(K, s.waypoint_every)
    stop = Status.MAX_ITERATIONS
    min_gain = float(s.min_gain)
    best_inc, best_pos, best_h = None, None, None
    restarts_left = int(s.restarts)

    while True:
        if step < min_step:
            if restarts_left == 0:
                stop = Status.SUCCESS
                break
            restarts_left -= 1
            step = step0
        if evaluations >= s.max_evaluations:
            stop = Status.MAX_ITERATIONS
            break
        if s.max_seconds is not None and time.perf_counter() - t0 >= s.max_seconds:
            stop = Status.TIME_LIMIT
            break
        if termination is not None and termination.exhausted:
            stop = termination.reason()
            break
        base = inc if best_inc is None else best_inc
        if best_inc is None:
            base_pos, base_h = plan.positions, plan.headings
        else:
            base_pos, base_h = best_pos, best_h
        if s.resample_every and rounds > 0 and rounds % s.resample_every == 0:
            # a new polish sample; the incumbent is re-scored on it (one evaluation)
            sample[0] = (polish_sample(problem, s.n_targets, sample_rng, scenario=fine),)
            sc_new, grp_new = scores(base_pos[None], base_h[None])
            best_score, best_grp = float(sc_new[0]), grp_new[0]
            evaluations += 1
            if evaluations >= s.max_evaluations:
                stop = Status.MAX_ITERATIONS
                break
        lam = min(s.batch_size, s.max_evaluations - evaluations)
        deltas = np.zeros((lam, U, K - 1))
        cuts: dict[int, np.ndarray] = {}  # per UAV, the steps a loop cut can start from (this round's incumbent)
        for j in range(lam):
            u = int(move_rng.integers(U))
            kind = s.moves[int(move_rng.integers(len(s.moves)))]
            w = widths[int(move_rng.integers(len(widths)))]
            amp = step * float(move_rng.standard_normal())
            if kind == "loop":
                size, insert = int(move_rng.integers(len(LOOP_SIZES))), bool(move_rng.integers(2))
                chord = step + float(sc.vehicles[u].turn_radius)
                # the turns as flown: an accepted bump may have stored increments beyond the limit
                flown = np.clip(base[u], -lim[u], lim[u])
                if not insert:
                    if u not in cuts:
                        cuts[u] = _loop_cuts(flown, base_pos[u], chord)
                    insert = cuts[u].size == 0  # nothing to cut: insert a loop instead
                c0 = int(move_rng.integers(0, K - 1)) if insert else int(cuts[u][move_rng.integers(cuts[u].size)])
                d = _loop_increments(flown, c0, size, insert, float(lim[u]), chord, base_pos[u])
                if d is not None:
                    deltas[j, u] = d - base[u]
                continue
            if kind == "waypoint":
                jw = int(move_rng.integers(wp_steps.size))
                ang = float(move_rng.uniform(0.0, 2 * np.pi))
                m = max(1, int(round(w / s.waypoint_every)))
                off = amp * np.array([math.cos(ang), math.sin(ang)])
                deltas[j, u] = _waypoint_increments(sc, u, base_pos[u], base_h[u], wp_steps, jw, m, off, lim[u]) \
                    - base[u]
                continue
            c0 = int(move_rng.integers(0, K - 1))
            d = _bump_increments(kind, amp, w, float(speeds[u]), sc.dt)
            n = min(d.size, K - 1 - c0)
            deltas[j, u, c0:c0 + n] = d[:n]
        pos, hd = _integrate(sc, base[None] + deltas, starts, lim)
        ok = _valid(sc, pos)
        rejected += int((~ok).sum())
        idx = np.flatnonzero(ok)
        rounds += 1
        cand_pos, cand_h, cand_inc, cand_sc, cand_grp = [], [], [], [], []
        if idx.size:
            sc_ok, g_ok = scores(pos[idx], hd[idx])
            cand_grp.append(g_ok)
            evaluations += idx.size
            cand_pos.append(pos[idx])
            cand_h.append(hd[idx])
            cand_inc.append(base[None] + deltas[idx])
            cand_sc.append(sc_ok)
            good = idx[np.argsort(-sc_ok, kind="stable")]
            good = good[np.sort(sc_ok)[::-1] > best_score + min_gain]
            m = min(s.combine, good.size, s.max_evaluations - evaluations + 1)
            if m >= 2:
                combo = np.cumsum(deltas[good[:m]], axis=0)[1:]  # top-2 .. top-m
                cpos, ch = _integrate(sc, base[None] + combo, starts, lim)
                cok = _valid(sc, cpos)
                rejected += int((~cok).sum())
                if cok.any():
                    csc, cgrp = scores(cpos[cok], ch[cok])
                    cand_grp.append(cgrp)
                    evaluations += int(cok.sum())
                    cand_pos.append(cpos[cok])
                    cand_h.append(ch[cok])
                    cand_inc.append(base[None] + combo[cok])
                    cand_sc.append(csc)
        improved = False
        if cand_sc:
            allsc = np.concatenate(cand_sc)
            if s.min_z > 0:
                # a gain counts only beyond min_z standard errors of the paired difference to the incumbent
                dg = np.concatenate(cand_grp) - best_grp[None]
                se = np.sqrt(n_groups) * dg.std(axis=1, ddof=1)
                allsc = np.where(allsc - best_score > s.min_z * se, allsc, -np.inf)
            j = int(np.argmax(allsc))
            if check_sets and allsc[j] > best_score + min_gain:
                # the best improving candidates must also beat the incumbent on the check sample
                top = np.argsort(-allsc, kind="stable")[:s.check_top]
                top = top[allsc[top] > best_score + min_gain]
                chk = score(np.concatenate(cand_pos)[top], np.concatenate(cand_h)[top], check_sets)
                passed = np.flatnonzero(chk > best_check)
                if passed.size:
                    j = int(top[passed[0]])
                    best_check = float(chk[passed[0]])
                else:
                    j = -1
            if j >= 0 and allsc[j] > best_score + min_gain:
                best_score = float(allsc[j])
                best_pos = np.concatenate(cand_pos)[j]
                best_h = np.concatenate(cand_h)[j]
                best_inc = np.concatenate(cand_inc)[j]
                best_grp = np.concatenate(cand_grp)[j]
                accepted += 1
                improved = True
        step = min(step * s.grow, max_step) if improved else step * s.shrink
        history.append(best_score)

    if best_pos is not None and s.resample_every and sample[0] is not sets:
        # the input and the incumbent compared on the last polish sample: the result is never worse there
        init_score = float(score(plan.positions[None], plan.headings[None])[0])
        evaluations += 1
        if init_score >= best_score:
            best_pos = None
            best_score = init_score
    if best_pos is None:
        out_plan, status = plan, Status.NOT_IMPROVED
        msg = (f"no move beat the input on the polish sample ({rounds} rounds, {evaluations} evaluations); "
               f"stopped: {stop.value}; the input plan is returned")
    else:
        t = sc.times
        out_plan = Plan(tuple(Path(t, best_pos[u], best_h[u]) for u in range(U)), sc.team.names)
        feas = check_plan(out_plan, sc.vehicles, sc.bounds, tol=1e-6)
        if not feas.ok or _threat_hit(sc, best_pos):  # pragma: no cover - guarded by construction
            raise AssertionError(f"polished plan is not flyable: {feas.summary()} {_threat_hit(sc, best_pos) or ''}")
        status = stop
        msg = (f"{accepted} moves accepted in {rounds} rounds: {init_score:.6g} -> {best_score:.6g} on "
               f"{n_targets} polish targets; stopped: {stop.value}")
    return PolishResult(out_plan, status, best_score, init_score, evaluations, accepted, rounds, rejected,
                        tuple(history), float(step), time.perf_counter() - t0, n_targets, msg)


# ---------------------------------------------------------------------------
# several runs, one picked on fresh targets

#: targets per chunk of a selection sample (scored chunk by chunk, to bound memory)
SELECT_CHUNK = 20_000


@dataclass(frozen=True, eq=False)
class BestOfPolish:
    """What :func:`polish_best_of` returns.

    plan : the plan to use (the picked run's, or the input plan when no
        run beat it on the selection sample, or the finish run's when it was
        kept); picked : the picked run's index (-1: the input); scores : the
        selection-sample score of every run's plan, in run order;
        input_score : the input plan's there; runs : every run's
        :class:`PolishResult`; n_select : targets in the selection sample;
        finish : the finish run's result (None: no finish run);
        finish_score : its plan's selection-sample score (None: no finish
        run, or it found no gain on its own sample); finish_kept : whether
        its plan is the one to use; input_scores : every input plan's
        selection-sample score (``input_score`` is the best of them);
        input_picked : the index of that best input plan; rounds,
        round_scores, round_picked : the runs of every further round, their
        selection-sample scores and the run each round kept (-1: none beat
        the plan it started from).
    """

    plan: Plan
    picked: int
    scores: tuple[float, ...]
    input_score: float
    runs: tuple[PolishResult, ...]
    n_select: int
    finish: PolishResult | None = None
    finish_score: float | None = None
    finish_kept: bool = False
    input_scores: tuple[float, ...] = ()
    input_picked: int = 0
    rounds: tuple[tuple[PolishResult, ...], ...] = ()
    round_scores: tuple[tuple[float, ...], ...] = ()
    round_picked: tuple[int, ...] = ()

    @property
    def result(self) -> PolishResult | None:
        """The picked run's result (None when the input was kept)."""
        return self.runs[self.picked] if self.picked >= 0 else None

    @property
    def returned(self) -> PolishResult | None:
        """The result of the run whose plan :attr:`plan` is: the finish when it was kept, else the last run a
        further round kept, else :attr:`result` (None: an input plan)."""
        if self.finish_kept:
            return self.finish
        kept = [got[k] for got, k in zip(self.rounds, self.round_picked) if k >= 0]
        return kept[-1] if kept else self.result


def selection_scores(problem: PlanningProblem, plans: Sequence[Plan], n_targets: int, rng: np.random.Generator, *,
                     upsample: int = 1, id_offset: int, termination: Termination | None = None) -> np.ndarray:
    """(P,) objective of ``plans`` (flyable on the problem's grid) on ``n_targets`` fresh targets.

    The targets are drawn on the grid ``upsample`` times finer (the plans are
    re-integrated exactly on it, as the polish scores them), ``SELECT_CHUNK``
    at a time with ids from ``id_offset`` on, and scored with the problem's
    objective and common-random-number seed; the score is the mean over the
    chunks weighted by their sizes.
    """
    sc = problem.scenario
    m = int(upsample)
    fine = sc if m == 1 else sc.replace(dt=sc.dt / m)
    hd = np.stack([p.headings for p in plans])
    pos = np.stack([p.positions for p in plans]) if m == 1 else upsampled(sc, hd, m)
    need_info = problem.objective.metric != "CDP"
    total = np.zeros(len(plans))
    done = 0
    while done < n_targets:
        n = min(SELECT_CHUNK, n_targets - done)
        ts = fine.sample_targets(n, rng, id_offset=id_offset + done)
        if termination is not None:
            termination.spend(len(plans))
        r = score_batch(pos, fine, ts, objective=problem.objective, seed=problem.seed, information=need_info)
        total += n * r.score(problem.objective)
        done += n
    return total / max(n_targets, 1)


def _polish_run(problem: PlanningProblem, plan: Plan, settings: PolishSettings, rng,
                seconds: float | None, evaluations: int | None) -> tuple[PolishResult, int]:
    """One polish run in a worker process, under its own budget; returns the result and the evaluations spent."""
    from trajopt_sat.planning import Budget

    term = Termination(Budget(seconds=seconds, evaluations=evaluations))
    return polish(problem, plan, settings, rng=rng, termination=term), term.evaluations


def _parallel_runs(problem: PlanningProblem, plans: Sequence[Plan], settings: Sequence[PolishSettings], rngs,
                   workers: int, termination: Termination | None) -> tuple[PolishResult, ...]:
    from trajopt_sat.executor import LocalExecutor, Task

    seconds = evaluations = None
    if termination is not None:
        left = termination.remaining_seconds()
        seconds = None if math.isinf(left) else max(left, 1e-3)
        ev = termination.remaining_evaluations()
        evaluations = None if math.isinf(ev) else max(int(ev) // len(settings), 0)
    tasks = [Task(f"polish/{i}", _polish_run, {"problem": problem, "plan": plans[i % len(plans)], "settings": st,
                                               "rng": r, "seconds": seconds, "evaluations": evaluations})
             for i, (st, r) in enumerate(zip(settings, rngs))]
    out: dict[str, PolishResult] = {}
    for task, (res, spent), _ in LocalExecutor(workers).run(tasks):
        out[task.key] = res
        if termination is not None:
            termination.spend(spent)
    return tuple(out[t.key] for t in tasks)


def polish_best_of(problem: PlanningProblem, plan: Plan | Sequence[Plan], settings: Sequence[PolishSettings], *,
                   rngs: Sequence[np.random.Generator | int], select_rng: np.random.Generator | int,
                   select_targets: int = 100_000, termination: Termination | None = None,
                   workers: int = 1, finish: PolishSettings | None = None,
                   finish_rng: np.random.Generator | int | None = None,
                   round_rngs: Sequence[Sequence[np.random.Generator | int]] = ()) -> BestOfPolish:
    """Polish ``plan`` once per entry of ``settings`` (run i with ``rngs[i]``: its own polish sample and moves)
    and pick, on a fresh *selection sample* of ``select_targets`` targets, the best of the runs' plans and the
    input plan.

    ``plan`` may be a sequence of input plans (e.g. refinements of different
    starts or surrogates): run i then polishes ``plan[i % len(plan)]``, and
    the pick is the best of every run's plan and every input plan.

    A polish run is a stochastic local search: from one plan, runs with other
    move streams and polish samples end at plans that differ by a few % on
    fresh targets (Chapter 3: 1.523-1.542 times the informed ladder over
    four runs from one refined plan), more than one run's own gain over its
    input. The selection sample has ids above every polish sample's, so its
    detection draws are independent of the noise the runs fitted; it is
    scored on the finest grid of the runs (their largest ``upsample``).

    workers : the runs are spread over this many local processes
        (:class:`trajopt_sat.executor.LocalExecutor`); without a limited
        ``termination`` the result does not depend on it. A ``termination``
        with limits gives each process its remaining seconds and an equal
        share of its remaining evaluations, and is charged what the runs
        spent (in one process the runs draw on it in turn, so the first
        may use it all).
    round_rngs : one sequence of rngs per further *round*: each round polishes
        the plan kept so far once per entry of ``settings`` (with that
        round's rngs, so on polish samples of its own), and keeps the best
        run if it beats that plan on the same selection sample. A polish run
        stalls on its own sample (twice the candidates on one sample gain
        nothing on fresh targets), while a further round from its result on
        fresh samples goes on gaining.
    finish : settings of one more polish run (with ``finish_rng``) from the
        picked plan, kept only if it beats that plan on the same selection
        sample: e.g. the loop move alone, which cuts a wasted whole turn the
        runs left in a plan and brings the rest of its track earlier
        (Chapter 3, seed 1: a turn in the transit leg; 1.500 -> 1.542 times
        the ladder on tuning targets, 300 evaluations).
    """
    if len(settings) < 1 or len(rngs) != len(settings):
        raise ValueError(f"polish_best_of: need one rng per settings entry, got {len(rngs)} rngs for "
                         f"{len(settings)} settings")
    plans = (plan,) if isinstance(plan, Plan) else tuple(plan)
    if not plans or not all(isinstance(p, Plan) for p in plans):
        raise ValueError(f"polish_best_of: plan must be a Plan or a non-empty sequence of Plans, got {plan!r}")
    if len(plans) > len(settings):
        raise ValueError(f"polish_best_of: {len(plans)} input plans for {len(settings)} runs: every input plan "
                         f"needs a run")
    if any(len(rr) != len(settings) for rr in round_rngs):
        raise ValueError(f"polish_best_of: need one rng per settings entry in every round, got "
                         f"{[len(rr) for rr in round_rngs]} for {len(settings)} settings")
    if isinstance(select_targets, bool) or not isinstance(select_targets, (int, np.integer)) or select_targets < 1:
        raise ValueError(f"select_targets must be a positive integer, got {select_targets!r}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    workers = min(int(workers), len(settings))

    def run_round(starts: Sequence[Plan], rr) -> tuple[PolishResult, ...]:  # run i from starts[i % len]
        if workers == 1 or (termination is not None and termination.exhausted):
            return tuple(polish(problem, starts[i % len(starts)], st, rng=r, termination=termination)
                         for i, (st, r) in enumerate(zip(settings, rr)))
        return _parallel_runs(problem, starts, settings, rr, workers, termination)

    runs = run_round(plans, rngs)
    # above the polish samples (polish_sample's offset plus the largest sample) and any check sample, which
    # polish_sample puts above them by the same rule
    every = list(settings) + ([finish] if finish is not None else [])
    floor = _ids_above(_top_id(problem.guide_sets + problem.score_sets)) + max(st.n_targets for st in every)
    if max(st.check_targets for st in every):
        floor = _ids_above(floor) + max(st.check_targets for st in every)
    offset = _ids_above(floor)
    gen = select_rng if isinstance(select_rng, np.random.Generator) else np.random.default_rng(select_rng)
    gen0 = copy.deepcopy(gen)  # to draw the same selection sample again for the finish
    up = max(int(st.upsample) for st in every)

    def select(candidates: Sequence[Plan], g: np.random.Generator) -> tuple[float, ...]:
        return tuple(float(x) for x in selection_scores(problem, list(candidates), int(select_targets), g,
                                                        upsample=up, id_offset=offset, termination=termination))

    n_in = len(plans)
    sc_all = select(list(plans) + [r.plan for r in runs], gen)
    input_scores, scores = sc_all[:n_in], sc_all[n_in:]
    i_in = int(np.argmax(input_scores))
    input_score = input_scores[i_in]
    j = int(np.argmax(scores))
    picked = j if scores[j] > input_score else -1
    best = runs[j].plan if picked >= 0 else plans[i_in]
    best_score = max(input_score, scores[j])
    more, more_scores, more_picked = [], [], []
    for rr in round_rngs:
        if termination is not None and termination.exhausted:
            break
        got = run_round((best,), rr)
        sc_r = select([r.plan for r in got], copy.deepcopy(gen0))
        k = int(np.argmax(sc_r))
        keep = k if sc_r[k] > best_score else -1
        if keep >= 0:
            best, best_score = got[k].plan, sc_r[k]
        more.append(got)
        more_scores.append(sc_r)
        more_picked.append(keep)
    fin, fin_score, kept = None, None, False
    if finish is not None:
        fin = polish(problem, best, finish, rng=finish_rng, termination=termination)
        if fin.improved:
            fin_score = select([fin.plan], copy.deepcopy(gen0))[0]
            kept = fin_score > best_score
            if kept:
                best = fin.plan
    return BestOfPolish(best, picked, scores, input_score, runs, int(select_targets), fin, fin_score, kept,
                        input_scores, i_in, tuple(more), tuple(more_scores), tuple(more_picked))


@dataclass(frozen=True, eq=False)
class PolishRounds:
    """What :func:`polish_rounds` returns.

    plan : the plan kept (the input when no round beat it); input_score :
        the input's score on the selection sample; score : the kept plan's
        there (both NaN when no round ran); round_scores : per round, every run's selection score;
        round_kept : per round, the run kept (-1: none beat the plan kept
        so far); evaluations : candidates the runs scored; stopped : why the
        rounds ended (TIME_LIMIT, EVALUATION_LIMIT, or MAX_ITERATIONS at
        ``max_rounds``); n_select : targets in the selection sample;
        round_times : s per round (its runs and its selection).
    """

    plan: Plan
    input_score: float
    score: float
    round_scores: tuple[tuple[float, ...], ...]
    round_kept: tuple[int, ...]
    evaluations: int
    stopped: Status
    n_select: int
    round_times: tuple[float, ...] = ()


#: with less than this many seconds left, an anytime round runs one polish run in the calling process
PARALLEL_SECONDS = 30.0


def _round_settings(settings: Sequence[PolishSettings], termination: Termination | None, select_cost: int
                    ) -> tuple[PolishSettings, ...] | None:
    """The runs' settings for the next round under an evaluation limit: candidates shared out of what is left
    after the selection (None: fewer than one polish batch each is left)."""
    left = math.inf if termination is None else termination.remaining_evaluations()
    if math.isinf(left):
        return tuple(settings)
    each = int(left - select_cost) // len(settings)
    if each < min(st.batch_size for st in settings) + 1:
        return None
    return tuple(st if st.max_evaluations <= each else replace(st, max_evaluations=each) for st in settings)


def polish_rounds(problem: PlanningProblem, plan: Plan, settings: Sequence[PolishSettings], *,
                  round_rng, select_rng: np.random.Generator, select_targets: int = 100_000,
                  termination: Termination | None = None, workers: int = 1, max_rounds: int | None = None,
                  min_seconds: float = 2.0) -> PolishRounds:
    """Rounds of polish runs from the plan kept so far, until the budget is spent (the anytime polish).

    Each round polishes the kept plan once per entry of ``settings``
    (``round_rng(r)`` gives round r's rngs, one per run: polish samples of
    its own), the runs over ``workers`` processes, and keeps the round's
    best run if it beats the kept plan on one *selection sample* of
    ``select_targets`` fresh targets (drawn again from a copy of
    ``select_rng`` each time, ids above every polish sample's; scored on the
    runs' finest grid). One run stalls on its own sample, a further round on
    fresh samples goes on gaining (``docs/concepts/anytime.md``).

    The rounds stop when ``termination`` is spent, after ``max_rounds``, or
    when a seconds limit leaves less than the longer of ``min_seconds`` and
    the last selection's time: each round's runs stop in time to leave
    their selection the time the last one took (the last round is a short
    one, cut by the deadline). Under an evaluation limit a round's
    candidates are shared out of what is left after its selection, so the
    same seed and limit give the same plan.
    """
    sc_all_runs = tuple(settings)
    if not sc_all_runs:
        raise ValueError("polish_rounds: need at least one run's settings")
    if isinstance(select_targets, bool) or not isinstance(select_targets, (int, np.integer)) or select_targets < 1:
        raise ValueError(f"select_targets must be a positive integer, got {select_targets!r}")
    from solvers.anytime import StageTermination

    floor = _ids_above(_top_id(problem.guide_sets + problem.score_sets)) + max(st.n_targets for st in sc_all_runs)
    if max(st.check_targets for st in sc_all_runs):
        floor = _ids_above(floor) + max(st.check_targets for st in sc_all_runs)
    offset = _ids_above(floor)
    gen0 = copy.deepcopy(select_rng)
    up = max(int(st.upsample) for st in sc_all_runs)
    n_chunks = int(math.ceil(select_targets / SELECT_CHUNK))

    def select(plans: Sequence[Plan]) -> tuple[tuple[float, ...], float]:
        t = time.perf_counter()
        s = selection_scores(problem, list(plans), int(select_targets), copy.deepcopy(gen0), upsample=up,
                             id_offset=offset, termination=termination)
        return tuple(float(x) for x in s), time.perf_counter() - t

    best, best_score, input_score, t_sel = plan, -math.inf, math.nan, None
    evals, scores, kept, times = 0, [], [], []
    stopped = Status.MAX_ITERATIONS
    r = 0
    while max_rounds is None or r < max_rounds:
        reason = None if termination is None else termination.reason()
        left = math.inf if termination is None else termination.remaining_seconds()
        n_sel = len(sc_all_runs) + (1 if r == 0 else 0)  # round 0 scores the input plan too
        run_settings = _round_settings(sc_all_runs, termination, n_chunks * n_sel)
        if reason is not None or left < max(min_seconds, 2 * (t_sel or 0.0)) or run_settings is None:
            stopped = reason or (Status.TIME_LIMIT if left < math.inf else Status.EVALUATION_LIMIT)
            break
        t0 = time.perf_counter()
        # the runs stop in time for their selection: as long as the last one took, or 15 % of what is left
        reserve = 0.15 * left if t_sel is None else 1.5 * t_sel
        term = None if termination is None else StageTermination(
            termination, seconds=None if math.isinf(left) else left - reserve)
        # little time left: one run in this process (worker processes take seconds to start), the runs'
        # selections taking turns over the rounds
        few = left < PARALLEL_SECONDS
        pick = [r % len(run_settings)] if few else list(range(len(run_settings)))
        rngs = round_rng(r)
        got = _run_round(problem, best, [run_settings[i] for i in pick], [rngs[i] for i in pick],
                         1 if few else workers, term)
        evals += sum(g.evaluations for g in got)
        sc_r, t_sel = select(([plan] if r == 0 else []) + [g.plan for g in got])
        if r == 0:
            input_score = best_score = sc_r[0]
            sc_r = sc_r[1:]
        k = int(np.argmax(sc_r))
        keep = k if sc_r[k] > best_score else -1
        if keep >= 0:
            best, best_score = got[k].plan, sc_r[k]
        scores.append(tuple(sc_r))
        kept.append(pick[keep] if keep >= 0 else -1)
        times.append(time.perf_counter() - t0)
        r += 1
    return PolishRounds(best, float(input_score), float(best_score) if scores else math.nan, tuple(scores),
                        tuple(kept), evals, stopped, int(select_targets), tuple(times))


def _run_round(problem: PlanningProblem, plan: Plan, settings: Sequence[PolishSettings], rngs, workers: int,
               termination: Termination | None) -> tuple[PolishResult, ...]:
    """One polish run per settings entry from ``plan``, in ``workers`` processes (1: in this one, in turn)."""
    if workers <= 1 or len(settings) == 1:
        return tuple(polish(problem, plan, st, rng=r, termination=termination) for st, r in zip(settings, rngs))
    return _parallel_runs(problem, (plan,), settings, rngs, min(workers, len(settings)), termination)


# ---------------------------------------------------------------------------
# planner


class PolishPlanner(Planner):
    """Polish a warm start (given, or the plan of the ``warm`` planner) with :func:`polish`.

    Options: the fields of :class:`PolishSettings`, plus ``warm`` (the
    planner run when no warm start is given, with its default options).
    The result is scored on the problem's score sets like every planner; the
    polish itself uses its own polish sample.
    """

    name = "polish"
    takes_warm_start = True
    anytime = True

    @dataclass(frozen=True)
    class Options(PolishSettings):
        warm: str = "ladder"

    def _validate(self, o) -> None:
        if not isinstance(o.warm, str) or o.warm == self.name:
            raise ValueError(f"option warm must name another planner, got {o.warm!r}")

    def _plan(self, problem: PlanningProblem, *, rng, warm_start: Plan | None, initial, termination, progress
              ) -> PlanResult:
        t0 = time.perf_counter()
        gen = np.random.default_rng(rng)
        evals = 0
        if warm_start is None:
            res = get_planner(self.options.warm).plan(problem, rng=gen, termination=termination)
            warm_start, evals = res.plan, res.stats.evaluations
        settings = PolishSettings(**{f.name: getattr(self.options, f.name) for f in fields(PolishSettings)})
        pr = polish(problem, warm_start, settings, rng=gen, termination=termination)
        if progress is not None:
            for i, h in enumerate(pr.history):
                progress(i, float(h))
        return self._finish(self.name, problem, pr.plan, pr.status, pr.history, t0, evals + pr.evaluations,
                            pr.rounds, pr.message, polish_score=pr.score, polish_initial=pr.initial_score,
                            accepted=pr.accepted)


__all__ = ["MOVES", "PolishSettings", "PolishResult", "PolishPlanner", "polish", "polish_sample", "BestOfPolish",
           "polish_best_of", "selection_scores", "PolishRounds", "polish_rounds"]
