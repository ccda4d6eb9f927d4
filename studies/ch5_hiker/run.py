"""The lost hiker (Sections 5.4-5.5): PSO, the modified PSO and trail following.

Scenario: the built-in ``park`` (60 x 60 miles; hiker on a trail 85 %, in
the forest 11 %, at another campsite 4 %; two helicopters at 50 mph for
2 hours; certain detection within 2 miles). Objective: the cumulative
detection probability (CDP).

Per seed (``--seed S --seeds N`` runs seeds S .. S+N-1):

* a :class:`trajopt_sat.planning.PlanningProblem` on the 120 samples/h grid with the
  seed's scheme of guide and score sets (``n_sets`` of each,
  ``targets_per_set`` hikers, one of each drawn per iteration);
* ONE initial swarm (:func:`solvers.pso.initial_swarm`) given to both
  variants, ``pso`` and ``mpso``, with ``particles`` particles and
  ``iterations`` iterations; ``mpso`` is also run for 3 iterations from the
  same swarm and seed (its first iterations are bit-identical to the long
  run's), for the seed's claim that the modified PSO after 3 iterations
  beats the plain PSO after 25;
* the ``trail`` planner (:mod:`solvers.trail`, the hand-made path of
  Figure 5.4).

Every plan is upsampled exactly to the scenario's 360 samples/h and scored
by the evaluator on an evaluation sample of ``eval_hikers`` hikers (split
into 10 runs for a standard error) drawn from its own seed, never used for
guidance or scoring during the optimisation. The CDP-vs-iteration history
(Figure 5.5) is the planners' history: the best particle's CDP on all score
sets after each iteration.

Outputs in ``--out DIR``: ``results.json``, one plan file per (seed,
variant) (``plan_seed{S}_{variant}.json``, the plan format of
:meth:`trajopt_sat.paths.Plan.save`), ``runs/seed{S}_{variant}.json``
(the finished runs: re-running with the same DIR and configuration skips
them) and the figures ``fig5_1_map.png`` .. ``fig5_5_cdp_vs_iteration.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder
from trajopt_sat.planning import PlanningProblem, get_planner
from solvers.pso import initial_swarm
from trajopt_sat.evaluation import CDP_OBJECTIVE, evaluate
from trajopt_sat.scenario import Scenario, builtin_scenario
from trajopt_sat.paths import resample_plan
from trajopt_sat.planfile import read_plan
from trajopt_sat.planfile import save_plan

#: CDP reported by the seed (Sections 5.4-5.5, Figure 5.5).
SEED_REPORTED: dict[str, float] = {
    "modified_pso": 0.670,
    "pso": 0.585,
    "handmade": 0.847,
    "modified_pso_after_3": 0.59,
}

VARIANTS = ("modified_pso", "pso", "handmade", "modified_pso_3")


@dataclass(frozen=True)
class HikerConfig:
    """Study settings (the seed's unless marked).

    particles, iterations : the seed's 200 and 25. planning_rate : samples/h
    of the optimisation grid (as in Section 3.6.7, the seed optimises on a
    coarser grid); eval_rate : samples/h of the evaluation (the scenario's).
    n_sets : guide sets and score sets (each); targets_per_set : hikers per
    set; eval_hikers : size of the evaluation sample (>= 10,000 in the full
    study); waypoint_every : steps between PSO waypoints; short_iterations :
    the early iteration compared with the plain PSO's last; turn_sigma : the
    range of the initial swarm's per-waypoint heading-change standard
    deviation, rad (:func:`solvers.pso.initial_swarm`; ours: smoother than
    the library's default (0.15, 1.0), which raises both variants, the plain
    PSO from 45.3 % to 48.9 % on the score sets over 5 seeds);
    max_velocity : the option of both variants (None: each planner's default,
    2 waypoint spacings for ``pso``, 1 for ``mpso``).
    """

    particles: int = 200
    iterations: int = 25
    planning_rate: float = 120.0
    eval_rate: float = 360.0
    n_sets: int = 3
    targets_per_set: int = 500
    eval_hikers: int = 10_000
    eval_runs: int = 10
    waypoint_every: int = 6
    short_iterations: int = 3
    turn_sigma: tuple[float, float] = (0.0, 0.2)
    max_velocity: float | None = None

    @classmethod
    def quick(cls) -> "HikerConfig":
        """A small configuration for CI (seconds, not minutes)."""
        return cls(particles=16, iterations=4, n_sets=2, targets_per_set=150, eval_hikers=2_000, eval_runs=4,
                   short_iterations=2)


def _scenarios(cfg: HikerConfig) -> tuple[Scenario, Scenario]:
    park = builtin_scenario("park")
    return park.with_rate(cfg.planning_rate), park.with_rate(cfg.eval_rate)


def evaluation_sample(cfg: HikerConfig, scenario: Scenario, base_seed: int):
    """The evaluation hikers: their own seed stream, never used while planning."""
    ss = np.random.SeedSequence([int(base_seed), 0xE7A1])
    return scenario.sample_targets(cfg.eval_hikers, np.random.default_rng(ss), id_offset=10_000_000)


def _problem(cfg: HikerConfig, scenario: Scenario, seed: int) -> PlanningProblem:
    return PlanningProblem.sample(scenario, n_targets=cfg.targets_per_set, n_guide=cfg.n_sets, n_score=cfg.n_sets,
                                  objective=CDP_OBJECTIVE, seed=int(seed))


def _run_one(cfg: HikerConfig, seed: int, variant: str, plan_sc: Scenario, eval_sc: Scenario, eval_set,
             out: Path) -> dict:
    problem = _problem(cfg, plan_sc, seed)
    ss = np.random.SeedSequence([int(seed), 0x5EED])
    init_ss, rng_ss = ss.spawn(2)
    t0 = time.perf_counter()
    if variant == "handmade":
        res = get_planner("trail").plan(problem, rng=np.random.default_rng(rng_ss))
    else:
        swarm = initial_swarm(problem, cfg.particles, np.random.default_rng(init_ss), waypoint_every=cfg.waypoint_every,
                              turn_sigma=tuple(cfg.turn_sigma))
        name = "pso" if variant == "pso" else "mpso"
        iters = cfg.short_iterations if variant == "modified_pso_3" else cfg.iterations
        extra = {} if cfg.max_velocity is None else {"max_velocity": float(cfg.max_velocity)}
        planner = get_planner(name, particles=cfg.particles, iterations=iters, waypoint_every=cfg.waypoint_every, **extra)
        res = planner.plan(problem, rng=np.random.default_rng(rng_ss), initial=swarm)
    wall = time.perf_counter() - t0
    factor = round(cfg.eval_rate / cfg.planning_rate)
    plan = resample_plan(res.plan, eval_sc.vehicles, factor) if factor > 1 else res.plan
    ev = evaluate(plan, eval_sc, eval_set, objective=CDP_OBJECTIVE, runs=cfg.eval_runs)
    fname = f"plan_seed{seed}_{variant}.json"
    save_plan(plan, out / fname, length_unit="mi")
    return {"seed": int(seed), "variant": variant, "cdp": ev.cdp, "cdp_se": ev.se["cdp"],
            "planning_score": res.score, "history": list(res.history), "status": res.status.value,
            "wall_time": wall, "evaluations": res.stats.evaluations, "plan_file": fname,
            "config": asdict(cfg)}


def _summary(values: dict[int, float]) -> dict:
    v = np.array(list(values.values()), dtype=float)
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
            "min": float(v.min()), "max": float(v.max()), "per_seed": {str(k): float(x) for k, x in values.items()}}


def hiker_task(cfg: dict, seed: int, variant: str, base_seed: int, out_dir: str) -> dict:
    """One (seed, variant) run as an executor task: plan, upsample, evaluate, save the plan file.

    Module-level and deterministic in its arguments, so it runs the same in a
    local process, inline or on a Dask worker.
    """
    c = HikerConfig(**cfg)
    plan_sc, eval_sc = _scenarios(c)
    eval_set = evaluation_sample(c, eval_sc, base_seed)
    rec = _run_one(c, int(seed), variant, plan_sc, eval_sc, eval_set, Path(out_dir))
    rec["eval_seed"] = int(base_seed)
    return rec


def run_study(cfg: HikerConfig, out: Path, seeds: Sequence[int], *, base_seed: int | None = None,
              figures: bool = True, log=print, executor=None, on_code_change: str = "error") -> dict:
    """Run (or resume) the study in ``out`` and write ``results.json``; returns the results.

    Every (seed, variant) run is one :class:`trajopt_sat.executor.Task`; its
    result is written to ``out/runs/`` as it completes (a rerun with the same
    folder and configuration skips it). ``executor`` defaults to
    :class:`~trajopt_sat.executor.LocalExecutor` (one process per CPU).
    """
    from trajopt_sat.executor import LocalExecutor, RunStore, Task, run_tasks

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    base = int(seeds[0]) if base_seed is None else int(base_seed)
    _, eval_sc = _scenarios(cfg)
    tasks = [Task(key=f"seed{seed}_{variant}", fn=hiker_task,
                  kwargs={"cfg": asdict(cfg), "seed": int(seed), "variant": variant, "base_seed": base,
                          "out_dir": str(out)})
             for seed in seeds for variant in VARIANTS]

    def progress(done: int, total: int, key: str, wall: float) -> None:
        log(f"[{done}/{total}] {key} ({wall:.1f} s)")

    ex = executor if executor is not None else LocalExecutor()
    try:
        res = run_tasks(tasks, RunStore(out), ex, progress=progress, on_code_change=on_code_change)
    finally:
        if executor is None:
            ex.close()
    records: dict[str, dict[int, dict]] = {v: {} for v in VARIANTS}
    for seed in seeds:
        for variant in VARIANTS:
            rec = res[f"seed{seed}_{variant}"]
            records[variant][int(seed)] = rec
            log(f"seed {seed} {variant}: CDP {100 * rec['cdp']:.1f} % (evaluation), "
                f"{100 * rec['planning_score']:.1f} % (score sets)")
    cdp = {v: _summary({s: r["cdp"] for s, r in records[v].items()}) for v in VARIANTS}
    for v in VARIANTS:
        cdp[v]["se_eval"] = {str(s): r["cdp_se"] for s, r in records[v].items()}
    history = {}
    for v in ("modified_pso", "pso"):
        per = {str(s): r["history"] for s, r in records[v].items()}
        arr = np.array(list(per.values()))
        history[v] = {"per_seed": per, "mean": arr.mean(axis=0).tolist(), "min": arr.min(axis=0).tolist(),
                      "max": arr.max(axis=0).tolist()}
    k = cfg.short_iterations
    beats = {str(s): records["modified_pso"][s]["cdp"] > records["pso"][s]["cdp"] for s in seeds}
    early = {str(s): records["modified_pso_3"][s]["cdp"] >= records["pso"][s]["cdp"] for s in seeds}
    early_hist = {str(s): records["modified_pso"][s]["history"][k] >= records["pso"][s]["history"][-1] for s in seeds}
    results = {
        "study": "ch5_hiker",
        "config": asdict(cfg),
        "seeds": [int(s) for s in seeds],
        "evaluation_sample": {"hikers": cfg.eval_hikers, "seed": [base, 0xE7A1], "samples_per_hour": cfg.eval_rate},
        "cdp": {"modified_pso": cdp["modified_pso"], "pso": cdp["pso"], "handmade": cdp["handmade"],
                f"modified_pso_after_{k}": cdp["modified_pso_3"]},
        "seed_reported": dict(SEED_REPORTED),
        "history": history,
        "claims": {
            "modified_pso_beats_pso": {"per_seed": beats, "all_seeds": all(beats.values()),
                                       "mean": cdp["modified_pso"]["mean"] > cdp["pso"]["mean"]},
            f"modified_pso_after_{k}_at_least_pso_after_{cfg.iterations}": {
                "per_seed_evaluation": early, "all_seeds_evaluation": all(early.values()),
                "mean_evaluation": cdp["modified_pso_3"]["mean"] >= cdp["pso"]["mean"],
                "per_seed_history": early_hist, "all_seeds_history": all(early_hist.values()),
                "mean_history": history["modified_pso"]["mean"][k] >= history["pso"]["mean"][-1]},
        },
        "plans": {v: {str(s): r["plan_file"] for s, r in records[v].items()} for v in VARIANTS},
        "wall_time": {v: {str(s): r["wall_time"] for s, r in records[v].items()} for v in VARIANTS},
    }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    if figures:
        make_figures(results, out, eval_sc)
    return results


def make_figures(results: dict, out: Path, scenario: Scenario) -> list[Path]:
    """Figures 5.1-5.5 from the results and plan files in ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import plot_world, save_figure

    world = scenario.world
    files = []
    fig, ax = plt.subplots(figsize=(6, 6))
    plot_world(world, ax, title="Figure 5.1: the park (trails, forest, campsites, water)")
    files.append(save_figure(fig, out / "fig5_1_map.png", dpi=110, tight_bbox=True))
    seed0 = str(results["seeds"][0])
    titles = {"modified_pso": "Figure 5.2: modified PSO", "pso": "Figure 5.3: PSO", "handmade": "Figure 5.4: trail following"}
    for num, v in zip((2, 3, 4), ("modified_pso", "pso", "handmade")):
        plan = read_plan(out / results["plans"][v][seed0])
        cdp = results["cdp"][v]["per_seed"][seed0]
        fig, ax = plt.subplots(figsize=(6, 6))
        plot_world(world, ax, paths=[p.positions for p in plan.paths],
                   title=f"{titles[v]} (seed {seed0}): CDP {100 * cdp:.1f} %")
        files.append(save_figure(fig, out / f"fig5_{num}_{v}.png", dpi=110, tight_bbox=True))
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for v, col, lab in (("modified_pso", "tab:blue", "modified PSO"), ("pso", "tab:orange", "PSO")):
        h = results["history"][v]
        it = np.arange(len(h["mean"]))
        ax.plot(it, 100 * np.array(h["mean"]), color=col, lw=2, label=f"{lab} (mean of {len(h['per_seed'])} seeds)")
        ax.fill_between(it, 100 * np.array(h["min"]), 100 * np.array(h["max"]), color=col, alpha=0.2,
                        label=f"{lab} (min-max over seeds)")
    ax.axhline(100 * results["cdp"]["handmade"]["mean"], color="k", ls="--", lw=1,
               label="trail following (evaluation sample)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("hikers detected (%), score sets")
    ax.set_title("Figure 5.5: CDP of the best particle vs iteration")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    files.append(save_figure(fig, out / "fig5_5_cdp_vs_iteration.png", dpi=110, tight_bbox=True))
    return files


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``[--quick] [--out DIR] [--seed S] [--seeds N] [--no-figures]``."""
    ap = argparse.ArgumentParser(prog="python -m studies.ch5_hiker", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a small configuration (CI)")
    ap.add_argument("--out", type=output_folder, default="results/ch5_hiker", help="output directory")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--seeds", type=int, default=5, help="number of seeds")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT (default: local processes)")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per CPU)")
    ap.add_argument("--turn-sigma", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                    help="initial swarm: range of the heading-change std per waypoint, rad (default 0 0.2)")
    ap.add_argument("--max-velocity", type=float, default=None,
                    help="max_velocity option of both variants, waypoint spacings (default: each planner's own)")
    ap.add_argument("--recompute", action="store_true", help="recompute stored results that other code computed (default: refuse to mix them)")
    a = ap.parse_args(argv)
    if a.seeds < 1:
        ap.error("--seeds must be at least 1")
    from dataclasses import replace

    from trajopt_sat.executor import make_executor

    cfg = HikerConfig.quick() if a.quick else HikerConfig()
    if a.turn_sigma is not None:
        lo, hi = a.turn_sigma
        if not (0 <= lo <= hi):
            ap.error(f"--turn-sigma needs 0 <= LO <= HI, got {lo} {hi}")
        cfg = replace(cfg, turn_sigma=(lo, hi))
    if a.max_velocity is not None:
        if not a.max_velocity > 0:
            ap.error(f"--max-velocity must be positive, got {a.max_velocity}")
        cfg = replace(cfg, max_velocity=a.max_velocity)
    seeds = list(range(a.seed, a.seed + a.seeds))
    from trajopt_sat.executor import StaleResultsError

    try:
        with make_executor(a.scheduler, a.workers) as ex:
            res = run_study(cfg, Path(a.out), seeds, figures=not a.no_figures, executor=ex,
                            on_code_change="recompute" if a.recompute else "error")
    except StaleResultsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    k = cfg.short_iterations
    for v, lab in (("modified_pso", "modified PSO"), ("pso", "PSO"), ("handmade", "trail following"),
                   (f"modified_pso_after_{k}", f"modified PSO after {k} iterations")):
        c = res["cdp"][v]
        rep = res["seed_reported"].get(v if v != f"modified_pso_after_{k}" else "modified_pso_after_3")
        print(f"{lab:34s} CDP {100 * c['mean']:5.1f} % (min {100 * c['min']:.1f}, max {100 * c['max']:.1f})"
              + (f"   seed: {100 * rep:.1f} %" if rep is not None else ""))
    print(f"wrote {Path(a.out) / 'results.json'}")
    return 0
