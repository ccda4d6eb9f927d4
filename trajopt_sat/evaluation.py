"""The evaluator: G (eq. 3.1), G_s (eq. 3.2) and the Table 3.4 metrics.

One evaluator scores every planner. For each candidate plan it

1. finds which UAVs are alive at each step (a UAV inside a threat's kill
   radius is lost at that step and looks no more);
2. finds every *look* -- a (UAV, step, target) with the target inside the
   sensor footprint (eq. 3.4) -- using a blocked bounding-box search so that
   targets far from the path are never touched;
3. draws the detection of each look with probability P_D (eq. 3.5-3.6) from
   *common random numbers*: the uniform for a look is a hash of (seed, target
   id, step, UAV), so every plan scored with the same seed and targets sees
   the same draws and particle comparisons are not noise (steps 2-3 are the
   look model of :mod:`trajopt_sat.looks`, shared with the mission truth);
4. fuses the observations of all UAVs per step (centralised fusion) and runs
   the CV Kalman filter of system 3.3 per detected target
   (:mod:`trajopt_sat.tracking`), accumulating
   ``sum_k alpha_{n,k} lambda_k tr(I_{n,k})`` with tr(I) = 0 before the first
   detection;
5. averages over runs (groups of targets) with standard errors.

Definitions used in the tables: a *detection* is a target observed at least
once; *observations* count every successful look (two UAVs seeing the same
target at the same step count two); obs/target = observations / detections;
CDP = detections / targets. G1 uses alpha = 1, G2 the decaying importance
``alpha = eta^d`` with ``eta^10 = 0.01`` (``d`` observations before the step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from . import tracking
from .looks import find_looks
from .tracking import ETA_DEFAULT
from .scenario import Scenario
from .targets import TargetSet
from .paths import Plan


# ---------------------------------------------------------------------------
# objective


@dataclass(frozen=True)
class Objective:
    """What a plan is worth.

    importance : ``"constant"`` (alpha = 1), ``"decaying"`` (alpha =
        eta^d, eq. in Section 3.6.7) or a callable ``f(obs_before, t) ->
        alpha`` taking an int array of observations so far (per target) and
        the time in s.
    eta : decay per observation (default :data:`trajopt_sat.tracking.ETA_DEFAULT`, ``0.01**0.1``).
    time_factor : None (lambda = 1), a number, or a callable ``f(times) ->
        (K,)`` array of lambda_k.
    metric : the score planners maximise: ``"G"`` (G or G_s when threats are
        present) or ``"CDP"``.
    """

    importance: str | Callable = "constant"
    eta: float = ETA_DEFAULT
    time_factor: float | Callable | None = None
    metric: str = "G"

    def __post_init__(self) -> None:
        if not callable(self.importance) and self.importance not in ("constant", "decaying"):
            raise ValueError(f"objective importance must be 'constant', 'decaying' or a callable, got {self.importance!r}")
        if not (0 < self.eta <= 1):
            raise ValueError(f"objective eta must lie in (0, 1], got {self.eta!r}")
        if self.metric.upper() not in ("G", "CDP"):
            raise ValueError(f"objective metric must be 'G' or 'CDP', got {self.metric!r}")
        object.__setattr__(self, "metric", self.metric.upper())
        if self.time_factor is not None and not callable(self.time_factor):
            tf = float(self.time_factor)
            if not math.isfinite(tf) or tf < 0:
                raise ValueError(f"objective time_factor must be >= 0, got {self.time_factor!r}")

    def lambdas(self, times: np.ndarray) -> np.ndarray | None:
        if self.time_factor is None:
            return None
        if callable(self.time_factor):
            lam = np.asarray(self.time_factor(times), dtype=float)
            if lam.shape != times.shape or not np.all(np.isfinite(lam)):
                raise ValueError(f"objective time_factor returned shape {lam.shape}, expected {times.shape} finite values")
            return lam
        return np.full(times.shape, float(self.time_factor))


G1_OBJECTIVE = Objective("constant")
G2_OBJECTIVE = Objective("decaying")
CDP_OBJECTIVE = Objective(metric="CDP")


# ---------------------------------------------------------------------------
# the batched kernel


@dataclass(frozen=True)
class BatchScores:
    """Scores of B candidate plans against one target set (arrays (B, R) over R target groups).

    g, g1, g2 : information value under the objective, alpha = 1, decaying
    alpha (with the objective's eta); detections, observations : counts; lost : (B,) UAVs lost;
    loss_cost : (B,) summed G_m of the lost UAVs; kill_step : (B, U) first
    step at which each UAV is lost (K if never); phi : (B, K) summed tr(I) per
    step (over all targets) when requested.
    """

    g: np.ndarray
    g1: np.ndarray
    g2: np.ndarray
    detections: np.ndarray
    observations: np.ndarray
    lost: np.ndarray
    loss_cost: np.ndarray
    kill_step: np.ndarray
    n_targets: np.ndarray
    phi: np.ndarray | None = None

    @property
    def g_s(self) -> np.ndarray:
        return self.g.sum(axis=1) - self.loss_cost

    @property
    def cdp(self) -> np.ndarray:
        return self.detections.sum(axis=1) / self.n_targets.sum()

    def score(self, objective: Objective) -> np.ndarray:
        """(B,) the scalar a planner maximises: G_s (G minus losses) or CDP."""
        if objective.metric == "CDP":
            return self.cdp
        return self.g_s


def kill_steps(positions: np.ndarray, scenario: Scenario, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First step each UAV is inside a kill radius, and the cost of losing it.

    positions : (B, U, K, 2). Returns kill_step (B, U) int (K when never) and
    cost (B, U) (the threat's G_m, 0 when never killed).
    """
    B, U, K, _ = positions.shape
    ks = np.full((B, U), K, dtype=np.int64)
    cost = np.zeros((B, U))
    for th in scenario.threats:
        inside = th.inside(positions, times)
        hit = inside.any(axis=-1)
        first = np.where(hit, inside.argmax(axis=-1), K)
        better = first < ks
        ks = np.where(better, first, ks)
        cost = np.where(better, th.cost, cost)
    return ks, cost


def score_batch(
    positions: np.ndarray,
    scenario: Scenario,
    targets: TargetSet,
    *,
    objective: Objective = G1_OBJECTIVE,
    seed: int = 0,
    groups: np.ndarray | None = None,
    n_groups: int = 1,
    information: bool = True,
    want_phi: bool = False,
) -> BatchScores:
    """Score B candidate team plans at once: positions (B, U, K, 2) metres.

    The time grid is ``scenario.times`` and must match ``targets.times``.
    ``groups`` (N,) assigns targets to ``n_groups`` runs (default: one run).
    ``information=False`` skips the tracker (CDP, detections and
    observations only; g, g1, g2 are then zero).
    """
    pos = np.asarray(positions, dtype=float)
    if pos.ndim != 4 or pos.shape[-1] != 2:
        raise ValueError(f"positions must have shape (B, U, K, 2), got {pos.shape}")
    B, U, K, _ = pos.shape
    if U != len(scenario.vehicles):
        raise ValueError(f"positions hold {U} UAVs, scenario {scenario.name!r} has {len(scenario.vehicles)}")
    if targets.n_steps != K:
        raise ValueError(
            f"targets have {targets.n_steps} steps but the plans have {K}: sample targets on the plan's time grid "
            f"(or resample the plan)")
    if not np.all(np.isfinite(pos)):
        raise ValueError("positions contain NaN or infinite values")
    if want_phi and B != 1:
        raise ValueError(f"want_phi needs a single plan (B = 1), got B = {B}")
    times = targets.times
    N = targets.n
    if groups is None:
        groups = np.zeros(N, dtype=np.int64)
        n_groups = 1
    ks, kcost = kill_steps(pos, scenario, times)
    b, u, k, n, w = find_looks(pos, ks, scenario, targets, seed)
    det = np.zeros((B, n_groups))
    obs = np.zeros((B, n_groups))
    g = np.zeros((B, n_groups))
    g1 = np.zeros((B, n_groups))
    g2 = np.zeros((B, n_groups))
    phi = np.zeros((B, K)) if want_phi else None
    if b.size:
        j_full = b * N + n  # (plan, target) pair of each look
        if information:
            # fuse looks at the same (plan, target, step): one update with the summed inverse variance
            ukey, inv_idx, counts = np.unique(j_full * K + k, return_inverse=True, return_counts=True)
            wsum = np.bincount(inv_idx, weights=w)
            kk = ukey % K
            ujs, jidx = np.unique(ukey // K, return_inverse=True)
            looks_per_j = np.bincount(jidx, weights=counts, minlength=ujs.size)
        else:
            # detections and observation counts only: no per-step fusion needed
            ujs, jidx = np.unique(j_full, return_inverse=True)
            looks_per_j = np.bincount(jidx, minlength=ujs.size).astype(float)
        ub, un = ujs // N, ujs % N
        grp = groups[un]
        np.add.at(det, (ub, grp), 1.0)
        np.add.at(obs, (ub, grp), looks_per_j)
        if information:
            lam = objective.lambdas(times)
            user = objective.importance if callable(objective.importance) else None
            acc = tracking.accumulate_information(
                K, kk, jidx, wsum, counts, ujs.size,
                dt=scenario.dt, accel_var=scenario.accel_var,
                p0_vel_var=scenario.velocity_prior_std ** 2,
                time_factor=lam, importance=user, eta=objective.eta, t0=float(times[0]),
                compiled=not want_phi,  # the same G1, G2 to the bit; phi only in NumPy's summation order
            )
            np.add.at(g1, (ub, grp), acc.g1)
            np.add.at(g2, (ub, grp), acc.g2)
            if user is not None:
                np.add.at(g, (ub, grp), acc.g_user)
            elif objective.importance == "decaying":
                g = g2.copy()
            else:
                g = g1.copy()
            if want_phi:
                phi = acc.phi[None, :]
    n_t = np.bincount(groups, minlength=n_groups).astype(float)
    lost = (ks < K).sum(axis=1)
    return BatchScores(g=g, g1=g1, g2=g2, detections=det, observations=obs, lost=lost,
                       loss_cost=kcost.sum(axis=1), kill_step=ks, n_targets=n_t, phi=phi)


# ---------------------------------------------------------------------------
# single-plan evaluation with statistics


def _mean_se(x: np.ndarray) -> tuple[float, float]:
    """Mean over runs and its standard error (NaN with a single run)."""
    x = np.asarray(x, dtype=float)
    if x.size > 1:
        return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size))
    return float(x.mean()), float("nan")


@dataclass(frozen=True)
class Evaluation:
    """A plan's scores: means per run (a run = one target set) with standard errors.

    G : under the objective's importance and time factor; G1 : alpha = 1;
    G2 : decaying alpha; G_s : G minus the value of UAVs lost (eq. 3.2);
    detections, observations : per run; obs_per_target = observations /
    detections; cdp = detections / targets per run. ``se`` maps each name to
    its standard error over runs (NaN with a single run). ``lost`` lists
    (UAV name, time s) of each UAV lost. ``phi`` (K,) is the mean per run of
    sum_n tr(I_{n,k}).
    """

    G: float
    G1: float
    G2: float
    G_s: float
    detections: float
    observations: float
    obs_per_target: float
    cdp: float
    runs: int
    targets_per_run: float
    uavs_lost: int
    lost: tuple[tuple[str, float], ...]
    se: dict = field(default_factory=dict)
    per_run: dict = field(default_factory=dict, repr=False)
    phi: np.ndarray | None = field(default=None, repr=False)
    objective: Objective = G1_OBJECTIVE

    @property
    def score(self) -> float:
        return self.cdp if self.objective.metric == "CDP" else self.G_s

    def row(self) -> dict:
        """A flat dict for tables and JSON."""
        d = {
            "G": self.G, "G1": self.G1, "G2": self.G2, "G_s": self.G_s,
            "detections": self.detections, "observations": self.observations,
            "obs_per_target": self.obs_per_target, "cdp": self.cdp,
            "uavs_lost": self.uavs_lost, "runs": self.runs, "targets_per_run": self.targets_per_run,
        }
        for k, v in self.se.items():
            d[f"{k}_se"] = v
        return d


def run_edges(n: int, runs: int) -> np.ndarray:
    """(runs + 1,) the first target index of each run when ``n`` targets are split into ``runs`` runs, in order."""
    return np.linspace(0, n, runs + 1).astype(np.int64)


def check_scored_plan(plan: Plan, scenario: Scenario, *, flyable: bool = True) -> Plan:
    """The plan on ``scenario``'s look grid, or ValueError for a plan the evaluator cannot score there.

    Refused: a plan that is not flyable (with ``flyable``), another team
    size, or a grid that does not nest in the scenario's (every sample is a
    look, so a plan is never scored sample by sample off the looks). A
    nesting grid (same start and end, one step a whole multiple of the
    other) is resampled exactly: a coarser plan along its arcs, a finer one
    at the look times (:func:`~trajopt_sat.paths.plan_on_grid`).
    """
    from .paths import check_plan, plan_on_grid

    if flyable:
        feas = check_plan(plan, scenario)
        if not feas.ok:
            raise ValueError(f"plan is not flyable: {feas.summary()}")
    if len(plan.paths) != len(scenario.vehicles):
        raise ValueError(f"plan has {len(plan.paths)} paths, scenario has {len(scenario.vehicles)} vehicles")
    return plan_on_grid(plan, scenario.vehicles, scenario.dt, scenario.n_steps, float(scenario.times[0]),
                        what="the plan", target=f"the looks of scenario {scenario.name!r}", flyable=False)


def evaluate(
    plan: Plan,
    scenario: Scenario,
    targets: TargetSet | Sequence[TargetSet],
    *,
    objective: Objective | None = None,
    seed: int = 0,
    runs: int | None = None,
    check: bool = True,
) -> Evaluation:
    """Score ``plan`` on ``scenario`` against sampled ``targets``.

    targets : one :class:`TargetSet` (split into ``runs`` equal groups when
    ``runs`` is given) or a sequence of sets (one run each, on the same grid).
    seed : the common-random-number seed of the detection draws.
    check : refuse a plan that is not flyable for the scenario's vehicles and region.
    A plan on a grid that nests in the scenario's is resampled exactly first
    (:func:`check_scored_plan`); any other grid is refused, naming both.
    """
    objective = objective or G1_OBJECTIVE
    plan = check_scored_plan(plan, scenario, flyable=check)
    sets = [targets] if isinstance(targets, TargetSet) else list(targets)
    if not sets:
        raise ValueError("targets: need at least one target set")
    if runs is not None:
        if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
            raise ValueError(f"runs must be a positive integer, got {runs!r}")
        if len(sets) == 1 and runs > sets[0].n:
            # an empty run has CDP 0/0: every run needs at least one target
            raise ValueError(f"runs = {runs} is more than the {sets[0].n} targets of the set: each run needs at "
                             f"least one target (give runs <= {sets[0].n}, or more targets)")
    pos = plan.positions[None]
    per = {k: [] for k in ("G", "G1", "G2", "detections", "observations", "n")}
    phi_acc = None
    kill = None
    for ts in sets:
        if ts.n_steps != pos.shape[2] or not np.allclose(ts.times, plan.times, atol=1e-6):
            raise ValueError(
                f"targets are on a grid of {ts.n_steps} steps (dt={ts.times[1] - ts.times[0]:.6g} s); the plan has "
                f"{pos.shape[2]} steps (dt={plan.dt:.6g} s): they must match")
        if runs and len(sets) == 1:
            groups = np.repeat(np.arange(runs), np.diff(run_edges(ts.n, runs)))
            ng = runs
        else:
            groups, ng = None, 1
        sc = score_batch(pos, scenario, ts, objective=objective, seed=seed, groups=groups, n_groups=ng, want_phi=True)
        per["G"].extend(sc.g[0])
        per["G1"].extend(sc.g1[0])
        per["G2"].extend(sc.g2[0])
        per["detections"].extend(sc.detections[0])
        per["observations"].extend(sc.observations[0])
        per["n"].extend(sc.n_targets)
        phi_acc = sc.phi[0] if phi_acc is None else phi_acc + sc.phi[0]
        kill = (sc.kill_step[0], sc.loss_cost[0])
    return evaluation_from_runs(per, phi_acc, kill, plan, objective)


def evaluation_from_runs(per: dict, phi_sum: np.ndarray | None, kill: tuple[np.ndarray, np.ndarray], plan: Plan,
                         objective: Objective) -> Evaluation:
    """An :class:`Evaluation` from per-run sums.

    per : ``{"G", "G1", "G2", "detections", "observations", "n"}`` -> one
    value per run (run sums; ``n`` the run's targets); phi_sum : (K,) the
    sum over runs of each run's per-step ``sum tr(I)``, or None; kill :
    ``(kill_step (U,), loss)``: each UAV's first step inside a kill radius and the summed
    value of the UAVs lost (:func:`kill_steps`).
    """
    arr = {k: np.asarray(v, dtype=float) for k, v in per.items()}
    R = arr["G"].size
    stats = {k: _mean_se(arr[k]) for k in ("G", "G1", "G2", "detections", "observations")}
    cdp_runs = arr["detections"] / arr["n"]
    stats["cdp"] = _mean_se(cdp_runs)
    ks, cost = kill
    K = len(plan.times)
    lost = tuple((plan.names[i], float(plan.times[ks[i]])) for i in range(len(ks)) if ks[i] < K)
    gs_runs = arr["G"] - cost
    stats["G_s"] = _mean_se(gs_runs)
    opt_runs = np.where(arr["detections"] > 0, arr["observations"] / np.maximum(arr["detections"], 1), 0.0)
    stats["obs_per_target"] = _mean_se(opt_runs)
    total_det = arr["detections"].sum()
    return Evaluation(
        G=stats["G"][0], G1=stats["G1"][0], G2=stats["G2"][0], G_s=stats["G_s"][0],
        detections=stats["detections"][0], observations=stats["observations"][0],
        obs_per_target=float(arr["observations"].sum() / total_det) if total_det else 0.0,
        cdp=stats["cdp"][0], runs=R, targets_per_run=float(arr["n"].mean()),
        uavs_lost=len(lost), lost=lost,
        se={k: v[1] for k, v in stats.items()},
        per_run={k: v for k, v in arr.items()},
        phi=phi_sum / R if phi_sum is not None else None,
        objective=objective,
    )


def metrics_table(rows: Sequence[tuple[str, Evaluation]], *, with_se: bool = True) -> str:
    """A plain-text table of G1, G2, detections, observations, obs/target, CDP (and G_s, losses)."""
    cols = ["plan", "G1", "G2", "G_s", "dets", "obs", "obs/target", "CDP", "lost"]
    lines = []
    data = []
    for name, e in rows:
        def f(v, s, fmt):
            if with_se and s == s and s is not None:
                return f"{v:{fmt}} ± {s:{fmt}}"
            return f"{v:{fmt}}"
        data.append([
            name,
            f(e.G1, e.se.get("G1"), ".4g"),
            f(e.G2, e.se.get("G2"), ".4g"),
            f(e.G_s, e.se.get("G_s"), ".4g"),
            f(e.detections, e.se.get("detections"), ".1f"),
            f(e.observations, e.se.get("observations"), ".1f"),
            f"{e.obs_per_target:.2f}",
            f(100 * e.cdp, 100 * e.se.get("cdp", float("nan")), ".1f") + " %",
            str(e.uavs_lost),
        ])
    widths = [max(len(c), *(len(r[i]) for r in data)) for i, c in enumerate(cols)]
    lines.append("  ".join(c.ljust(w) for c, w in zip(cols, widths)))
    lines.append("  ".join("-" * w for w in widths))
    for r in data:
        lines.append("  ".join(v.ljust(w) for v, w in zip(r, widths)))
    return "\n".join(lines)
