"""Tests of trajopt_sat.horizon: eq. 4.4-4.6, the Monte Carlo estimator, event rates and input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajopt_sat.horizon import (
    PlanningErrorEstimate,
    combined_rate,
    derivative_numerator,
    detection_event_rate,
    expected_planning_error,
    expected_planning_error_derivative,
    optimal_horizon,
    optimal_horizon_factor,
    simulate_planning_error,
)

PAIRS = [  # (tau s, rate 1/s)
    (0.5, 1.0),
    (1.0, 1.0),
    (2.0, 1.0),
    (5.0, 0.1),
    (11.5, 0.1),
    (30.0, 0.1),
    (0.05, 2.0),
    (100.0, 0.02),
    (3.0, 0.3),
    (0.8, 4.0),
]


def seed_form(tau: float, rate: float) -> float:
    """Eq. 4.4 exactly as printed in the seed (fine away from small λτ)."""
    q = math.exp(-rate * tau)
    return (tau - 1 / rate - (tau - 3 / rate) * q - (2 / rate) * q * q) / (1 - q) ** 2


def seed_derivative(tau: float, rate: float) -> float:
    """Eq. 4.5 exactly as printed in the seed."""
    x = rate * tau
    q = math.exp(-x)
    return (1 - (3 + x) * q + (2 + x) * q * q) / (1 - q) ** 3


def test_rho_value():
    rho = optimal_horizon_factor()
    assert abs(rho - 1.1462) < 1e-4
    assert rho == pytest.approx(math.log(2 + rho), abs=1e-13)
    assert derivative_numerator(rho) == pytest.approx(0.0, abs=1e-14)
    hits = optimal_horizon_factor.cache_info().hits
    assert optimal_horizon_factor() == rho
    assert optimal_horizon_factor.cache_info().hits == hits + 1  # cached, not recomputed


@pytest.mark.parametrize("tau,rate", PAIRS)
def test_closed_form_matches_seed_formula(tau, rate):
    assert expected_planning_error(tau, rate) == pytest.approx(seed_form(tau, rate), rel=1e-10)
    assert expected_planning_error_derivative(tau, rate) == pytest.approx(seed_derivative(tau, rate), rel=1e-8, abs=1e-12)


def test_closed_form_matches_monte_carlo_1e6():
    for k, (tau, rate) in enumerate(PAIRS):
        est = simulate_planning_error(tau, rate, n=1_000_000, seed=1000 + k)
        exact = expected_planning_error(tau, rate)
        assert abs(est.mean - exact) / exact < 0.01, (tau, rate, est, exact)
        assert abs(est.mean - exact) < 5 * est.stderr


def test_limits_and_vectorisation():
    lam = 0.5
    tau = np.array([1e-12, 1e-8, 1e-4])
    small = expected_planning_error(tau, lam)
    # Δ̄ ≈ 1/(λ²τ) − 1/(2λ) for λτ → 0, with no cancellation
    np.testing.assert_allclose(small, 1 / (lam**2 * tau) - 1 / (2 * lam), rtol=1e-6)
    big = expected_planning_error(np.array([200.0, 2000.0]), lam)
    np.testing.assert_allclose(big, np.array([200.0, 2000.0]) - 1 / lam, rtol=1e-12)
    # broadcasting: (3, 1) x (4,) -> (3, 4)
    taus = np.array([[0.5], [1.0], [2.0]])
    rates = np.array([0.1, 0.5, 1.0, 3.0])
    grid = expected_planning_error(taus, rates)
    assert grid.shape == (3, 4)
    assert grid[1, 2] == pytest.approx(expected_planning_error(1.0, 1.0))
    assert isinstance(expected_planning_error(1.0, 1.0), float)
    d = expected_planning_error_derivative(taus, rates)
    assert d.shape == (3, 4)
    # derivative limits: −1/(λτ)² and 1
    assert expected_planning_error_derivative(1e-6, 1.0) == pytest.approx(-1e12, rel=1e-5)
    assert expected_planning_error_derivative(1e3, 1.0) == pytest.approx(1.0)
    assert np.all(np.isfinite(expected_planning_error(np.geomspace(1e-300, 1e300, 50), 1.0)))


@pytest.mark.parametrize("tau,rate", PAIRS)
def test_derivative_matches_finite_difference(tau, rate):
    h = 1e-5 * tau
    fd = (expected_planning_error(tau + h, rate) - expected_planning_error(tau - h, rate)) / (2 * h)
    assert expected_planning_error_derivative(tau, rate) == pytest.approx(fd, rel=1e-5, abs=1e-7)


@pytest.mark.parametrize("rate", [0.01, 0.1, 1.0, 7.0])
def test_optimum_is_a_minimum(rate):
    tau_star = optimal_horizon(rate)
    assert tau_star == pytest.approx(optimal_horizon_factor() / rate)
    assert expected_planning_error_derivative(tau_star, rate) == pytest.approx(0.0, abs=1e-12)
    best = expected_planning_error(tau_star, rate)
    # the minimal error equals the optimal horizon: Δ̄(ρ/λ, λ) = ρ/λ
    assert best == pytest.approx(tau_star, rel=1e-12)
    for f in (0.9, 0.99, 0.999, 1.001, 1.01, 1.1):
        assert expected_planning_error(f * tau_star, rate) > best
    dense = np.linspace(0.2, 5.0, 2001) / rate
    assert abs(dense[np.argmin(expected_planning_error(dense, rate))] - tau_star) < 0.005 / rate
    assert expected_planning_error_derivative(0.99 * tau_star, rate) < 0 < expected_planning_error_derivative(
        1.01 * tau_star, rate
    )


def test_optimal_horizon_custom_rho_and_arrays():
    assert optimal_horizon(0.1, rho=1.15) == pytest.approx(11.5)
    np.testing.assert_allclose(optimal_horizon(np.array([0.1, 1.0])), optimal_horizon_factor() / np.array([0.1, 1.0]))
    with pytest.raises(ValueError, match="rho"):
        optimal_horizon(0.1, rho=-1.0)


def test_combined_rate():
    assert combined_rate(0.1, 0.2, 0.05) == pytest.approx(0.35)
    assert combined_rate(0.3) == pytest.approx(0.3)
    assert combined_rate(0.0, 0.2) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="at least one"):
        combined_rate()
    with pytest.raises(ValueError, match=r"rates\[1\]"):
        combined_rate(0.1, -0.2)
    with pytest.raises(ValueError, match=r"rates\[0\].*nan"):
        combined_rate(float("nan"))
    with pytest.raises(ValueError, match="positive"):
        combined_rate(0.0, 0.0)
    # superposition of two Poisson streams has exponential gaps of the summed rate
    rng = np.random.default_rng(3)
    a = np.cumsum(rng.exponential(1 / 0.1, 20000))
    b = np.cumsum(rng.exponential(1 / 0.4, 80000))
    horizon = min(a[-1], b[-1])
    merged = np.sort(np.concatenate([a[a < horizon], b[b < horizon]]))
    assert 1 / np.diff(merged).mean() == pytest.approx(combined_rate(0.1, 0.4), rel=0.02)


BAD = [0.0, -1.0, float("nan"), float("inf"), -float("inf")]


@pytest.mark.parametrize("bad", BAD)
def test_bad_tau_and_rate(bad):
    for fn in (expected_planning_error, expected_planning_error_derivative):
        with pytest.raises(ValueError, match=r"tau must be positive and finite, got"):
            fn(bad, 1.0)
        with pytest.raises(ValueError, match=r"rate must be positive and finite, got"):
            fn(1.0, bad)
    with pytest.raises(ValueError, match="rate"):
        optimal_horizon(bad)
    with pytest.raises(ValueError, match="tau"):
        simulate_planning_error(bad, 1.0, n=10, seed=0)
    with pytest.raises(ValueError, match="rate"):
        simulate_planning_error(1.0, bad, n=10, seed=0)


def test_bad_value_is_named():
    with pytest.raises(ValueError, match=r"rate must be positive and finite, got -1\.0"):
        expected_planning_error(1.0, -1.0)
    with pytest.raises(ValueError, match=r"tau must be positive and finite, got -3\.0"):
        expected_planning_error(np.array([1.0, 2.0, -3.0, -4.0]), 1.0)
    with pytest.raises(ValueError, match=r"rate .* got nan"):
        expected_planning_error(1.0, np.array([1.0, np.nan]))


def test_simulation_seeding():
    a = simulate_planning_error(2.0, 0.3, n=5000, seed=42)
    b = simulate_planning_error(2.0, 0.3, n=5000, seed=42)
    c = simulate_planning_error(2.0, 0.3, n=5000, seed=43)
    assert a == b
    assert a != c
    g1 = simulate_planning_error(2.0, 0.3, n=5000, seed=np.random.default_rng(7))
    g2 = simulate_planning_error(2.0, 0.3, n=5000, seed=np.random.default_rng(7))
    assert g1 == g2
    assert isinstance(a, PlanningErrorEstimate) and a.n == 5000 and a.stderr > 0
    with pytest.raises(Exception):
        a.mean = 0.0  # frozen


def test_simulation_argument_checks():
    with pytest.raises(ValueError, match="exactly one"):
        simulate_planning_error(1.0, n=10, seed=0)
    with pytest.raises(ValueError, match="exactly one"):
        simulate_planning_error(1.0, 1.0, n=10, seed=0, sampler=lambda g, n: np.ones(n))
    with pytest.raises(ValueError, match="n must be"):
        simulate_planning_error(1.0, 1.0, n=1, seed=0)
    with pytest.raises(ValueError, match="shape"):
        simulate_planning_error(1.0, n=10, seed=0, sampler=lambda g, n: np.ones(n + 1))
    with pytest.raises(ValueError, match="event times"):
        simulate_planning_error(1.0, n=10, seed=0, sampler=lambda g, n: -np.ones(n))


def test_constant_inter_event_times_by_hand():
    # event at t = 2.5 s, plans of 1 s: plans [0,1] and [1,2] undershoot by 1.5 and 0.5,
    # plan [2,3] is interrupted with 0.5 s left: 1.5 + 0.5 + 0.5 = 2.5 s
    est = simulate_planning_error(1.0, n=100, seed=0, sampler=lambda g, n: np.full(n, 2.5))
    assert est.mean == pytest.approx(2.5, abs=1e-12) and est.stderr == 0.0
    # the seed's example of Section 4.3.4 (event at 5τ): undershoots 4τ+3τ+2τ+τ+0 = 10τ;
    # an event just after 5τ also interrupts the sixth plan at its start (overshoot ≈ τ)
    tau = 2.0
    est = simulate_planning_error(tau, n=10, seed=0, sampler=lambda g, n: np.full(n, 5 * tau + 1e-9))
    assert est.mean == pytest.approx(11 * tau, rel=1e-8)
    # t shorter than τ: pure overshoot τ − t
    est = simulate_planning_error(3.0, n=10, seed=0, sampler=lambda g, n: np.full(n, 1.0))
    assert est.mean == pytest.approx(2.0)


def test_uniform_inter_event_times_by_hand():
    # t ~ U(0, 2), τ = 1: t < 1 gives 1 − t (mean 1/2); 1 < t < 2 gives (t − 1) + (2 − t) = 1
    est = simulate_planning_error(1.0, n=400_000, seed=5, sampler=lambda g, n: g.uniform(0.0, 2.0, n))
    assert est.mean == pytest.approx(0.75, abs=4 * est.stderr)


def test_detection_event_rate_random_search():
    n_cells = 400
    density = np.full(n_cells, 0.8 / n_cells)  # 20 % of the mass outside the region
    pd = np.full(n_cells, 0.5)
    cell_area = 250.0**2
    sweep = 2 * (2 * 500.0 * 50.0)  # two UAVs, 500 m detection radius, 50 m/s
    lam = detection_event_rate(density, pd, cell_area, sweep, 30.0)
    expected = 30.0 * 0.8 * 0.5 * sweep / (n_cells * cell_area)
    assert lam == pytest.approx(expected)
    assert detection_event_rate(density, pd, cell_area, sweep, 30.0, mode="random") == pytest.approx(lam)
    # a grid-shaped prior gives the same
    assert detection_event_rate(density.reshape(20, 20), pd.reshape(20, 20), cell_area, sweep, 30.0) == pytest.approx(lam)
    # window average with depletion: N Σ ρ (1 − e^{−h w}) / w
    w = 600.0
    h = 0.5 * sweep / (n_cells * cell_area)
    assert detection_event_rate(density, pd, cell_area, sweep, 30.0, window=w) == pytest.approx(
        30.0 * 0.8 * (1 - math.exp(-h * w)) / w
    )
    assert detection_event_rate(density, pd, cell_area, sweep, 30.0, window=1e-6) == pytest.approx(lam, rel=1e-6)


def test_detection_event_rate_plan_mode():
    density = np.array([0.5, 0.3, 0.2])
    pd = np.array([0.9, 0.5, 0.1])
    area = np.array([100.0, 100.0, 200.0])
    sweep = np.array([10.0, 0.0, 20.0])  # m²/s swept in each cell by a given plan
    lam = detection_event_rate(density, pd, area, sweep, 4.0)
    assert lam == pytest.approx(4.0 * (0.5 * 0.9 * 10 / 100 + 0.2 * 0.1 * 20 / 200))
    # a plan spreading the sweep in proportion to area equals random search
    total = 30.0
    spread = total * area / area.sum()
    assert detection_event_rate(density, pd, area, spread, 4.0, mode="plan") == pytest.approx(
        detection_event_rate(density, pd, area, total, 4.0, mode="random")
    )
    # the rate is a Poisson rate usable for the horizon
    assert optimal_horizon(lam) > 0


def test_detection_event_rate_bad_input():
    d = np.array([0.5, 0.5])
    p = np.array([0.5, 0.5])
    with pytest.raises(ValueError, match="sum to at most 1"):
        detection_event_rate(np.array([0.7, 0.7]), p, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="pd must lie"):
        detection_event_rate(d, np.array([0.5, 1.5]), 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="shape"):
        detection_event_rate(d, np.array([0.5]), 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="cell_area"):
        detection_event_rate(d, p, 0.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="sweep_rate"):
        detection_event_rate(d, p, 1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="n_targets"):
        detection_event_rate(d, p, 1.0, 1.0, float("nan"))
    with pytest.raises(ValueError, match="density"):
        detection_event_rate(np.array([-0.1, 0.5]), p, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="mode='random'"):
        detection_event_rate(d, p, 1.0, np.array([1.0, 1.0]), 1.0, mode="random")
    with pytest.raises(ValueError, match="mode='plan'"):
        detection_event_rate(d, p, 1.0, 1.0, 1.0, mode="plan")
    with pytest.raises(ValueError, match="mode must be"):
        detection_event_rate(d, p, 1.0, 1.0, 1.0, mode="lawnmower")
    with pytest.raises(ValueError, match="window"):
        detection_event_rate(d, p, 1.0, 1.0, 1.0, window=0.0)
