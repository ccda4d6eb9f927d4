"""Quick runs of the Chapter 4 studies and properties of the exact predator–prey simulation."""

from __future__ import annotations

import json

import numpy as np
import pytest

from studies.ch4_horizon import main as horizon_main
from studies.ch4_predator_prey import PreyHistories, PursuitModel, main as pp_main, run_study, simulate_block

DISTANCE_KEYS = {"50", "100", "250", "500", "1000", "2000"}


def test_ch4_horizon_quick(tmp_path):
    res = horizon_main(["--quick", "--out", str(tmp_path), "--seed", "1"])
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["rho"] == pytest.approx(1.1462, abs=1e-4)
    assert data["min_error_times_rate"] == pytest.approx(data["rho"], rel=1e-10)
    table = data["mc_vs_closed_form"]
    assert len(table) >= 10
    for row in table:
        assert {"rate", "tau", "closed_form", "mc_mean", "mc_stderr", "rel_error"} <= set(row)
        assert abs(row["z"]) < 5
    for name in data["figures"]:
        assert (tmp_path / name).stat().st_size > 0
    assert res["rho"] == data["rho"]


def test_ch4_predator_prey_quick(tmp_path):
    pp_main(["--quick", "--out", str(tmp_path), "--seed", "3", "--workers", "2"])
    data = json.loads((tmp_path / "results.json").read_text())
    for key in ("best_rho", "mean_best_rho", "curves", "seed_reported", "runs", "seed", "wall_time_s", "censored_total"):
        assert key in data
    assert set(data["best_rho"]) == DISTANCE_KEYS
    assert set(data["curves"]) == DISTANCE_KEYS
    assert data["seed_reported"]["mean_best_rho"] == pytest.approx(1.316)
    for key, c in data["curves"].items():
        assert len(c["rho"]) == len(c["mean"]) == len(c["ci95"]) == 21
        assert 1.15 in c["rho"]
        assert all(m > 0 for m in c["mean"])
        # a straight-line lower bound: the gap closes at most at v_p + v_q
        assert min(c["mean"]) > (float(key) - 1.0) / 4.5
    assert data["censored_total"] == 0
    assert 0.25 <= data["mean_best_rho"] <= 5
    assert len(data["figures"]) == 7
    for name in data["figures"]:
        assert (tmp_path / name).stat().st_size > 0


def test_predator_prey_independent_of_workers(monkeypatch):
    import studies.ch4_predator_prey.run as pp_run

    monkeypatch.setattr(pp_run, "BLOCK_RUNS", 25)  # several blocks per distance
    model = PursuitModel()
    a = run_study(runs=60, seed=11, workers=1, model=model, distances=(50.0, 100.0))
    b = run_study(runs=60, seed=11, workers=2, model=model, distances=(50.0, 100.0))
    assert a["curves"] == b["curves"]
    c = run_study(runs=60, seed=12, workers=1, model=model, distances=(50.0, 100.0))
    assert c["curves"] != a["curves"]


def _reference_capture_time(prey: PreyHistories, i: int, d0: float, rho: float, model: PursuitModel) -> float:
    """Per-run scalar re-implementation on a fine grid of every interval (checks the vectorised solver)."""
    vp, vq, R = model.predator_speed, model.prey_speed, model.capture_radius
    tau = rho / model.turn_rate
    p = np.zeros(2)
    q = np.array([d0, 0.0])
    k = 0
    u = vq * np.array([np.cos(prey.headings[i, 0]), np.sin(prey.headings[i, 0])])
    t = 0.0
    t_turn = prey.gaps[i, 0]

    def plan(p, q, u):
        r = q - p
        a = vq * vq - vp * vp
        b = r @ u
        c = r @ r
        ts = c / (np.sqrt(b * b - a * c) - b)
        if model.plan_rule == "intercept" and ts <= tau:
            return (r + u * ts) / ts
        z = r + u * tau
        return vp * z / np.linalg.norm(z)

    w = plan(p, q, u)
    t_plan = tau
    while t < model.t_max:
        t_next = min(t_turn, t_plan, model.t_max)
        s = np.linspace(0.0, t_next - t, 20001)
        dist = np.linalg.norm((p - q)[None, :] + s[:, None] * (w - u)[None, :], axis=1)
        inside = np.nonzero(dist <= R)[0]
        if inside.size:
            return t + s[inside[0]]
        p = p + w * (t_next - t)
        q = q + u * (t_next - t)
        t = t_next
        turned = t_turn <= t
        if turned:
            k += 1
            prey.extend_to(k + 2)
            u = vq * np.array([np.cos(prey.headings[i, k]), np.sin(prey.headings[i, k])])
            t_turn = t_turn + prey.gaps[i, k]
        if turned or t_plan <= t:
            w = plan(p, q, u)
            t_plan = t + tau
    return model.t_max


@pytest.mark.parametrize("rule", ["intercept", "endpoint"])
def test_exact_capture_matches_scalar_reference(rule):
    model = PursuitModel(plan_rule=rule)
    prey = PreyHistories(6, model.turn_rate, np.random.default_rng(2))
    for rho in (0.5, 1.15, 3.0):
        res = simulate_block(prey, 50.0, rho, model)
        assert not res.censored.any()
        for i in range(prey.n_runs):
            ref = _reference_capture_time(prey, i, 50.0, rho, model)
            # the grid reference finds capture no earlier than the exact time and within one grid step
            assert ref >= res.capture_time[i] - 1e-9
            assert ref - res.capture_time[i] < 0.02


def test_straight_prey_is_intercepted_exactly():
    # prey never turns (huge gaps): the intercept rule meets it at the closed-form time
    model = PursuitModel(turn_rate=1e-9, t_max=1e6)
    prey = PreyHistories(200, model.turn_rate, np.random.default_rng(0))
    res = simulate_block(prey, 100.0, 1.0, model)  # τ = 1e9 s: the first plan is the intercept
    h = prey.headings[:, 0]
    ux = 2.0 * np.cos(h)
    # t*: |r + u t*| = vp t* with r = (100, 0); on the collision course the distance falls
    # linearly, 100 (1 − s/t*), so it reaches R = 1 m at s = t* (1 − 1/100)
    a = 4.0 - 6.25
    t = np.empty_like(h)
    for j in range(h.size):
        roots = np.roots([a, 2 * 100.0 * ux[j], 100.0**2])
        t[j] = roots[roots > 0].min() * (1 - 1.0 / 100.0)
    np.testing.assert_allclose(res.capture_time, t, rtol=1e-9)


def test_simulation_bad_input():
    with pytest.raises(ValueError, match="predator_speed must exceed"):
        PursuitModel(predator_speed=2.0, prey_speed=2.0)
    with pytest.raises(ValueError, match="capture_radius"):
        PursuitModel(capture_radius=0.0)
    with pytest.raises(ValueError, match="plan_rule"):
        PursuitModel(plan_rule="greedy")
    prey = PreyHistories(3, 0.1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="rho"):
        simulate_block(prey, 50.0, float("nan"), PursuitModel())
    with pytest.raises(ValueError, match="d0"):
        simulate_block(prey, -5.0, 1.0, PursuitModel())
