"""Gain of the evaluator-level polish on targets never used in planning.

    python -m studies.polish_fresh park [--seeds 0 1 2] [--n-targets 5000] [--max-evaluations 1200]
    python -m studies.polish_fresh ch3 [--seeds 0] [--fresh 10000]

``park``: the trail plan (``get_planner("trail")`` with ``rng=seed``) on the
park at 120 samples/h, polished with :func:`solvers.polish.polish` (``rng=seed``);
both plans are upsampled exactly to 360 samples/h and scored with
:func:`trajopt_sat.evaluation.evaluate` (CDP, ``seed``, 10 runs) on fresh
hikers drawn with ``np.random.default_rng(10_000 + seed)`` and id offset
50,000,000. ``ch3``: the same from the informed ladder on the Chapter 3
scenario with the G1 objective. Prints one line per seed; wall times include
only the polish (they depend on the machine and its load).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def run(scenario: str, seeds, n_targets: int, max_evaluations: int, fresh: int) -> list[dict]:
    from trajopt_sat.planning import PlanningProblem, get_planner
    from solvers.polish import polish
    from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE, evaluate
    from trajopt_sat.scenario import builtin_scenario
    from trajopt_sat.paths import resample_plan

    park = scenario == "park"
    objective = CDP_OBJECTIVE if park else G1_OBJECTIVE
    start = "trail" if park else "ladder"
    sc = builtin_scenario(scenario).with_rate(120)
    fine = builtin_scenario(scenario).with_rate(360)
    rows = []
    for s in seeds:
        pb = PlanningProblem.sample(sc, n_targets=500, objective=objective, seed=s)
        warm = get_planner(start).plan(pb, rng=s).plan
        t = time.perf_counter()
        r = polish(pb, warm, rng=s, n_targets=n_targets, max_evaluations=max_evaluations)
        wall = time.perf_counter() - t
        tg = fine.sample_targets(fresh, np.random.default_rng(10_000 + s), id_offset=50_000_000)
        e0 = evaluate(resample_plan(warm, sc.vehicles, 3), fine, tg, objective=objective, seed=s, runs=10)
        e1 = evaluate(resample_plan(r.plan, sc.vehicles, 3), fine, tg, objective=objective, seed=s, runs=10)
        key = "cdp" if park else "G1"
        d = e1.per_run[key if key != "cdp" else "detections"] - e0.per_run[key if key != "cdp" else "detections"]
        if park:
            d = d / e0.per_run["n"]
        row = dict(seed=s, start=start, polish_before=r.initial_score, polish_after=r.score,
                   evaluations=r.evaluations, accepted=r.accepted, rounds=r.rounds, status=r.status.value,
                   wall_s=wall, fresh_before=getattr(e0, key), fresh_after=getattr(e1, key),
                   gain=float(d.mean()), gain_se=float(d.std(ddof=1) / np.sqrt(d.size)))
        rows.append(row)
        if park:
            print(f"seed {s}: polish sample CDP {100 * r.initial_score:.2f} -> {100 * r.score:.2f} % "
                  f"({r.evaluations} evals, {r.accepted} accepted, {r.status.value}) {wall:.1f} s | fresh "
                  f"{100 * row['fresh_before']:.2f} -> {100 * row['fresh_after']:.2f} %, gain "
                  f"{100 * row['gain']:+.2f} +- {100 * row['gain_se']:.2f} points", flush=True)
        else:
            print(f"seed {s}: polish sample G1 {r.initial_score:.4g} -> {r.score:.4g} ({r.evaluations} evals, "
                  f"{r.accepted} accepted, {r.status.value}) {wall:.1f} s | fresh G1 per run "
                  f"{row['fresh_before']:.4g} -> {row['fresh_after']:.4g} "
                  f"({100 * row['gain'] / row['fresh_before']:+.1f} % +- "
                  f"{100 * row['gain_se'] / row['fresh_before']:.1f} %)", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.polish_fresh", description=__doc__.splitlines()[0])
    ap.add_argument("scenario", choices=("park", "ch3"))
    ap.add_argument("--seeds", type=int, nargs="+", default=None)
    ap.add_argument("--n-targets", type=int, default=5000, help="polish sample size")
    ap.add_argument("--max-evaluations", type=int, default=1200)
    ap.add_argument("--fresh", type=int, default=10000, help="fresh targets for the final score")
    a = ap.parse_args(argv)
    seeds = a.seeds if a.seeds is not None else ([0, 1, 2] if a.scenario == "park" else [0])
    run(a.scenario, seeds, a.n_targets, a.max_evaluations, a.fresh)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
