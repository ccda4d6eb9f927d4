"""Timing of the tracker kernels (pytest-benchmark; skipped in normal runs).

Run with::

    python -m pytest tests/bench/bench_tracking.py --benchmark-only -p no:cacheprovider

The evaluator-sized case: 20,000 detected targets × 720 steps, ~5
observations per target (Chapter 3 tracker numbers: T = 10 s,
Q = I nmi²/h⁴, σ ≈ 7–15 m).
"""

from __future__ import annotations

import numpy as np
import pytest

from trajopt_sat.tracking import accumulate_information, information_traces
from trajopt_sat.units import HOUR, NMI

pytestmark = pytest.mark.benchmark

K, ND, OBS_PER_TARGET = 720, 20_000, 5
DT = 10.0
Q = NMI**2 / HOUR**4


def _obs(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    n = OBS_PER_TARGET * ND
    ok = rng.integers(0, K, n)
    oj = np.repeat(np.arange(ND), OBS_PER_TARGET)
    oc = rng.integers(1, 3, n)
    ow = oc / rng.uniform(7.0, 15.0, n) ** 2
    return ok, oj, ow, oc


def test_bench_accumulate_20k_targets(benchmark) -> None:
    ok, oj, ow, oc = _obs(np.random.default_rng(0))
    res = benchmark(
        accumulate_information, K, ok, oj, ow, oc, ND, dt=DT, accel_var=Q, p0_vel_var=100.0,
        time_factor=np.linspace(0.5, 1.0, K),
    )
    assert np.all(res.first_step < K)
    assert np.all(np.isfinite(res.g1)) and np.all(res.g1 > 0.0)


def test_bench_accumulate_20k_targets_with_importance(benchmark) -> None:
    ok, oj, ow, oc = _obs(np.random.default_rng(1))
    res = benchmark(
        accumulate_information, K, ok, oj, ow, oc, ND, dt=DT, accel_var=Q, p0_vel_var=100.0,
        importance=lambda d, t: 0.8**d,
    )
    assert res.g_user is not None and np.all(res.g_user > 0.0)


def test_bench_information_traces_fast_path(benchmark) -> None:
    rng = np.random.default_rng(2)
    looks = rng.random((K, 2_000)) < 0.01
    p0 = np.diag([100.0, 100.0, 100.0, 100.0])
    out = benchmark(information_traces, looks, dt=DT, accel_var=Q, meas_var=100.0, p0=p0)
    assert np.all(np.isfinite(out))


def test_bench_information_traces_general_path(benchmark) -> None:
    rng = np.random.default_rng(3)
    looks = rng.random((K, 200)) < 0.01
    m = rng.normal(size=(4, 4))
    p0 = m @ m.T + np.eye(4)
    out = benchmark(information_traces, looks, dt=DT, accel_var=Q, meas_var=100.0, p0=p0)
    assert np.all(np.isfinite(out))
