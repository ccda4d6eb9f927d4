r"""Table 3.4 of the seed: five path sets (and this toolkit's NLP-refined plans) on the Chapter 3 map.

Path sets (seed Section 3.6.7, Figures 3.11-3.15):

* ``mpso-alpha1`` -- the modified PSO optimising G1 (alpha = 1);
* ``mpso-decaying`` -- the modified PSO optimising G2 (alpha = eta^d, eta^10 = 0.01);
* ``mpso-threats`` -- the modified PSO optimising G_s (alpha = 1) against the
  six SAM sites of ``"ch3-threats"``; while optimising, each site's kill
  radius is widened by ``threat_margin`` metres and the cost of a lost UAV
  is ``threat_cost_opt`` (a keep-out weighting, see below);
* ``mpso-threats-seedGm`` -- the same, optimised with the seed's G_m =
  20,000 and the bare kill radius (shown to explain the weighting);
* ``ladder-prior`` / ``ladder-noprior`` -- :func:`solvers.patterns.ladder_plan`
  over the prior's 5-95 % box or the whole region;
* ``mpso-nlp-alpha1`` / ``mpso-nlp-decaying`` / ``mpso-nlp-threats`` -- the
  planner ``"mpso-nlp"`` (when it is registered) for the same three settings.

Protocol (the seed's): optimise at 120 samples/h on six 500-target sets
(:meth:`trajopt_sat.planning.PlanningProblem.sample` with three guide and three
score sets), 256 particles; upsample the best plan to 360 samples/h with
:func:`trajopt_sat.paths.resample_plan` (exact arcs); evaluate at 360
samples/h with :func:`trajopt_sat.evaluation.evaluate` on 100 runs x 1,000
targets drawn from a seed stream never used in optimisation. Every path set
sees the same evaluation targets and the same detection draws (common random
numbers), so differences between rows are not sampling noise of the targets.

Threat weighting. In this toolkit's units (G in 1/m^2 + s^2/m^2, our
sigma_v model) G1 of a plan is ~1e9 per 1,000 targets, so the seed's G_m =
20,000 is ~1e-5 of G: a planner maximising G_s barely notices it, and what
keeps a UAV away from a site is only the information it would not gather
after being shot down -- little near the end of the mission. The
threat-aware path set is therefore optimised with a loss cost of
``threat_cost_opt`` (default 1e12, larger than any attainable G) and a kill
radius widened by ``threat_margin`` (default 250 m, ~5x the largest gap
between the 30-s chords the optimiser samples and the exact arcs), so the
optimiser treats the kill zones as keep-out areas. It is *evaluated* with the
seed's G_m = 20,000 and 3 nmi radius like every other row.

Work is split into tasks for :mod:`trajopt_sat.executor`: one per planner
run (``plan/<path set>/r<restart>``) and one per (path set, chunk of
evaluation runs) (``eval/<path set>/c<chunk>``). Seeds come from
:func:`trajopt_sat.executor.derive_seed` of the study seed and a name, so the
results do not depend on the executor or the number of workers, and a run
killed part way resumes from its output folder to the same ``results.json``.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder
from trajopt_sat.evaluation import G1_OBJECTIVE, G2_OBJECTIVE, evaluate, kill_steps
from trajopt_sat.executor import (Executor, RunStore, StaleResultsError, Task, derive_seed, json_clean, make_executor,
                                  run_tasks)
from trajopt_sat.scenario import Scenario, Threat, builtin_scenario
from trajopt_sat.paths import Plan, check_plan, resample_plan
from trajopt_sat.planfile import plan_from_dict
from trajopt_sat.planfile import plan_to_dict, save_plan

DEFAULT_OUT = Path("out/ch3_table34")

#: The seed's Table 3.4 (100 runs x 1,000 targets; G in the seed's units).
SEED_TABLE_3_4: dict[str, dict[str, float]] = {
    "opt_alpha1": {"G1": 5.2e12, "G2": 5.8e11, "detections": 203, "observations": 996, "obs_per_target": 4.9},
    "opt_decaying": {"G1": 4.7e12, "G2": 6.5e11, "detections": 251, "observations": 1015, "obs_per_target": 4.0},
    "opt_threats": {"G1": 4.4e12, "G2": 5.6e11, "detections": 202, "observations": 834, "obs_per_target": 4.1},
    "ladder_prior": {"G1": 3.7e12, "G2": 6.1e11, "detections": 270, "observations": 917, "obs_per_target": 3.4},
    "ladder_noprior": {"G1": 2.5e12, "G2": 4.3e11, "detections": 195, "observations": 663, "obs_per_target": 3.4},
}
SEED_LABELS = {
    "opt_alpha1": "Optimized with alpha = 1 (Fig. 3.11)",
    "opt_decaying": "Optimized with decaying alpha (Fig. 3.12)",
    "opt_threats": "Optimized with alpha = 1 and threats (Fig. 3.13)",
    "ladder_prior": "Ladder with prior (Fig. 3.14)",
    "ladder_noprior": "Ladder without prior (Fig. 3.15)",
}
#: The seed's G1 ratio of its best plan to the informed ladder (5.2 / 3.7).
SEED_G1_RATIO = SEED_TABLE_3_4["opt_alpha1"]["G1"] / SEED_TABLE_3_4["ladder_prior"]["G1"]

METRICS = ("G1", "G2", "G_s", "detections", "observations", "obs_per_target", "cdp")
TABLE_COLUMNS = ("G1", "G2", "detections", "observations", "obs_per_target")


@dataclass(frozen=True)
class StudyConfig:
    """Settings of the study (SI units).

    particles, iterations : swarm size and updates of each optimiser run;
    restarts : independent optimiser runs per path set (the best on the
        planning score sets is kept -- never judged on evaluation targets);
    plan_targets, n_guide, n_score : the planning target sets;
    opt_rate, eval_rate : samples/h while optimising and while evaluating
        (``eval_rate / opt_rate`` must be a whole number);
    eval_chunks x runs_per_chunk runs of targets_per_run targets;
    duration_h : mission length, h;
    threat_margin : m added to each kill radius while optimising the
        threat-aware set; threat_cost_opt : G_m while optimising it;
    nlp_planner : name of the NLP-refined planner (skipped when absent);
        nlp_options : its options as ``(name, value)`` pairs (default: the
        planner's own defaults -- its NLP repair per particle makes the PSO
        swarm above far too slow); nlp_restarts : its runs per path set;
    seed : the study seed.
    """

    particles: int = 256
    iterations: int = 30
    restarts: int = 3
    plan_targets: int = 500
    n_guide: int = 3
    n_score: int = 3
    opt_rate: float = 120.0
    eval_rate: float = 360.0
    eval_chunks: int = 10
    runs_per_chunk: int = 10
    targets_per_run: int = 1000
    duration_h: float = 2.0
    threat_margin: float = 250.0
    threat_cost_opt: float = 1e12
    nlp_planner: str = "mpso-nlp"
    nlp_options: tuple = ()
    nlp_restarts: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("particles", "restarts", "nlp_restarts", "plan_targets", "n_guide", "n_score", "eval_chunks",
                     "runs_per_chunk", "targets_per_run"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 0:
            raise ValueError(f"iterations must be a non-negative integer, got {self.iterations!r}")
        ratio = self.eval_rate / self.opt_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"eval_rate / opt_rate must be a whole number, got {self.eval_rate}/{self.opt_rate}")
        if not (self.threat_margin >= 0 and math.isfinite(self.threat_margin)):
            raise ValueError(f"threat_margin must be >= 0 m, got {self.threat_margin!r}")
        if not (self.threat_cost_opt >= 0 and math.isfinite(self.threat_cost_opt)):
            raise ValueError(f"threat_cost_opt must be >= 0, got {self.threat_cost_opt!r}")

    @property
    def upsample(self) -> int:
        return int(round(self.eval_rate / self.opt_rate))

    @property
    def runs(self) -> int:
        return self.eval_chunks * self.runs_per_chunk


FULL = StudyConfig()
QUICK = StudyConfig(particles=24, iterations=4, restarts=1, plan_targets=120, eval_chunks=4, runs_per_chunk=5,
                    targets_per_run=250, nlp_options=(("particles", 4), ("iterations", 1), ("max_iter", 10),
                                                  ("polish_evaluations", 32), ("polish_targets", 500)))


@dataclass(frozen=True)
class PathSet:
    """One row of the table: how its plan is made and what it is compared with."""

    key: str
    label: str
    figure: str
    kind: str  # "optimised" or "ladder"
    planner: str  # registry name
    scenario: str  # "ch3" or "ch3-threats"
    objective: str  # "G1" or "G2" (optimised sets)
    seed_row: str | None = None
    family: str = ""  # "mpso" or "mpso-nlp" for optimised sets
    threat_weighting: str | None = None  # "keepout" or "seed" for threat sets
    must_clear_threats: bool = False


def path_sets(nlp_planner: str = "mpso-nlp") -> tuple[PathSet, ...]:
    """All rows, in table order (the NLP rows use ``nlp_planner``)."""
    rows = [
        PathSet("mpso-alpha1", "Optimised, alpha = 1 (mpso)", "fig_3_11", "optimised", "mpso", "ch3", "G1",
                "opt_alpha1", "mpso"),
        PathSet("mpso-decaying", "Optimised, decaying alpha (mpso)", "fig_3_12", "optimised", "mpso", "ch3", "G2",
                "opt_decaying", "mpso"),
        PathSet("mpso-threats", "Optimised, alpha = 1, threats (mpso)", "fig_3_13", "optimised", "mpso",
                "ch3-threats", "G1", "opt_threats", "mpso", "keepout", True),
        PathSet("ladder-prior", "Ladder with prior", "fig_3_14", "ladder", "ladder", "ch3", "G1", "ladder_prior"),
        PathSet("ladder-noprior", "Ladder without prior", "fig_3_15", "ladder", "ladder-noprior", "ch3", "G1",
                "ladder_noprior"),
        PathSet("mpso-threats-seedGm", "Optimised, alpha = 1, threats, seed's G_m only (mpso)",
                "fig_3_13_seedGm", "optimised", "mpso", "ch3-threats", "G1", None, "mpso", "seed", False),
        PathSet(f"{nlp_planner}-alpha1", f"Optimised, alpha = 1 ({nlp_planner})", "fig_3_11_nlp", "optimised",
                nlp_planner, "ch3", "G1", "opt_alpha1", nlp_planner),
        PathSet(f"{nlp_planner}-decaying", f"Optimised, decaying alpha ({nlp_planner})", "fig_3_12_nlp",
                "optimised", nlp_planner, "ch3", "G2", "opt_decaying", nlp_planner),
        PathSet(f"{nlp_planner}-threats", f"Optimised, alpha = 1, threats ({nlp_planner})", "fig_3_13_nlp",
                "optimised", nlp_planner, "ch3-threats", "G1", "opt_threats", nlp_planner, "keepout", True),
    ]
    return tuple(rows)


# ---------------------------------------------------------------------------
# scenarios


def study_scenario(name: str, rate: float, duration_h: float) -> Scenario:
    """A built-in Chapter 3 scenario at ``rate`` samples/h."""
    return builtin_scenario(name, samples_per_hour=float(rate), duration_h=float(duration_h))


def weighted_threats(scenario: Scenario, margin: float, cost: float) -> Scenario:
    """``scenario`` with every kill radius widened by ``margin`` m and G_m = ``cost`` (for optimising)."""
    return scenario.with_threats([Threat(t.position, t.radius + margin, cost, t.appears_at)
                                  for t in scenario.threats])


def threat_clearance(plan: Plan, scenario: Scenario, *, refine: int = 10) -> dict:
    """Closest approach of each UAV to each threat, on the plan's exact arcs sampled ``refine`` x finer.

    Returns ``{"min_margin_m": min over UAVs and sites of (distance - kill
    radius), "per_uav": {name: min margin m}, "entered": [(uav, site index)]}``.
    """
    fine = resample_plan(plan, scenario.vehicles, refine) if refine > 1 else plan
    pos = fine.positions  # (U, K, 2)
    per_uav: dict[str, float] = {}
    entered: list[list] = []
    best = math.inf
    for u, name in enumerate(fine.names):
        m_u = math.inf
        for i, th in enumerate(scenario.threats):
            active = th.active(fine.times)
            if not active.any():
                continue
            d = np.hypot(pos[u, active, 0] - th.position[0], pos[u, active, 1] - th.position[1])
            margin = float(d.min() - th.radius)
            m_u = min(m_u, margin)
            if margin < 0:
                entered.append([name, i])
        per_uav[name] = m_u
        best = min(best, m_u)
    return {"min_margin_m": best, "per_uav": per_uav, "entered": entered}


# ---------------------------------------------------------------------------
# tasks (module-level so they run in worker processes or on Dask workers)


def _objective(name: str):
    try:
        return {"G1": G1_OBJECTIVE, "G2": G2_OBJECTIVE}[name]
    except KeyError:
        raise ValueError(f"objective must be 'G1' or 'G2', got {name!r}") from None


def plan_task(*, planner: str, options: dict, scenario: str, objective: str, threat_weighting: str | None,
              threat_margin: float, threat_cost_opt: float, rate: float, duration_h: float, n_targets: int,
              n_guide: int, n_score: int, problem_seed: int, planner_seed: int) -> dict:
    """One planner run: returns the plan (``Plan.to_dict``, metres) on the ``rate`` grid and its statistics.

    Ladders (``planner`` ``"ladder"`` / ``"ladder-noprior"``) are drawn
    directly with :func:`solvers.patterns.ladder_plan` on the ``rate`` grid.
    """
    sc = study_scenario(scenario, rate, duration_h)
    if planner in ("ladder", "ladder-noprior"):
        from solvers.patterns import ladder_plan

        plan = ladder_plan(sc, use_prior=(planner == "ladder"))
        return {"plan": plan_to_dict(plan), "status": "success", "planning_score": None, "history": [],
                "iterations": 0, "evaluations": 0, "message": ""}
    from trajopt_sat.planning import PlanningProblem, get_planner

    if threat_weighting == "keepout":
        sc = weighted_threats(sc, threat_margin, threat_cost_opt)
    elif threat_weighting not in (None, "seed"):
        raise ValueError(f"threat_weighting must be None, 'keepout' or 'seed', got {threat_weighting!r}")
    problem = PlanningProblem.sample(sc, n_targets=n_targets, n_guide=n_guide, n_score=n_score,
                                     objective=_objective(objective), seed=problem_seed)
    pl = get_planner(planner, **options)
    extra = {}
    if threat_weighting == "keepout" and pl.takes_initial_swarm:
        extra["initial"] = screened_swarm(problem, pl.options, derive_seed(planner_seed, "initial-swarm"))
    res = pl.plan(problem, rng=planner_seed, **extra)
    return json_clean({
        "plan": plan_to_dict(res.plan), "status": res.status.value, "planning_score": res.score,
        "history": list(res.history), "iterations": res.stats.iterations, "evaluations": res.stats.evaluations,
        "message": res.message,
    })


def screened_swarm(problem, options, seed: int, *, oversample: int = 8):
    """An initial swarm for a PSO planner that starts from paths clear of the problem's threats.

    ``oversample`` x ``options.particles`` random particles
    (:func:`solvers.pso.initial_swarm`) are flown as the planner flies them
    (:func:`solvers.pso.repair_geometric`); the swarm is the particles that
    lose no UAV (``kill_steps`` on the problem's, possibly widened, threats),
    then the ones losing their UAVs latest. Since a lost UAV costs more than
    any attainable G under the keep-out weighting, the planner's global best
    can then never be a plan that loses a UAV.
    """
    from solvers.pso import initial_swarm, repair_geometric, waypoint_steps

    sc = problem.scenario
    n = options.particles
    cand = initial_swarm(problem, oversample * n, np.random.default_rng(seed), waypoint_every=options.waypoint_every)
    pos, _ = repair_geometric(sc, cand, waypoint_steps(sc.n_steps, options.waypoint_every))
    ks, _ = kill_steps(pos, sc, sc.times)  # (B, U), K when never lost
    order = np.lexsort((np.arange(len(cand)), -ks.sum(axis=1), ~(ks == sc.n_steps).all(axis=1)))
    return cand[order[:n]]


@functools.lru_cache(maxsize=2)
def _evaluation_targets(scenario: str, rate: float, duration_h: float, n: int, target_seed: int, id_offset: int):
    sc = study_scenario(scenario, rate, duration_h)
    return sc.sample_targets(n, np.random.default_rng(target_seed), id_offset=id_offset)


def eval_task(*, plan: dict, scenario: str, rate: float, duration_h: float, chunk: int, runs: int,
              targets_per_run: int, target_seed: int, crn_seed: int) -> dict:
    """Evaluate ``plan`` on ``runs`` runs of ``targets_per_run`` fresh targets (one chunk).

    The targets depend only on (``target_seed``, ``chunk``), never on the
    plan, so every path set sees the same ones; target ids are distinct
    across chunks so detection draws are independent between chunks.
    Returns per-run lists of G1, G2, G_s, detections, observations, targets
    and the UAVs lost (name, time s).
    """
    sc = study_scenario(scenario, rate, duration_h)
    n = runs * targets_per_run
    # the target sample does not depend on threats: share it between ch3 and ch3-threats
    targets = _evaluation_targets("ch3", float(rate), float(duration_h), n, int(target_seed), int(chunk) * n)
    p = plan_from_dict(plan)
    e = evaluate(p, sc, targets, runs=runs, seed=crn_seed, objective=G1_OBJECTIVE)
    _, cost = kill_steps(p.positions[None], sc, p.times)
    loss = float(cost.sum())  # summed G_m of the lost UAVs (the same in every run)
    return json_clean({
        "chunk": chunk,
        "G1": e.per_run["G1"], "G2": e.per_run["G2"], "G_s": e.per_run["G"] - loss,
        "detections": e.per_run["detections"], "observations": e.per_run["observations"],
        "targets": e.per_run["n"], "lost": [list(x) for x in e.lost], "loss_cost": loss,
    })


# ---------------------------------------------------------------------------
# aggregation


def _mean_se(x: np.ndarray) -> tuple[float, float]:
    x = np.asarray(x, dtype=float)
    if x.size > 1:
        return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size))
    return float(x.mean()), float("nan")


def aggregate(chunks: Sequence[dict]) -> dict:
    """Means and standard errors over all runs of all chunks (in chunk order)."""
    chunks = sorted(chunks, key=lambda c: c["chunk"])
    cat = {k: np.concatenate([np.asarray(c[k], dtype=float) for c in chunks])
           for k in ("G1", "G2", "G_s", "detections", "observations", "targets")}
    out: dict = {}
    for k in ("G1", "G2", "G_s", "detections", "observations"):
        out[k], out[f"{k}_se"] = _mean_se(cat[k])
    det, obs = cat["detections"], cat["observations"]
    out["obs_per_target"] = float(obs.sum() / det.sum()) if det.sum() > 0 else 0.0
    out["obs_per_target_se"] = _mean_se(np.where(det > 0, obs / np.maximum(det, 1), 0.0))[1]
    out["cdp"], out["cdp_se"] = _mean_se(det / cat["targets"])
    lost = [tuple(x) for x in chunks[0]["lost"]]
    for c in chunks[1:]:
        if [tuple(x) for x in c["lost"]] != lost:
            raise AssertionError("UAV losses differ between evaluation chunks: the plan's losses must be deterministic")
    out["uavs_lost"] = len(lost)
    out["lost"] = [list(x) for x in lost]
    out["runs"] = int(cat["G1"].size)
    out["targets_per_run"] = float(cat["targets"].mean())
    return out


def _ranking(rows: dict[str, dict], keys: Sequence[str], column: str) -> list[str]:
    return sorted(keys, key=lambda k: -rows[k][column])


def compare_orderings(ours: dict[str, dict], mapping: dict[str, str]) -> list[dict]:
    """For each Table 3.4 column, the seed's pairwise orderings and whether ours agree.

    ``mapping`` : seed row -> our path-set key. A pair counts as *resolved*
    when our two means differ by more than 2 combined standard errors.
    """
    seed_rows = [r for r in SEED_TABLE_3_4 if r in mapping]
    out = []
    for col in TABLE_COLUMNS:
        seed_rank = _ranking(SEED_TABLE_3_4, seed_rows, col)
        our_rank = [r for r in _ranking({r: ours[mapping[r]] for r in seed_rows}, seed_rows, col)]
        pairs = []
        for i, a in enumerate(seed_rank):
            for b in seed_rank[i + 1:]:
                sa, sb = SEED_TABLE_3_4[a][col], SEED_TABLE_3_4[b][col]
                if sa == sb:
                    continue
                oa, ob = ours[mapping[a]], ours[mapping[b]]
                diff = oa[col] - ob[col]
                se = math.hypot(oa.get(f"{col}_se", 0.0) or 0.0, ob.get(f"{col}_se", 0.0) or 0.0)
                pairs.append({"higher_in_seed": a, "lower_in_seed": b, "holds": bool(diff > 0),
                              "resolved": bool(abs(diff) > 2 * se) if se == se else None,
                              "ours": [oa[col], ob[col]]})
        out.append({"column": col, "seed_order": seed_rank, "our_order": our_rank,
                    "pairs_holding": sum(p["holds"] for p in pairs), "pairs": pairs})
    return out


def must_show(rows: dict[str, dict], nlp: str) -> dict:
    """The study's claims, measured (see the README for the reasons behind any that fail)."""
    opt_free = [k for k in rows if rows[k]["kind"] == "optimised" and rows[k]["scenario"] == "ch3"]
    out: dict = {}
    if "ladder-prior" in rows and opt_free:
        best = max(opt_free, key=lambda k: rows[k]["G1"])
        ratio = rows[best]["G1"] / rows["ladder-prior"]["G1"]
        out["g1_ratio_best_vs_ladder_prior"] = {"best": best, "ratio": ratio, "threshold": SEED_G1_RATIO,
                                                "holds": bool(ratio >= SEED_G1_RATIO)}
    for fam in ("mpso", nlp):
        keys = {s: f"{fam}-{s}" for s in ("alpha1", "decaying", "threats")}
        if not all(k in rows for k in keys.values()):
            continue
        g2 = {s: rows[k]["G2"] for s, k in keys.items()}
        g1 = {s: rows[k]["G1"] for s, k in keys.items()}
        out[f"{fam}: decaying has the highest G2 of the optimised sets"] = {
            "G2": g2, "holds": bool(g2["decaying"] > max(g2["alpha1"], g2["threats"]))}
        out[f"{fam}: alpha = 1 has the highest G1 of the optimised sets"] = {
            "G1": g1, "holds": bool(g1["alpha1"] > max(g1["decaying"], g1["threats"]))}
    for k, r in rows.items():
        if r.get("must_clear_threats"):
            c = r["threat_clearance"]
            out[f"{k}: no UAV enters a kill radius"] = {"min_margin_m": c["min_margin_m"], "entered": c["entered"],
                                                         "uavs_lost": r["uavs_lost"],
                                                         "holds": bool(c["min_margin_m"] > 0 and r["uavs_lost"] == 0)}
    return out


# ---------------------------------------------------------------------------
# the study


def _planner_options(planner: str, cfg: StudyConfig) -> dict:
    """Options for ``planner``: ``cfg.nlp_options`` for the NLP planner, else the swarm size (if declared)."""
    from trajopt_sat.planning import get_planner

    if planner == cfg.nlp_planner:
        return dict(cfg.nlp_options)
    known = {f.name for f in fields(get_planner(planner).options)}
    opts = {"particles": cfg.particles, "iterations": cfg.iterations}
    return {k: v for k, v in opts.items() if k in known}


def n_restarts(ps: PathSet, cfg: StudyConfig) -> int:
    """Planner runs of a path set (ladders: one)."""
    if ps.kind == "ladder":
        return 1
    return cfg.nlp_restarts if ps.planner == cfg.nlp_planner else cfg.restarts


def build_plan_tasks(sets: Sequence[PathSet], cfg: StudyConfig) -> list[Task]:
    problem_seed = derive_seed(cfg.seed, "planning-targets")
    tasks = []
    for ps in sets:
        if ps.kind == "ladder":
            tasks.append(Task(f"plan/{ps.key}/r0", plan_task, dict(
                planner=ps.planner, options={}, scenario=ps.scenario, objective=ps.objective, threat_weighting=None,
                threat_margin=0.0, threat_cost_opt=0.0, rate=cfg.eval_rate, duration_h=cfg.duration_h,
                n_targets=0, n_guide=0, n_score=0, problem_seed=0, planner_seed=0)))
            continue
        for r in range(n_restarts(ps, cfg)):
            key = f"plan/{ps.key}/r{r}"
            tasks.append(Task(key, plan_task, dict(
                planner=ps.planner, options=_planner_options(ps.planner, cfg), scenario=ps.scenario,
                objective=ps.objective, threat_weighting=ps.threat_weighting, threat_margin=cfg.threat_margin,
                threat_cost_opt=cfg.threat_cost_opt, rate=cfg.opt_rate, duration_h=cfg.duration_h,
                n_targets=cfg.plan_targets, n_guide=cfg.n_guide, n_score=cfg.n_score,
                problem_seed=problem_seed, planner_seed=derive_seed(cfg.seed, key))))
    # optimiser runs first (longest), ladders last
    return sorted(tasks, key=lambda t: t.kwargs["planner"].startswith("ladder"))


def select_plan(ps: PathSet, results: dict[str, dict], cfg: StudyConfig) -> tuple[Plan, dict]:
    """The path set's plan on the evaluation grid: the best restart (planning score), upsampled."""
    runs = [results[f"plan/{ps.key}/r{r}"] for r in range(n_restarts(ps, cfg))]
    best_i = 0
    if ps.kind == "optimised":
        best_i = int(np.argmax([r["planning_score"] for r in runs]))
    chosen = runs[best_i]
    plan = plan_from_dict(chosen["plan"])
    full = study_scenario(ps.scenario, cfg.eval_rate, cfg.duration_h)
    if ps.kind == "optimised" and cfg.upsample > 1:
        coarse = study_scenario(ps.scenario, cfg.opt_rate, cfg.duration_h)
        plan = resample_plan(plan, coarse.vehicles, cfg.upsample)
    if plan.positions.shape[1] != full.n_steps:
        raise AssertionError(f"{ps.key}: the plan has {plan.positions.shape[1]} samples, the evaluation grid "
                             f"{full.n_steps}")
    feas = check_plan(plan, full.vehicles, full.bounds)
    if not feas.ok:
        raise AssertionError(f"{ps.key}: the upsampled plan is not flyable: {feas.summary()}")
    info = {"restart": best_i, "status": chosen["status"], "planning_score": chosen["planning_score"],
            "planning_scores": [r["planning_score"] for r in runs],
            "iterations": chosen["iterations"], "evaluations": chosen["evaluations"]}
    return plan, info


def build_eval_tasks(plans: dict[str, tuple[PathSet, Plan]], cfg: StudyConfig) -> list[Task]:
    crn_seed = derive_seed(cfg.seed, "evaluation-detections")
    tasks = []
    for c in range(cfg.eval_chunks):  # chunk-major: workers reuse a chunk's targets across path sets
        target_seed = derive_seed(cfg.seed, f"evaluation-targets/{c}")
        for key, (ps, plan) in plans.items():
            tasks.append(Task(f"eval/{key}/c{c:03d}", eval_task, dict(
                plan=plan_to_dict(plan), scenario=ps.scenario, rate=cfg.eval_rate, duration_h=cfg.duration_h,
                chunk=c, runs=cfg.runs_per_chunk, targets_per_run=cfg.targets_per_run, target_seed=target_seed,
                crn_seed=crn_seed)))
    return tasks


def _progress(stage: str):
    def cb(done: int, total: int, key: str, wall: float) -> None:
        print(f"[{stage}] {done}/{total} {key} ({wall:.1f} s)", file=sys.stderr, flush=True)
    return cb


def format_table(rows: dict[str, dict]) -> str:
    """Markdown table: ours (mean +- SE) beside the seed's Table 3.4."""
    head = ("| path set | G1 | G2 | G_s | dets | obs | obs/target | UAVs lost | seed G1 (1e12) | seed G2 (1e11) "
            "| seed dets | seed obs | seed obs/target |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]

    def pm(r, k, fmt):
        se = r.get(f"{k}_se")
        return f"{r[k]:{fmt}} ± {se:{fmt}}" if se == se and se is not None else f"{r[k]:{fmt}}"

    for key, r in rows.items():
        s = SEED_TABLE_3_4.get(r["seed_row"] or "", None)
        gs = pm(r, "G_s", ".3e") if r["scenario"] == "ch3-threats" else ""
        seed_cells = (f"{s['G1'] / 1e12:.1f} | {s['G2'] / 1e11:.1f} | {s['detections']:.0f} | "
                      f"{s['observations']:.0f} | {s['obs_per_target']:.1f}") if s else " |  |  |  | "
        lines.append(f"| {key} | {pm(r, 'G1', '.3e')} | {pm(r, 'G2', '.3e')} | {gs} | {pm(r, 'detections', '.1f')} | "
                     f"{pm(r, 'observations', '.1f')} | {pm(r, 'obs_per_target', '.2f')} | {r['uavs_lost']} | "
                     f"{seed_cells} |")
    return "\n".join(lines)


def run_study(cfg: StudyConfig, out: Path, executor: Executor, *, quick: bool, figures: bool = True,
              nlp: bool = True, on_code_change: str = "error") -> dict:
    """Run (or resume) the study into ``out``; returns the results dict also written to ``out/results.json``."""
    from trajopt_sat.planning import available_planners

    t_start = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out)
    available = available_planners()
    sets, missing = [], []
    for ps in path_sets(cfg.nlp_planner):
        if ps.planner == cfg.nlp_planner and not nlp:
            missing.append({"path_set": ps.key, "planner": ps.planner, "reason": "skipped (--no-nlp)"})
        elif ps.planner in available or ps.kind == "ladder":
            sets.append(ps)
        else:
            missing.append({"path_set": ps.key, "planner": ps.planner,
                            "reason": f"planner {ps.planner!r} is not registered (available: {available})"})
    for m in missing:
        print(f"note: {m['path_set']} skipped: {m['reason']}", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    plan_results = run_tasks(build_plan_tasks(sets, cfg), store, executor, progress=_progress("plan"),
                             on_code_change=on_code_change)
    t_plan = time.perf_counter() - t0
    plans: dict[str, tuple[PathSet, Plan]] = {}
    plan_info: dict[str, dict] = {}
    plan_dir = out / "plans"
    plan_dir.mkdir(exist_ok=True)
    for ps in sets:
        plan, info = select_plan(ps, plan_results, cfg)
        plans[ps.key] = (ps, plan)
        plan_info[ps.key] = info
        save_plan(plan, plan_dir / f"{ps.key}.json")

    t0 = time.perf_counter()
    ev = run_tasks(build_eval_tasks(plans, cfg), store, executor, progress=_progress("eval"),
                   on_code_change=on_code_change)
    t_eval = time.perf_counter() - t0

    threats_sc = study_scenario("ch3-threats", cfg.eval_rate, cfg.duration_h)
    rows: dict[str, dict] = {}
    for key, (ps, plan) in plans.items():
        agg = aggregate([ev[f"eval/{key}/c{c:03d}"] for c in range(cfg.eval_chunks)])
        row = {"key": key, "label": ps.label, "figure": ps.figure, "kind": ps.kind, "planner": ps.planner,
               "scenario": ps.scenario, "objective": ps.objective if ps.kind == "optimised" else None,
               "threat_weighting": ps.threat_weighting, "seed_row": ps.seed_row,
               "must_clear_threats": ps.must_clear_threats}
        row.update(agg)
        if ps.scenario != "ch3-threats":
            row["G_s"], row["G_s_se"] = None, None
        row["threat_clearance"] = threat_clearance(plan, threats_sc)
        row["planning"] = plan_info[key]
        if ps.seed_row:
            row["seed"] = dict(SEED_TABLE_3_4[ps.seed_row])
        rows[key] = row

    # ratios to the informed ladder, ours and the seed's
    ratios = {}
    if "ladder-prior" in rows:
        base = rows["ladder-prior"]
        for key, r in rows.items():
            ratios[key] = {c: r[c] / base[c] if base[c] else None for c in TABLE_COLUMNS}
            if r["seed_row"]:
                sb = SEED_TABLE_3_4["ladder_prior"]
                ratios[key].update({f"seed_{c}": SEED_TABLE_3_4[r["seed_row"]][c] / sb[c] for c in TABLE_COLUMNS})
    orderings = {}
    for fam in ("mpso", cfg.nlp_planner):
        mapping = {"opt_alpha1": f"{fam}-alpha1", "opt_decaying": f"{fam}-decaying", "opt_threats": f"{fam}-threats",
                   "ladder_prior": "ladder-prior", "ladder_noprior": "ladder-noprior"}
        if all(v in rows for v in mapping.values()):
            orderings[fam] = compare_orderings(rows, mapping)
    checks = must_show(rows, cfg.nlp_planner)

    results = json_clean({
        "study": "ch3_table34",
        "quick": quick,
        "config": asdict(cfg),
        "units": "G in 1/m^2 + s^2/m^2 (SI, this toolkit's sigma_v model); the seed's G is in its own units: "
                 "compare ratios and orderings",
        "planners_available": available,
        "missing_path_sets": missing,
        "columns": ["G1", "G2", "G_s", "detections", "observations", "obs_per_target", "uavs_lost"],
        "rows": list(rows.values()),
        "seed_table_3_4": {k: dict(label=SEED_LABELS[k], **v) for k, v in SEED_TABLE_3_4.items()},
        "ratios_to_ladder_prior": ratios,
        "orderings": orderings,
        "checks": checks,
    })
    (out / "results.json").write_text(json.dumps(results, indent=1, allow_nan=True) + "\n")
    (out / "table.md").write_text(format_table(rows) + "\n")
    if figures:
        from .figures import write_figures

        write_figures(out, {k: plan for k, (_, plan) in plans.items()}, {k: ps for k, (ps, _) in plans.items()},
                      cfg)
    timings = {"executor": executor.describe(), "total_s": time.perf_counter() - t_start, "plan_stage_s": t_plan,
               "eval_stage_s": t_eval, "tasks": store.wall_times()}
    (out / "timings.json").write_text(json.dumps(timings, indent=1) + "\n")
    return results


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m studies.ch3_table34", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="small budget (CI): few particles, small evaluation")
    p.add_argument("--out", type=output_folder, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--scheduler", default=None, help="dask.distributed scheduler address, e.g. tcp://HOST:8786")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per CPU)")
    p.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    p.add_argument("--particles", type=int, default=None, help="override the swarm size")
    p.add_argument("--iterations", type=int, default=None, help="override the optimiser iterations")
    p.add_argument("--restarts", type=int, default=None, help="override the optimiser runs per path set")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--no-nlp", action="store_true", help="skip the NLP-refined path sets")
    p.add_argument("--recompute", action="store_true", help="recompute stored results that other code computed (default: refuse to mix them)")
    return p.parse_args(argv)


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    cfg = QUICK if args.quick else FULL
    changes = {"seed": args.seed}
    for name in ("particles", "iterations", "restarts"):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    return replace(cfg, **changes)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study; exit status 1 when a threat-aware plan enters a kill radius."""
    args = parse_args(argv)
    cfg = config_from_args(args)
    t0 = time.perf_counter()
    try:
        with make_executor(args.scheduler, args.workers) as ex:
            results = run_study(cfg, args.out, ex, quick=args.quick, figures=not args.no_figures, nlp=not args.no_nlp,
                                on_code_change="recompute" if args.recompute else "error")
    except StaleResultsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = {r["key"]: r for r in results["rows"]}
    print(format_table(rows))
    for name, c in results["checks"].items():
        extra = f" (ratio {c['ratio']:.3f}, threshold {c['threshold']:.3f}, best {c['best']})" if "ratio" in c else ""
        print(f"{'PASS' if c['holds'] else 'FAIL'}  {name}{extra}")
    for m in results["missing_path_sets"]:
        print(f"not run: {m['path_set']}: {m['reason']}")
    print(f"wrote {args.out / 'results.json'} ({time.perf_counter() - t0:.1f} s)")
    bad = [n for n, c in results["checks"].items() if "kill radius" in n and not c["holds"]]
    if bad:
        print("threat-aware plan entered a kill radius: " + ", ".join(bad), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
