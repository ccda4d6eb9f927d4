"""Timing and memory benchmarks of trajopt_sat (not tests: nothing here fails on a timing).

    python -m studies.bench evaluator [--targets 100000] [--repeat 5] [--out DIR]

``evaluator``: one 2-UAV plan (the informed ladder, 2 h at 360 samples/h) on
the built-in Chapter 3 map against N moving targets -- G1, G2 and all Table
3.4 metrics (100 runs). Reports the sampling time of the targets separately,
the best and median evaluation time over the repeats, and the peak resident
memory of the process.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import statistics
import time
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder


def bench_evaluator(n_targets: int, repeat: int) -> dict:
    from solvers.patterns import ladder_plan
    from trajopt_sat.evaluation import evaluate
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("ch3")
    plan = ladder_plan(sc, use_prior=True)
    t0 = time.perf_counter()
    ts = sc.sample_targets(n_targets, np.random.default_rng(0))
    t_sample = time.perf_counter() - t0
    times = []
    e = None
    for i in range(repeat):
        t0 = time.perf_counter()
        e = evaluate(plan, sc, ts, runs=100, seed=i)
        times.append(time.perf_counter() - t0)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return {
        "benchmark": "evaluator",
        "targets": n_targets,
        "steps": sc.n_steps,
        "uavs": len(sc.vehicles),
        "sample_seconds": t_sample,
        "evaluate_seconds_best": min(times),
        "evaluate_seconds_median": statistics.median(times),
        "evaluate_seconds_all": times,
        "peak_rss_mb": peak_mb,
        "G1": e.G1, "G2": e.G2, "detections": e.detections, "observations": e.observations,
        "machine": platform.platform(), "python": platform.python_version(),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m studies.bench")
    p.add_argument("name", choices=["evaluator"])
    p.add_argument("--targets", type=int, default=100_000)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--out", type=output_folder, default="out/bench")
    a = p.parse_args(argv)
    res = bench_evaluator(a.targets, a.repeat)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{a.name}.json").write_text(json.dumps(res, indent=2))
    for k, v in res.items():
        if k != "evaluate_seconds_all":
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
