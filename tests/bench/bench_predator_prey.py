"""Benchmark: the full predator–prey study (10,000 runs × 21 ρ × 6 distances).

Not a test (nothing passes or fails on time). Run::

    python tests/bench/bench_predator_prey.py [--runs 10000] [--workers N] [--repeat 1]

It runs the study without figures into a temporary folder, checks the run
finished without censored runs before recording a time, and prints the wall
time of each repeat (simulation only, as measured inside the study, and the
whole call).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from studies.ch4_predator_prey import main  # noqa: E402


def bench(runs: int, workers: int, repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            res = main(["--runs", str(runs), "--workers", str(workers), "--out", out, "--no-plots"])
            total = time.perf_counter() - t0
        if res["censored_total"]:
            print(f"warning: {res['censored_total']} censored runs; time not recorded")
            continue
        times.append(total)
        print(f"runs={runs} workers={workers}: simulation {res['wall_time_s']:.2f} s, whole call {total:.2f} s")
    return times


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    bench(a.runs, a.workers, a.repeat)
