"""The cost of the planners' turn margin on the park's CDP (a measurement, not a test).

Run with::

    python tests/bench/turn_margin_cost.py [--margins 0 0.1] [--seeds 0 1] [--targets 4000]

For each seed, ``mpso-nlp`` with small options (4 particles, 2 iterations,
20 NLP iterations, no polish, no confirmation) plans the park (2 h on the
120 samples/h grid, CDP objective, 200 targets per set) once per turn margin
on the same planning problem; each plan is scored by the evaluator on the
same fresh targets (a set none of the planners saw). Prints one row per run
and the mean CDP per margin. Small budgets: the figures say what the margin
costs a short search, not the main job.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from trajopt_sat.evaluation import CDP_OBJECTIVE, evaluate
from trajopt_sat.paths import check_plan
from trajopt_sat.planning import PlanningProblem, get_planner
from trajopt_sat.scenario import builtin_scenario

OPTIONS = dict(particles=4, iterations=2, max_iter=20, polish_evaluations=0, confirm_targets=0)


def run(margins, seeds, n_fresh: int) -> dict:
    base = builtin_scenario("park", samples_per_hour=120)
    fresh = base.sample_targets(n_fresh, np.random.default_rng(987_654))
    out: dict = {m: [] for m in margins}
    for seed in seeds:
        for m in margins:
            sc = base.replace(turn_margin=m)
            pr = PlanningProblem.sample(sc, n_targets=200, n_guide=1, n_score=2, objective=CDP_OBJECTIVE,
                                        seed=seed)
            t0 = time.perf_counter()
            res = get_planner("mpso-nlp", **OPTIONS).plan(pr, rng=seed)
            wall = time.perf_counter() - t0
            assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
            peak = max(float(np.abs(np.diff(p.headings)).max()) / p.dt / v.max_turn_rate
                       for p, v in zip(res.plan.paths, sc.vehicles))
            cdp = evaluate(res.plan, sc, fresh, objective=CDP_OBJECTIVE, seed=seed).cdp
            out[m].append(cdp)
            print(f"seed {seed} turn_margin {m:g}: CDP fresh {cdp:.4f} (planning score {res.score:.4f}), "
                  f"peak turn rate {peak:.3f} of the limit, {wall:.0f} s", flush=True)
    for m in margins:
        print(f"turn_margin {m:g}: mean fresh CDP {np.mean(out[m]):.4f} over seeds {list(seeds)}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.1])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--targets", type=int, default=4000)
    a = ap.parse_args(argv)
    run(a.margins, a.seeds, a.targets)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
