"""The receding-horizon mission loop: plan over a window, fly, detect, replan.

One run (:func:`run_mission`):

1. The truth (:class:`~trajopt_sat.mission.truth.Truth`), the tracks, and the
   belief (:class:`~trajopt_sat.mission.belief.Belief`) start from the
   mission seed; sample 0 is looked at from the start states.
2. **Replan** at the current sample ``k``: the window is chosen by the
   horizon policy (below) and clamped to ``[min_steps planning steps, the
   remaining mission]``; the planning scenario has the *live* vehicles with
   their current position and heading as start state (so every plan starts
   exactly where the team is), the planning grid (``planner.samples_per_hour``),
   and the threats known now (pop-ups only once they have appeared). The
   planner optimises G over planning targets drawn from the belief
   (``planner.targets`` per set, ``guide_sets`` + ``score_sets`` independent
   sets) plus every track as known-position targets moving at the track's
   estimated velocity, each repeated ``round(track_weight * targets / N̂)``
   times (1-50): a track is one certain target while a belief sample stands
   for N̂/targets expected ones, so with ``track_weight = 1`` a tracked target
   weighs what it is worth and the planner values re-observing it. The
   previous plan's remainder, re-flown on the new grid, is the warm start
   (used by the NLP refiners and as particle 0 by the PSOs). The plan is
   resampled exactly to the mission grid (or, if an arc between coarse
   samples would leave the region, re-steered through its samples; the log
   says ``resteered``).
3. **Fly** the plan sample by sample: pop-up threats appear, UAVs inside an
   active kill radius are lost (they look no more; their remaining path is a
   flyable loiter that the evaluator ignores), live UAVs look, tracks are
   updated, the belief gets the negative information of the looks and
   diffuses. A new detection, a threat appearing or a UAV lost is an event;
   the event types in ``events.replan_on`` end the window early (policy
   ``none`` never replans). Otherwise the window ends and the team replans.

Horizon policies (``τ`` in seconds, ``Δ`` the planning step):

* ``poisson``: ``τ = ρ/λ̂`` with λ̂ = the belief's expected detection rate
  (:meth:`Belief.event_rate`, :func:`trajopt_sat.horizon.detection_event_rate`
  in its ``"random"`` mode) plus ``horizon.extra_rate``, combined by
  :func:`trajopt_sat.horizon.combined_rate`; re-estimated at every replan.
* ``fixed``: ``τ = horizon.tau``.
* ``greedy``: ``τ = horizon.steps · Δ`` (a very short window).
* ``none``: one plan over the whole mission, flown to the end.

The window is ``W = round(τ/Δ)`` planning steps after clamping (at least
2, the smallest planning grid); the log records the policy's τ
(``tau_rule``), the clamped τ, ``W`` and which bound, if any, clamped it
(``min_steps`` or ``mission_end``). Near the end, when fewer than two
planning steps remain, the team plans on the mission grid; a window may end
past the mission's end by less than a planning step, and the excess is not
flown.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .. import units
from ..evaluation import Evaluation, Objective, evaluate
from ..horizon import combined_rate
from ..planning import Budget, Planner, PlanningProblem, get_planner
from ..scenario import Scenario, Threat
from ..targets import TargetSet, sample_targets
from ..paths import Path, Plan, check_plan, resample_plan
from ..steering import follow_route, steer_to_waypoints
from ..vehicles import Team, Vehicle
from .belief import Belief, moving_targets
from .latency import Latency, steps_for
from .policies import POLICIES, HorizonPolicy, clamp_window
from .spec import EVENT_TYPES, MAX_MISSION_SAMPLES, MissionSpec
from .truth import Tracks, Truth

ProgressFn = Callable[[float, str], None]
ID_STRIDE = 10_000_000  # id offset between planning sets (common random numbers stay distinct)

#: bytes per target and sample of a target set (float32 x, y and an int8 terrain code)
TARGET_SAMPLE_BYTES = 9
#: bytes per particle, UAV and planning sample a population planner holds (positions, velocities,
#: personal bests and their scores as float64 pairs, with room for temporaries)
PARTICLE_SAMPLE_BYTES = 8 * 16


class MissionLimitError(ValueError):
    """A mission too large to run: ``field`` names the mission-file field (``mission.duration``, ...)."""

    def __init__(self, fieldname: str, message: str) -> None:
        self.field = fieldname
        super().__init__(message)


def _poisson_bound(mean: float) -> float:
    """A count a Poisson(mean) draw exceeds with negligible probability (mean + 8 sd + 10)."""
    return mean + 8.0 * math.sqrt(mean) + 10.0


def mission_limits(scenario: Scenario, planner: Planner, planning: PlanningSettings, *, targets: int | None,
                   target_mean: float | None) -> dict:
    """Refuse a mission the machine cannot hold or finish, before anything is allocated.

    Checks (a :class:`MissionLimitError` naming the mission-file field, with
    the estimate in the message): the mission grid has at most
    :data:`MAX_MISSION_SAMPLES` samples (``mission.duration`` / ``dt``); the
    true targets over the mission grid, the planning target sets over the
    longest window (the whole mission), and the planner's population
    (``particles`` or ``restarts`` of its options) over that window fit in
    the available memory (:func:`trajopt_sat.files.check_memory`). A Poisson
    number of targets counts as its mean + 8 standard deviations. Returns
    the estimates (bytes, samples).
    """
    from ..files import check_memory

    K1 = scenario.n_steps
    if K1 > MAX_MISSION_SAMPLES:
        raise MissionLimitError(
            "mission.duration",
            f"the mission grid has {K1:,} samples (duration {scenario.duration:g} s / dt {scenario.dt:g} s); at most "
            f"{MAX_MISSION_SAMPLES:,} (each sample costs milliseconds of simulation before any planning): "
            f"shorten the mission or use a longer dt")
    U = len(scenario.vehicles)
    n_true = float(targets) if targets is not None else _poisson_bound(float(target_mean))
    rate = planning.samples_per_hour if planning.samples_per_hour is not None else units.HOUR / scenario.dt
    m = max(1, int(round(units.HOUR / rate / scenario.dt)))
    Kp = (K1 - 1) // m + 2  # planning samples of the longest window (the whole mission)
    est = {"mission_samples": K1, "planning_samples": Kp}
    est["truth"] = n_true * K1 * TARGET_SAMPLE_BYTES + U * K1 * 24.0
    field_t = "targets.count" if targets is not None else "targets.mean"
    try:
        check_memory(est["truth"], f"simulating {n_true:,.0f} true targets over {K1:,} samples")
    except ValueError as exc:
        raise MissionLimitError(field_t, str(exc)) from None
    sets = planning.guide_sets + planning.score_sets
    # each set: the belief's targets plus up to 50 copies of every track (at most every true target)
    per_set = planning.targets + min(50.0 * n_true, 2.0 * (n_true + planning.track_weight * planning.targets))
    est["planning_targets"] = sets * planning.targets * Kp * TARGET_SAMPLE_BYTES
    try:
        check_memory(sets * per_set * Kp * TARGET_SAMPLE_BYTES,
                     f"planning with {sets} sets of {planning.targets:,} targets (plus track copies) over {Kp:,} "
                     f"planning samples")
    except ValueError as exc:
        raise MissionLimitError("planner.targets", str(exc)) from None
    opts = getattr(planner, "options", None)
    for key in ("particles", "restarts"):
        n = getattr(opts, key, None)
        if isinstance(n, (int, np.integer)) and not isinstance(n, bool):
            need = float(n) * U * Kp * PARTICLE_SAMPLE_BYTES
            est[f"planner_{key}"] = need
            try:
                check_memory(need, f"planning with {planner.name!r} and {key} = {n:,} over {Kp:,} planning samples "
                                   f"of {U} UAVs")
            except ValueError as exc:
                raise MissionLimitError(f"planner.options.{key}", str(exc)) from None
    return est


@dataclass(frozen=True)
class PlanningSettings:
    """How each window is planned.

    samples_per_hour : the planning grid (None: the mission grid); its step
        must be a whole number of the mission's ``dt``.
    targets : planning targets per set, drawn from the belief;
    guide_sets, score_sets : independent sets of them (guide: the planner's
        attraction/surrogates; score: the evaluator's ranking);
    track_weight : how much a tracked target weighs against a belief sample
        (module docstring);
    budget : seconds of wall time each replan may take (the planner gets
        ``Budget(seconds=budget)``; None: the planner's options decide).
    """

    samples_per_hour: float | None = None
    targets: int = 300
    guide_sets: int = 1
    score_sets: int = 2
    track_weight: float = 1.0
    budget: float | None = None

    def __post_init__(self) -> None:
        for name in ("targets", "score_sets"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"planning {name} must be a positive integer, got {v!r}")
        g = self.guide_sets
        if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 0:
            raise ValueError(f"planning guide_sets must be an integer >= 0, got {g!r}")
        r = self.samples_per_hour
        if r is not None and (isinstance(r, bool) or not isinstance(r, (int, float)) or not (math.isfinite(r) and r > 0)):
            raise ValueError(f"planning samples_per_hour must be a positive number or None, got {r!r}")
        w = self.track_weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
            raise ValueError(f"planning track_weight must be a number >= 0, got {w!r}")
        b = self.budget
        if b is not None and (isinstance(b, bool) or not isinstance(b, (int, float)) or not (math.isfinite(b) and b > 0)):
            raise ValueError(f"planning budget must be a positive number of seconds or None, got {b!r}")


@dataclass
class MissionResult:
    """Everything a run produced (the log, the flown plan, metrics and what the figures need).

    ``spec`` is the mission file's :class:`MissionSpec` (None for a mission run from Python).
    """

    spec: MissionSpec | None
    scenario: Scenario
    flown: Plan
    log: list[dict]
    metrics: dict
    phi: np.ndarray
    tracks: Tracks
    truth: Truth
    segments: list[tuple[int, tuple[int, ...], np.ndarray]] = field(default_factory=list)
    evaluation: Evaluation | None = None
    wall_time: float = 0.0
    name: str = ""


def _concat(sets: list[TargetSet]) -> TargetSet:
    if len(sets) == 1:
        return sets[0]
    return TargetSet(times=sets[0].times, positions=np.concatenate([s.positions for s in sets], axis=1),
                     terrain=np.concatenate([s.terrain for s in sets], axis=1),
                     on_road=np.concatenate([s.on_road for s in sets]), ids=np.concatenate([s.ids for s in sets]),
                     speeds=np.concatenate([s.speeds for s in sets]))


def _after_first(ts: TargetSet, times: np.ndarray) -> TargetSet:
    """``ts`` without its first sample (the trigger's "now"), on ``times``."""
    return TargetSet(times=np.asarray(times, dtype=float), positions=ts.positions[1:], terrain=ts.terrain[1:],
                     on_road=ts.on_road, ids=ts.ids, speeds=ts.speeds)


#: log fields that are measurements of this machine (they differ between two runs of the same mission)
MEASURED_FIELDS = ("wall_time",)


def strip_measured(log: list[dict]) -> list[dict]:
    """``log`` without :data:`MEASURED_FIELDS`: what the same inputs reproduce exactly (latency not ``measured``)."""
    return [{k: v for k, v in e.items() if k not in MEASURED_FIELDS} for e in log]


def _r(x: float) -> float:
    """Floats in the log: rounded to 12 significant digits (stable text, exact enough)."""
    return float(f"{x:.12g}") if math.isfinite(x) else x


class _Run:
    def __init__(self, scenario: Scenario, planner: Planner, policy: HorizonPolicy, *, objective: Objective,
                 planning: PlanningSettings, target_count: int | None, target_mean: float | None,
                 replan_on: tuple[str, ...], seed: int, name: str, progress: ProgressFn | None,
                 latency: Latency = Latency()) -> None:
        self.planner, self.policy, self.objective, self.planning = planner, policy, objective, planning
        self.latency = latency
        self.k_now = 0
        self.replan_on, self.seed, self.name = tuple(replan_on), int(seed), name
        self.progress = progress
        self.sc = scenario
        self.dt, self.duration = float(scenario.dt), float(scenario.duration)
        self.K1 = self.sc.n_steps  # samples, K + 1
        self.times = self.sc.times
        ss = np.random.SeedSequence(self.seed)
        self._truth_ss, self._noise_ss = ss.spawn(2)
        truth_rng = np.random.default_rng(self._truth_ss)
        fixed = target_count is not None
        n_true = int(target_count) if fixed else int(truth_rng.poisson(target_mean))
        targets = None
        if n_true > 0:
            targets = sample_targets(self.sc.world, n_true, self.times, truth_rng, prior=self.sc.prior,
                                     motion=self.sc.motion)
        self.look_seed = int(truth_rng.integers(0, 2**31 - 1))
        self.truth = Truth(self.sc, targets, self.look_seed, np.random.default_rng(self._noise_ss))
        self.n_fixed = n_true if fixed else None
        self.belief = Belief.from_prior(self.sc, n_true if fixed else target_mean, poisson=not fixed)
        self.tracks = Tracks(self.sc, self.K1, importance=objective.importance, eta=objective.eta,
                             time_factor=1.0 if objective.time_factor is None else float(objective.time_factor))
        rate = planning.samples_per_hour if planning.samples_per_hour is not None else units.HOUR / self.dt
        self.m = int(round(units.HOUR / rate / self.dt))
        U = len(self.sc.vehicles)
        self.alive = np.ones(U, dtype=bool)
        self.pos = np.zeros((U, self.K1, 2))
        self.head = np.zeros((U, self.K1))
        for u, v in enumerate(self.sc.vehicles):
            self.pos[u, 0] = v.start
            self.head[u, 0] = v.heading
        self.known = [th.appears_at <= 0 for th in self.sc.threats]
        self.lost: list[dict] = []
        self.log: list[dict] = []
        self.segments: list[tuple[int, tuple[int, ...], np.ndarray]] = []
        self.replans = 0
        self.seg_pos: np.ndarray | None = None
        self.seg_alive: tuple[int, ...] = ()
        self.seg_k = 0

    # ------------------------------------------------------------------ one sample
    def step(self, j: int) -> list[dict]:
        sc = self.sc
        t = float(self.times[j])
        self.k_now = j
        events: list[dict] = []
        for i, th in enumerate(sc.threats):
            if not self.known[i] and th.active(t):
                self.known[i] = True
                events.append({"t": _r(t), "step": j, "type": "threat_appears", "threat": i,
                               "position": [_r(c) for c in th.position], "radius": _r(th.radius)})
        for u in np.flatnonzero(self.alive):
            for i, th in enumerate(sc.threats):
                if th.inside(self.pos[u, j], t):
                    self.alive[u] = False
                    self.lost.append({"uav": sc.vehicles[u].name, "t": t, "threat": i, "cost": th.cost})
                    events.append({"t": _r(t), "step": j, "type": "uav_lost", "uav": sc.vehicles[u].name,
                                   "threat": i, "cost": _r(th.cost)})
                    self._loiter(u, j)
                    break
        if j > 0:
            self.belief.diffuse(sc.dt)
        looks = self.truth.looks(j, self.pos[:, j], self.alive)
        new = self.tracks.step(j, looks)
        alts = sc.team.altitudes
        self.belief.look(self.pos[self.alive, j], alts[self.alive], detected_so_far=self.tracks.count,
                         n_fixed=self.n_fixed)
        for lk in looks:
            if lk.n in new:
                events.append({"t": _r(t), "step": j, "type": "detection", "target": lk.n,
                               "uav": sc.vehicles[lk.u].name, "z": [_r(c) for c in lk.z]})
                new.remove(lk.n)
        self.log.extend(events)
        return events

    def _loiter(self, u: int, j: int) -> None:
        """A lost UAV's remaining samples: a flyable loiter (ignored by the evaluator, which stops it at j)."""
        v = self.sc.vehicles[u]
        n = self.K1 - j
        if n < 2:
            return
        p = follow_route(v, self.pos[u, j][None], n, self.sc.dt, self.sc.bounds, start=tuple(self.pos[u, j]),
                         heading=float(self.head[u, j]), t0=float(self.times[j]))
        self.pos[u, j:] = p.positions
        self.head[u, j:] = p.headings

    # ------------------------------------------------------------------ planning
    def window(self, k: int, rate: float, dt_p: float) -> dict:
        return clamp_window(self.policy, rate, dt_p, (self.K1 - 1 - k) * self.dt)

    def planning_sets(self, times: np.ndarray, rng: np.random.Generator, n_sets: int, *,
                      ahead: int = 0) -> list[TargetSet]:
        """Planning targets over ``times`` (s from the window's start), which begins ``ahead`` mission steps from now."""
        s = self.planning
        lead = ahead * self.dt
        ext = times if ahead == 0 else np.concatenate([[0.0], lead + times])
        sets = []
        pos, vel = self.tracks.state()
        copies = 0
        if self.tracks.count and s.track_weight > 0:
            copies = int(np.clip(round(s.track_weight * s.targets / max(self.belief.n_expected, 1.0)), 1, 50))
        for i in range(n_sets):
            parts = []
            b = self.belief.sample(s.targets, ext, rng, id_offset=i * ID_STRIDE)
            if b is None:  # nothing left to find: fall back on the scenario's prior
                b = self._prior_targets(times, ahead, rng, i * ID_STRIDE)
            parts.append(b)
            if copies:
                parts.append(moving_targets(self.sc, np.repeat(pos, copies, axis=0), np.repeat(vel, copies, axis=0),
                                            ext, id_offset=i * ID_STRIDE + ID_STRIDE // 2))
            sets.append(_concat(parts))
        return sets if ahead == 0 else [_after_first(ts, times) for ts in sets]

    def _prior_targets(self, times: np.ndarray, ahead: int, rng: np.random.Generator, id_offset: int) -> TargetSet:
        """Targets of the scenario's prior on the window's grid (with the leading "now" sample when ``ahead``)."""
        if ahead == 0:
            return sample_targets(self.sc.world, self.planning.targets, times, rng, prior=self.sc.prior,
                                  motion=self.sc.motion, id_offset=id_offset)
        m = max(1, int(round((times[1] - times[0]) / self.dt))) if len(times) > 1 else 1
        fine = self.dt * np.arange(ahead + m * (len(times) - 1) + 1)
        ts = sample_targets(self.sc.world, self.planning.targets, fine, rng, prior=self.sc.prior,
                            motion=self.sc.motion, id_offset=id_offset)
        rows = np.concatenate([[0], ahead + m * np.arange(len(times))])
        return TargetSet(times=np.concatenate([[0.0], ahead * self.dt + times]), positions=ts.positions[rows],
                         terrain=ts.terrain[rows], on_road=ts.on_road, ids=ts.ids, speeds=ts.speeds)

    def warm_start(self, k: int, vehicles: tuple[Vehicle, ...], alive: tuple[int, ...], W: int, m: int,
                   dt_p: float, bounds) -> Plan | None:
        if self.seg_pos is None or alive != self.seg_alive:
            return None
        rem = self.seg_pos[:, k - self.seg_k:]  # (Ua, L, 2), the previous plan from now on
        idx = np.arange(m, m * W + 1, m)
        take = np.minimum(idx, rem.shape[1] - 1)
        wps = rem[:, take]
        team = Team(vehicles)
        H, P = steer_to_waypoints(team.starts, team.headings, wps, np.arange(1, W + 1), W + 1,
                                  speed=team.speeds, max_turn_rate=team.turn_rates, dt=dt_p, bounds=bounds)
        tw = dt_p * np.arange(W + 1)
        return Plan(tuple(Path(tw, P[i], H[i]) for i in range(len(vehicles))), team.names)

    def fine_plan(self, plan: Plan, vehicles: tuple[Vehicle, ...], m: int) -> tuple[Plan, bool]:
        """The plan on the mission grid: exact upsampling, or re-steered through its samples if that leaves the region.

        Between two samples of a coarse plan the vehicle flies a constant-rate
        arc, which can bulge out of the region even when both samples are
        inside; the plan is then flown by
        :func:`trajopt_sat.steering.steer_to_waypoints` through the coarse
        samples on the fine grid (flyable and inside by construction).
        """
        if m == 1:
            return plan, False
        fine = resample_plan(plan, vehicles, m)
        if check_plan(fine, vehicles, self.sc.bounds).ok:
            return fine, False
        W = len(plan.times) - 1
        team = Team(vehicles)
        H, P = steer_to_waypoints(team.starts, team.headings, plan.positions[:, 1:],
                                  m * np.arange(1, W + 1), m * W + 1, speed=team.speeds,
                                  max_turn_rate=team.turn_rates, dt=self.sc.dt, bounds=self.sc.bounds)
        tf = plan.times[0] + self.sc.dt * np.arange(m * W + 1)
        return Plan(tuple(Path(tf, P[i], H[i]) for i in range(len(vehicles))), plan.names), True

    def state_at(self, j: int, alive: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Positions (Ua, 2) and headings (Ua,) of ``alive`` at mission step ``j``: flown, or ahead on the current plan."""
        if self.seg_pos is None or j <= self.k_now:
            return self.pos[list(alive), j], self.head[list(alive), j]
        self.extend_segment(j)
        rows = [self.seg_alive.index(u) for u in alive]
        return self.seg_pos[rows, j - self.seg_k], self.seg_head[rows, j - self.seg_k]

    def extend_segment(self, j: int) -> None:
        """Make the current plan reach mission step ``j``: past its end the team circles its last point."""
        have = self.seg_pos.shape[1]
        n = j - self.seg_k + 1 - have
        if n <= 0:
            return
        P = np.zeros((len(self.seg_alive), n, 2))
        H = np.zeros((len(self.seg_alive), n))
        for i, u in enumerate(self.seg_alive):
            v = self.sc.vehicles[u]
            last = self.seg_pos[i, -1]
            p = follow_route(v, last[None], n + 1, self.sc.dt, self.sc.bounds, start=tuple(last),
                             heading=float(self.seg_head[i, -1]), t0=0.0)
            P[i], H[i] = p.positions[1:], p.headings[1:]
        self.seg_pos = np.concatenate([self.seg_pos, P], axis=1)
        self.seg_head = np.concatenate([self.seg_head, H], axis=1)

    def planner_budget(self):
        return None if self.planning.budget is None else Budget(seconds=float(self.planning.budget))

    def window_problem(self, k: int, ks: int) -> dict:
        """The planning problem of a replan at ``k`` (what is known then) for the team's state at step ``ks``."""
        s, sc = self.planning, self.sc
        alive = tuple(int(u) for u in np.flatnonzero(self.alive))
        remaining = self.K1 - 1 - ks
        m = self.m if remaining >= 2 * self.m else 1
        dt_p = m * self.dt
        P0, H0 = self.state_at(ks, alive)
        vehicles = tuple(Vehicle(sc.vehicles[u].name, sc.vehicles[u].speed, sc.vehicles[u].max_turn_rate,
                                 sc.vehicles[u].altitude, tuple(P0[i]), float(H0[i])) for i, u in enumerate(alive))
        lam_det = self.belief.event_rate(vehicles)
        extra = self.policy.extra_rate
        rate = lam_det + extra
        if rate > 0:
            rate = combined_rate(lam_det, extra)
        win = self.window(ks, rate, dt_p)
        W = win["plan_steps"]
        threats = tuple(Threat(th.position, th.radius, th.cost, 0.0) for i, th in enumerate(sc.threats) if self.known[i])
        wsc = sc.replace(name=f"{sc.name}@{ks}", vehicles=vehicles, duration=W * dt_p, dt=dt_p, threats=threats)
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(2, self.replans)))
        sets = self.planning_sets(wsc.times, rng, s.guide_sets + s.score_sets, ahead=ks - k)
        problem = PlanningProblem(wsc, tuple(sets[:s.guide_sets]), tuple(sets[s.guide_sets:]), self.objective,
                                  seed=self.seed * 1000 + self.replans + 1)
        return {"problem": problem, "rng": rng, "vehicles": vehicles, "alive": alive, "m": m, "dt_p": dt_p, "W": W,
                "win": win, "rate": rate, "lam_det": lam_det, "H0": H0}

    def compute_plan(self, k: int, ks: int, reason: str, merged: list[str]) -> dict:
        """Plan at step ``k`` (what is known then) for the team's state at step ``ks`` (the switch); not yet flown."""
        sc = self.sc
        w = self.window_problem(k, ks)
        problem, rng, vehicles, alive, m, W, win = (w[x] for x in ("problem", "rng", "vehicles", "alive", "m", "W",
                                                                  "win"))
        rate, lam_det, H0, dt_p = w["rate"], w["lam_det"], w["H0"], w["dt_p"]
        current = self.warm_start(ks, vehicles, alive, W, m, dt_p, sc.bounds)
        warm = current if self.planner.takes_warm_start else None
        t0 = time.perf_counter()
        res = self.planner.plan(problem, rng=rng, warm_start=warm, budget=self.planner_budget())
        wall = time.perf_counter() - t0
        self.plan_time += wall
        chosen, score, kept, flying_on = res.plan, res.score, "new", None
        if current is not None:  # flying on is a candidate too: a replan never returns a worse plan on its score sets
            flying_on = problem.score_plan(current)
            if flying_on > res.score:
                chosen, score, kept = current, flying_on, "current"
        plan, repaired = self.fine_plan(chosen, vehicles, m)
        heads = plan.headings
        for i, u in enumerate(alive):  # unwrap continuously from the heading at the switch
            heads[i] += 2 * np.pi * np.round((H0[i] - heads[i, 0]) / (2 * np.pi))
        t = float(self.times[k])
        entry = {
            "t": _r(t), "step": k, "type": "replan", "index": self.replans, "reason": reason,
            **({"merged": list(merged)} if merged else {}),
            "policy": self.policy.name, "lambda_hat": _r(rate), "lambda_detection": _r(lam_det),
            "n_expected": _r(self.belief.n_expected),
            **{k_: (None if v_ is None else _r(v_)) for k_, v_ in self.policy.log_fields().items()},
            "tau_rule": _r(win["tau_rule"]), "tau": _r(win["tau"]), "clamped": win["clamped"],
            "plan_steps": W, "plan_dt": _r(dt_p), "window": _r(W * dt_p),
            "planner": self.planner.name, "status": res.status.value, "score": _r(score), "kept": kept,
            "score_new": _r(res.score), "score_current": None if flying_on is None else _r(flying_on),
            "tracks": self.tracks.count, "uavs": [sc.vehicles[u].name for u in alive],
            "warm_start": warm is not None, "resteered": repaired,
            "compute_start": _r(t), "wall_time": _r(wall), "latency_mode": self.latency.name,
        }
        self.log.append(entry)
        self.replans += 1
        if self.progress:
            clamp = f" (clamped: {win['clamped']})" if win["clamped"] else ""
            self.progress(k / (self.K1 - 1), f"t={t / 60:6.1f} min replan #{entry['index']} ({reason}) "
                          f"tau={win['tau'] / 60:.1f} min{clamp} lambda_hat={rate:.3g}/s "
                          f"detections={self.tracks.count} status={res.status.value}")
        return {"pos": plan.positions, "head": heads, "alive": alive, "m": m, "entry": entry, "wall": wall}

    def install(self, new: dict, ks: int, k_switch: int) -> None:
        """The new plan takes over at ``k_switch``; it was made for ``ks`` (later: the team joins it by steering)."""
        pos, head, alive = new["pos"], new["head"], new["alive"]
        late = k_switch - ks
        if late > 0:
            P0, H0 = self.state_at(k_switch, alive)
            m = new["m"]
            idx = late + m * np.arange(1, (pos.shape[1] - 1 - late) // m + 1)
            if idx.size:
                team = Team(tuple(self.sc.vehicles[u] for u in alive))
                head, pos = steer_to_waypoints(P0, H0, pos[:, idx], idx - late, int(idx[-1] - late) + 1,
                                               speed=team.speeds, max_turn_rate=team.turn_rates, dt=self.sc.dt,
                                               bounds=self.sc.bounds)
            else:
                pos, head = P0[:, None, :], H0[:, None]
        self.seg_pos, self.seg_head, self.seg_alive, self.seg_k = pos, head, alive, k_switch
        self.segments.append((k_switch, alive, pos))
        new["entry"].update({"switch_t": _r(float(self.times[k_switch])), "switch_step": k_switch,
                             "late": late > 0})

    def fly(self, k0: int, k1: int, *, stop_on_events: bool) -> tuple[int | None, list[str]]:
        """Fly the current plan over steps ``k0+1 .. k1``; returns (the step an event stopped it, or None; the triggers)."""
        if k1 > k0:
            self.extend_segment(k1)
        triggers: list[str] = []
        for j in range(k0 + 1, k1 + 1):
            for i, u in enumerate(self.seg_alive):
                if self.alive[u]:
                    self.pos[u, j] = self.seg_pos[i, j - self.seg_k]
                    self.head[u, j] = self.seg_head[i, j - self.seg_k]
            events = self.step(j)
            trig = [e["type"] for e in events if e["type"] in self.replan_on]
            if trig and self.policy.replans_on_events and j < self.K1 - 1:
                triggers.extend(trig)
                if stop_on_events:
                    return j, triggers
        return None, triggers

    def lead_steps(self) -> int:
        """Steps between a trigger and the switch its plan is made for (0 before take-off)."""
        if self.seg_pos is None:
            return 0
        return steps_for(self.latency.estimate(self.planning.budget, self.last_latency), self.dt)

    def replan(self, k: int, reason: str, merged: list[str]) -> tuple[int, list[str]] | None:
        """Plan at ``k`` and fly the current plan until the new one takes over; returns (switch step, triggers meanwhile)."""
        first = self.seg_pos is None  # planned before take-off: charged nothing
        ks = k + self.lead_steps()
        if ks >= self.K1 - 1:  # the mission ends before a new plan could take over
            self.log.append({"t": _r(float(self.times[k])), "step": k, "type": "replan_skipped", "reason": reason,
                             "detail": "the mission ends before a plan computed now would take over"})
            self.fly(k, self.K1 - 1, stop_on_events=False)
            return None
        new = self.compute_plan(k, ks, reason, merged)
        charged = 0.0 if first else self.latency.charged((ks - k) * self.dt, new["wall"])
        k_switch = max(ks, k + steps_for(charged, self.dt))
        new["entry"]["compute_end"] = _r(float(self.times[k]) + charged)
        new["entry"]["latency"] = _r(charged)
        if not first:
            self.last_latency = charged
        _, triggers = self.fly(k, min(k_switch, self.K1 - 1), stop_on_events=False)
        if k_switch >= self.K1 - 1:
            new["entry"].update({"switch_t": None, "late": True})
            return None
        self.install(new, ks, k_switch)
        return k_switch, triggers

    # ------------------------------------------------------------------ the loop
    def run(self) -> MissionResult:
        t_start = time.perf_counter()
        self.plan_time = 0.0
        self.last_latency = 0.0
        self.log.append({"t": 0.0, "step": 0, "type": "start", "mission": self.name, "seed": self.seed,
                         "policy": self.policy.name, "planner": self.planner.name, "true_targets": self.truth.n,
                         "duration": _r(self.duration), "dt": _r(self.dt), "latency": self.latency.name})
        self.step(0)
        k, reason, merged = 0, "start", []
        while k < self.K1 - 1:
            if not self.alive.any():
                for j in range(k + 1, self.K1):
                    self.step(j)
                break
            got = self.replan(k, reason, merged)
            if got is None:
                break
            ks, merged = got
            if merged:  # events while the plan was computed: one replan, started at the switch
                k, reason = ks, merged[0]
                continue
            k, reason, merged = self.fly_window(ks)
        return self.finish(time.perf_counter() - t_start)

    def fly_window(self, ks: int) -> tuple[int, str, list[str]]:
        """Fly the plan installed at ``ks`` until an event, or until the next replan must start to be ready at its end."""
        k_end = min(ks + self.seg_pos.shape[1] - 1, self.K1 - 1)
        k_trig = k_end if k_end >= self.K1 - 1 else max(ks, k_end - self.lead_steps())
        stop, trig = self.fly(ks, k_trig, stop_on_events=True)
        if stop is not None:
            return stop, trig[0], []
        if k_trig < self.K1 - 1:
            self.log.append({"t": _r(float(self.times[k_trig])), "step": k_trig, "type": "window_end",
                             **({"window_ends": _r(float(self.times[k_end]))} if k_trig < k_end else {})})
        return k_trig, "window_end", []

    def finish(self, wall: float) -> MissionResult:
        sc = self.sc
        flown = Plan(tuple(Path(self.times, self.pos[u], self.head[u]) for u in range(len(sc.vehicles))),
                     sc.team.names)
        feas = check_plan(flown, sc.vehicles, sc.bounds)
        if not feas.ok:
            raise RuntimeError(f"the flown paths are not flyable: {feas.summary()}")
        ev = None
        if self.truth.targets is not None:
            ev = evaluate(flown, sc, self.truth.targets, objective=self.objective, seed=self.look_seed)
        loss = float(sum(x["cost"] for x in self.lost))
        det = self.tracks.count
        metrics = {
            "mission": self.name, "seed": self.seed, "policy": self.policy.name, "planner": self.planner.name,
            "duration": self.duration, "true_targets": self.truth.n,
            "G": self.tracks.g, "G_s": self.tracks.g - loss, "detections": det,
            "observations": self.tracks.observations,
            "obs_per_target": self.tracks.observations / det if det else 0.0,
            "cdp": det / self.truth.n if self.truth.n else 0.0,
            "uavs_lost": len(self.lost), "losses": [{**x, "t": _r(x["t"])} for x in self.lost],
            "loss_cost": loss, "replans": self.replans,
            "windows": [e["window"] for e in self.log if e["type"] == "replan"],
            "evaluator": None if ev is None else {k: v for k, v in ev.row().items() if not k.endswith("_se")},
            "flyable": True,
        }
        self.log.append({"t": _r(float(self.times[-1])), "step": self.K1 - 1, "type": "end",
                         "G": _r(metrics["G"]), "G_s": _r(metrics["G_s"]), "detections": det,
                         "observations": self.tracks.observations, "uavs_lost": len(self.lost),
                         "replans": self.replans})
        metrics["wall_time"] = wall
        metrics["planning_time"] = self.plan_time
        metrics["real_time_factor"] = self.duration / wall if wall > 0 else math.inf
        return MissionResult(None, sc, flown, self.log, metrics, self.tracks.phi, self.tracks, self.truth,
                             self.segments, ev, wall, self.name)


def run_mission(scenario: Scenario, planner: Planner | str | None = None,
                policy: HorizonPolicy | str | None = None, *, targets: int | None = None,
                target_mean: float | None = None, objective: Objective | None = None,
                planning: PlanningSettings | None = None, replan_on=EVENT_TYPES, seed: int = 0,
                name: str | None = None, progress: ProgressFn | None = None, latency: str | float = "none",
                latency_scale: float = 1.0) -> MissionResult:
    """Simulate a receding-horizon mission end to end (module docstring); the same inputs give the same log.

    From Python: ``scenario`` is the whole mission (its grid ``dt`` and
    ``duration`` are the mission's; its threats with ``appears_at > 0`` are
    pop-ups), ``planner`` a :class:`~trajopt_sat.planning.Planner` or a
    planner's name (default options), ``policy`` a
    :class:`~trajopt_sat.mission.policies.HorizonPolicy` or a policy's name
    (``poisson``, ``fixed``, ``greedy``, ``none``); the true targets are
    exactly ``targets`` or a Poisson number of mean ``target_mean``, drawn
    from the scenario's prior with ``seed``; ``objective`` is G (default:
    constant importance); ``planning`` says how each window is planned;
    ``replan_on`` the event types that end a window early; ``latency``
    how much mission time each replan costs while the team flies on
    (``"none"``, ``"budget"``, ``"measured"`` or seconds,
    :mod:`trajopt_sat.mission.latency`; ``latency_scale`` multiplies measured
    wall time). Events that would trigger a replan while one is being
    computed are merged into one replan, started when the plan being
    computed takes over (a computer plans one plan at a time, and the merged
    replan plans with everything those events told). With ``"measured"``
    the same inputs need not give the same log.

    A mission file's :class:`MissionSpec` runs through
    :func:`trajopt_sat.mission.run_mission` (the same loop; the TOML tables
    become these arguments, :func:`trajopt_sat.mission.setup.mission_arguments`).
    """
    return _make_run(scenario, planner, policy, targets=targets, target_mean=target_mean, objective=objective,
                     planning=planning, replan_on=replan_on, seed=seed, name=name, progress=progress,
                     latency=latency, latency_scale=latency_scale).run()


def first_window_problem(scenario: Scenario, planner: Planner | str | None = None,
                         policy: HorizonPolicy | str | None = None, **kwargs) -> PlanningProblem:
    """The planning problem of a mission's first replan (:func:`run_mission`'s arguments), without planning it."""
    run = _make_run(scenario, planner, policy, **kwargs)
    run.plan_time, run.last_latency = 0.0, 0.0
    run.step(0)
    return run.window_problem(0, 0)["problem"]


def _make_run(scenario: Scenario, planner: Planner | str | None = None, policy: HorizonPolicy | str | None = None,
              *, targets: int | None = None, target_mean: float | None = None, objective: Objective | None = None,
              planning: PlanningSettings | None = None, replan_on=EVENT_TYPES, seed: int = 0,
              name: str | None = None, progress: ProgressFn | None = None, latency: str | float = "none",
              latency_scale: float = 1.0) -> "_Run":
    """:func:`run_mission`'s arguments checked, as a run ready to start."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"run_mission needs a Scenario or a MissionSpec, got {type(scenario).__name__}")
    if isinstance(planner, str):
        planner = get_planner(planner)
    if not isinstance(planner, Planner):
        raise TypeError(f"planner must be a Planner or a planner's name, got {planner!r}")
    if policy is None:
        policy = "poisson"
    if isinstance(policy, str):
        if policy not in POLICIES:
            raise ValueError(f"unknown horizon policy {policy!r}; known: {sorted(POLICIES)}")
        policy = POLICIES[policy]()
    if not isinstance(policy, HorizonPolicy):
        raise TypeError(f"policy must be a HorizonPolicy or a policy's name, got {policy!r}")
    if (targets is None) == (target_mean is None):
        raise ValueError("give exactly one of targets (a fixed number) and target_mean (a Poisson mean)")
    if targets is not None and (isinstance(targets, bool) or not isinstance(targets, (int, np.integer))
                                or targets < 0):
        raise ValueError(f"targets must be an integer >= 0, got {targets!r}")
    if target_mean is not None and not (isinstance(target_mean, (int, float)) and not isinstance(target_mean, bool)
                                        and math.isfinite(target_mean) and target_mean >= 0):
        raise ValueError(f"target_mean must be a number >= 0, got {target_mean!r}")
    objective = objective if objective is not None else Objective(importance="constant", metric="G")
    if objective.metric != "G":
        raise ValueError(f"a mission accumulates G: objective metric must be 'G', got {objective.metric!r}")
    if callable(objective.importance) or callable(objective.time_factor):
        raise ValueError("a mission's objective needs importance 'constant' or 'decaying' and a constant "
                         "time_factor (the tracks accumulate G as flown)")
    planning = planning if planning is not None else PlanningSettings()
    if planning.samples_per_hour is not None:
        m = units.HOUR / planning.samples_per_hour / scenario.dt
        if abs(m - round(m)) > 1e-9 or round(m) < 1:
            raise ValueError(f"planning samples_per_hour {planning.samples_per_hour:g}: the planning step "
                             f"({units.HOUR / planning.samples_per_hour:g} s) must be a whole number of the "
                             f"mission's dt ({scenario.dt:g} s)")
    bad = [e for e in replan_on if e not in EVENT_TYPES]
    if bad:
        raise ValueError(f"replan_on: unknown event type(s) {bad}; known: {list(EVENT_TYPES)}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    lat = Latency.parse(latency, scale=latency_scale, budget=planning.budget)
    mission_limits(scenario, planner, planning, targets=targets, target_mean=target_mean)
    return _Run(scenario, planner, policy, objective=objective, planning=planning, target_count=targets,
                target_mean=target_mean, replan_on=tuple(replan_on), seed=int(seed),
                name=name if name is not None else scenario.name, progress=progress, latency=lat)


__all__ = ["MEASURED_FIELDS", "strip_measured", "MissionResult", "MissionLimitError", "PlanningSettings", "EVENT_TYPES", "MAX_MISSION_SAMPLES",
           "mission_limits", "run_mission", "first_window_problem"]
