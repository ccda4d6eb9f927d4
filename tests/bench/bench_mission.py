"""Timing of a 2-hour Chapter 3 mission with replanning (pytest-benchmark; skipped in normal runs).

Run with::

    python -m pytest tests/bench/bench_mission.py --benchmark-only -p no:cacheprovider -s

The mission is ``studies/horizon_policies/missions/ch3_popup.toml``: the
Chapter 3 map with six SAM sites and two pop-up threats, a Poisson(20)
number of true targets, the modified PSO (32 particles, 6 iterations on a
30 s planning grid) replanning with the Poisson horizon on every detection,
threat and loss. The aim is at least 100x faster than real time (a 2-hour
mission in 72 s or less) on a 2-core machine; the real-time factor is
printed, never asserted. A run is only timed when it completed with its
paths flyable.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from trajopt_sat.mission import load_mission, run_mission

pytestmark = pytest.mark.benchmark

MISSION = Path(__file__).resolve().parents[2] / "studies" / "horizon_policies" / "missions" / "ch3_popup.toml"


def test_bench_two_hour_ch3_mission(benchmark) -> None:
    spec = load_mission(MISSION)
    res = benchmark.pedantic(run_mission, args=(spec,), rounds=3, iterations=1)
    assert res.metrics["flyable"] and res.metrics["replans"] > 1
    mean = benchmark.stats.stats.mean
    print(f"\n2-hour mission: {res.metrics['replans']} replans, {mean:.1f} s per run, "
          f"real-time factor {spec.mission.duration / mean:.0f}x")
