"""Gain of the NLP refiner (and of ``mpso-nlp``) over a good plan, on fresh targets.

Rows: (scenario, configuration, seed). Every row plans at 120 samples/h on
the seed's scheme (three 500-target score sets; guide targets as the
configuration says), upsamples the plan exactly to 360 samples/h and scores
it with :func:`trajopt_sat.evaluation.evaluate` (10 runs) on fresh targets
(10,000 hikers on the park, 20,000 targets on Chapter 3) drawn from their own
seed stream and never used in planning, *paired* with the starting plan on
the same targets: the park's ``trail`` plan (``rng=seed``), Chapter 3's
informed ladder.

Configurations (``CONFIGS``):

* ``nlp-refine`` -- the planner with its defaults on the seed's scheme (its
  guide targets: the three 500-target guide sets);
* ``refine-gN`` -- ``nlp-refine`` from the starting plan with one guide set
  of N targets (sampled separately from the score sets), all of them used
  (``max_guide_targets=N``): the guide-set size against fresh-target gain;
* ``refine-prior`` -- the park only: the prior's cell masses as guide
  targets (``guide="prior"``);
* ``refine+polish`` -- the default refinement followed by the
  evaluator-level polish (1,000 evaluations on 10,000 fresh polish targets);
* ``mpso-nlp`` -- the planner with its defaults (its own guide sets: the
  seed's three 500-target sets).

Outputs in ``--out DIR``: ``runs/<key>.json`` as each finishes
(:class:`trajopt_sat.executor.RunStore`: a rerun skips them and refuses rows
that other code computed unless ``--recompute``), ``results.json``, ``table.txt`` (with ``final<best``: the refinement
rounds whose last iterate was not the best one the evaluator confirmed, of
all rounds).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder

CONFIGS: dict[str, dict] = {
    "nlp-refine": {"kind": "refine", "guide": "problem"},
    "refine-g500": {"kind": "refine", "guide": 500},
    "refine-g1500": {"kind": "refine", "guide": 1500},
    "refine-g3000": {"kind": "refine", "guide": 3000},
    "refine-g6000": {"kind": "refine", "guide": 6000},
    "refine-prior": {"kind": "refine", "guide": "prior"},
    "refine+polish": {"kind": "refine", "guide": 1500, "polish": 1000},
    "mpso-nlp": {"kind": "mpso-nlp"},
}
SCENARIOS = ("park", "ch3")


def _key(scenario: str, label: str, seed: int) -> str:
    return f"{scenario}__{label.replace('+', 'p')}__s{seed}"


def run_row(scenario: str, label: str, seed: int, *, max_iter: int = 100, n_fresh: int | None = None,
            quick: bool = False) -> dict:
    """One row: plan with configuration ``label`` and score it against the starting plan on fresh targets."""
    from trajopt_sat.planning import PlanningProblem, get_planner
    from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE, evaluate
    from trajopt_sat.scenario import builtin_scenario
    from trajopt_sat.paths import resample_plan

    cfg = CONFIGS[label]
    park = scenario == "park"
    obj = CDP_OBJECTIVE if park else G1_OBJECTIVE
    sc = builtin_scenario(scenario).with_rate(120)
    fine = builtin_scenario(scenario).with_rate(360)
    n_score = 100 if quick else 500
    base = PlanningProblem.sample(sc, n_targets=n_score, objective=obj, seed=seed)
    start_name = "trail" if park else "ladder"
    start = get_planner(start_name).plan(base, rng=seed).plan
    t0 = time.perf_counter()
    extra: dict = {}
    if cfg["kind"] == "mpso-nlp":
        opts = {"particles": 4, "iterations": 1, "max_iter": 5, "polish_evaluations": 64} if quick else {}
        res = get_planner("mpso-nlp", **opts).plan(base, rng=seed)
        plan, score = res.plan, res.score
        extra = {k: v for k, v in res.stats.extra.items() if isinstance(v, (int, float, str, bool))}
    else:
        g = cfg["guide"]
        if g == "problem":
            pr, opts = base, {}
        elif g == "prior":
            pr, opts = base, {"guide": "prior"}
        else:
            n = min(int(g), 200) if quick else int(g)
            guide = sc.sample_targets(n, np.random.default_rng([seed, 77]), id_offset=20_000_000)
            pr = PlanningProblem(sc, (guide,), base.score_sets, obj, seed)
            opts = {"max_guide_targets": n}
        opts["max_iter"] = 5 if quick else max_iter
        if cfg.get("polish"):
            opts.update(polish_evaluations=64 if quick else int(cfg["polish"]), polish_targets=10_000)
        res = get_planner("nlp-refine", **opts).plan(pr, rng=seed, warm_start=start)
        plan, score = res.plan, res.score
        extra = {k: v for k, v in res.stats.extra.items() if isinstance(v, (int, float, str, bool))}
    wall = time.perf_counter() - t0
    nf = n_fresh or ((1000 if quick else 10_000) if park else (2000 if quick else 20_000))
    fresh = fine.sample_targets(nf, np.random.default_rng(10_000 + seed), id_offset=50_000_000)
    e0 = evaluate(resample_plan(start, sc.vehicles, 3), fine, fresh, objective=obj, seed=seed, runs=10)
    e1 = evaluate(resample_plan(plan, sc.vehicles, 3), fine, fresh, objective=obj, seed=seed, runs=10)
    d = e1.per_run["detections"] / e1.per_run["n"] - e0.per_run["detections"] / e0.per_run["n"] if park else \
        e1.per_run["G1"] / e0.per_run["G1"]
    return {"key": _key(scenario, label, seed), "scenario": scenario, "config": label, "seed": seed,
            "start": start_name, "start_score": base.score_plan(start), "planner_score": score,
            "fresh_start": e0.score, "fresh": e1.score, "fresh_gain": e1.score - e0.score,
            "fresh_ratio": e1.score / e0.score if e0.score else float("nan"),
            "paired_se": float(np.std(d, ddof=1) / np.sqrt(d.size)), "wall_time": wall, "extra": extra}


def _table(rows: list[dict]) -> str:
    out = [f"{'scenario':8} {'config':14} {'n':>2} {'fresh start':>12} {'fresh':>12} {'gain (pts or x)':>16} "
           f"{'min':>7} {'wall s':>7} {'final<best':>10}", "-" * 97]
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["config"]), []).append(r)
    for (s, c), rs in sorted(groups.items()):
        f0 = np.mean([r["fresh_start"] for r in rs])
        f1 = np.mean([r["fresh"] for r in rs])
        if s == "park":
            g = [100 * r["fresh_gain"] for r in rs]
            gs, mn = f"{np.mean(g):+.2f} pts", f"{min(g):+.2f}"
        else:
            g = [r["fresh_ratio"] for r in rs]
            gs, mn = f"x{np.mean(g):.3f}", f"x{min(g):.3f}"
        nb = sum(r["extra"].get("final_not_best", 0) for r in rs)
        nr = sum(r["extra"].get("refine_rounds", 0) for r in rs)
        out.append(f"{s:8} {c:14} {len(rs):>2} {f0:>12.5g} {f1:>12.5g} {gs:>16} {mn:>7} "
                   f"{np.mean([r['wall_time'] for r in rs]):>7.1f} {f'{nb}/{nr}':>10}")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.refine_fresh", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny budgets, one seed, the park only")
    ap.add_argument("--out", type=output_folder, default="results/refine_fresh", help="output directory (resumable)")
    ap.add_argument("--seeds", type=int, default=3, help="planning seeds 0..N-1")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    ap.add_argument("--only", nargs="+", default=None, choices=sorted(CONFIGS), help="configurations to run")
    ap.add_argument("--recompute", action="store_true",
                    help="recompute stored rows that other code computed (default: refuse to mix them)")
    a = ap.parse_args(argv)
    if a.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {a.seeds}")
    from trajopt_sat.executor import Task

    from studies.rows import run_rows

    scen = ("park",) if a.quick else tuple(a.scenarios)
    seeds = range(1 if a.quick else a.seeds)
    labels = a.only or (["refine-g500", "mpso-nlp"] if a.quick else list(CONFIGS))
    tasks = [Task(_key(s, label, seed), run_row, {"scenario": s, "label": label, "seed": seed, "quick": a.quick})
             for s in scen for label in labels if not (label == "refine-prior" and s != "park") for seed in seeds]

    def line(row: dict) -> str:
        g = f"{100 * row['fresh_gain']:+.2f} pts" if row["scenario"] == "park" else f"x{row['fresh_ratio']:.3f}"
        return f"fresh {row['fresh_start']:.5g} -> {row['fresh']:.5g} ({g}) {row['wall_time']:.1f} s"

    return run_rows(tasks, Path(a.out), line=line, table=_table, recompute=a.recompute)
