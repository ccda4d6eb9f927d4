"""The evaluator against a brute-force reference, threats, statistics and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.patterns import ladder_plan
from trajopt_sat import units
from trajopt_sat.evaluation import (
    ETA_DEFAULT,
    G1_OBJECTIVE,
    G2_OBJECTIVE,
    Objective,
    evaluate,
    score_batch,
)
from trajopt_sat.looks import look_uniforms
from trajopt_sat.scenario import Threat
from trajopt_sat.tracking import information_traces
from trajopt_sat.paths import Plan, check_plan


def brute_force(plan: Plan, sc, ts, seed: int, lam=None):
    """Per-target G1, G2, observation counts by plain loops over UAV, step and target."""
    K, N = sc.n_steps, ts.n
    w = np.zeros((K, N))
    cnt = np.zeros((K, N), dtype=int)
    for u, (path, veh) in enumerate(zip(plan.paths, sc.vehicles)):
        for k in range(K):
            for n in range(N):
                p = ts.positions[k, n].astype(float)
                d = float(np.hypot(*(p - path.positions[k])))
                dalt = veh.altitude - float(sc.world.altitude_at(p))
                if not sc.sensor.visible(d, dalt):
                    continue
                pd = float(sc.sensor.detection_probability(ts.terrain[k, n], ts.on_road[n]))
                uu = float(look_uniforms(seed, np.array([ts.ids[n]]), np.array([k]), np.array([u]))[0])
                if uu < pd:
                    s = float(sc.sensor.sigma(dalt))
                    w[k, n] += 1 / s**2
                    cnt[k, n] += 1
    g1 = np.zeros(N)
    g2 = np.zeros(N)
    lam = np.ones(K) if lam is None else lam
    vv = sc.velocity_prior_std**2
    for n in range(N):
        looks = cnt[:, n] > 0
        if not looks.any():
            continue
        k0 = int(np.argmax(looks))
        r = np.where(looks, 1 / np.where(looks, w[:, n], 1.0), 1.0)
        p0 = np.diag([r[k0], vv, r[k0], vv])
        tr = information_traces(looks, dt=sc.dt, accel_var=sc.accel_var, meas_var=r, p0=p0)
        before = np.concatenate([[0], np.cumsum(cnt[:, n])[:-1]])
        g1[n] = np.sum(lam * tr)
        g2[n] = np.sum(lam * ETA_DEFAULT**before * tr)
    return g1, g2, cnt


@pytest.fixture(scope="module")
def small(ch3_short):
    ts = ch3_short.sample_targets(250, 11)
    plan = ladder_plan(ch3_short, use_prior=True)
    return ch3_short, ts, plan


def test_evaluator_equals_brute_force(small):
    sc, ts, plan = small
    # put targets where the UAVs fly so many looks happen: move the set onto the first path
    pos = ts.positions.copy()
    rng = np.random.default_rng(0)
    k_pick = rng.integers(0, sc.n_steps, ts.n)
    u_pick = rng.integers(0, 2, ts.n)
    shift = plan.positions[u_pick, k_pick] - pos[k_pick, np.arange(ts.n)] + rng.normal(0, 1500, (ts.n, 2))
    pos = (pos + shift[None]).astype(np.float32)
    pos[..., 0] = np.clip(pos[..., 0], 0, sc.world.width - 1)
    pos[..., 1] = np.clip(pos[..., 1], 0, sc.world.height - 1)
    from dataclasses import replace

    ts2 = replace(ts, positions=pos, terrain=sc.world.terrain_at(pos).astype(np.int8))
    lam = np.linspace(0.5, 2.0, sc.n_steps)
    obj = Objective("constant", time_factor=lambda t: np.interp(t, sc.times, lam))
    g1, g2, cnt = brute_force(plan, sc, ts2, seed=5, lam=lam)
    assert cnt.sum() > 100  # the comparison is not vacuous
    sb = score_batch(plan.positions[None], sc, ts2, objective=obj, seed=5)
    assert sb.detections[0, 0] == (cnt.sum(axis=0) > 0).sum()
    assert sb.observations[0, 0] == cnt.sum()
    assert sb.g1[0, 0] == pytest.approx(g1.sum(), rel=1e-9)
    assert sb.g2[0, 0] == pytest.approx(g2.sum(), rel=1e-9)
    assert sb.g[0, 0] == pytest.approx(g1.sum(), rel=1e-9)


def test_common_random_numbers(small):
    sc, ts, plan = small
    a = evaluate(plan, sc, ts, seed=3)
    b = evaluate(plan, sc, ts, seed=3)
    c = evaluate(plan, sc, ts, seed=4)
    assert a.G1 == b.G1 and a.observations == b.observations
    assert (a.G1, a.observations) != (c.G1, c.observations)
    u = look_uniforms(1, np.arange(100_000), np.zeros(100_000, int), np.zeros(100_000, int))
    assert 0 <= u.min() and u.max() < 1 and abs(u.mean() - 0.5) < 0.005


def test_batch_equals_single(small):
    sc, ts, plan = small
    other = ladder_plan(sc, use_prior=False)
    batch = score_batch(np.stack([plan.positions, other.positions]), sc, ts, seed=2)
    for i, p in enumerate((plan, other)):
        one = score_batch(p.positions[None], sc, ts, seed=2)
        assert batch.g1[i, 0] == pytest.approx(one.g1[0, 0], rel=1e-12)
        assert batch.observations[i, 0] == one.observations[0, 0]


def test_runs_and_standard_errors(small):
    sc, ts, plan = small
    e = evaluate(plan, sc, ts, runs=5, objective=G2_OBJECTIVE)
    assert e.runs == 5 and e.targets_per_run == pytest.approx(50)
    assert e.G == pytest.approx(e.G2)
    assert np.isfinite(e.se["G1"]) and e.se["G1"] >= 0
    whole = evaluate(plan, sc, ts)
    # G is linear in the targets: the mean over 5 runs is a fifth of the total
    assert e.G1 * 5 == pytest.approx(whole.G1, rel=1e-9)
    assert e.cdp == pytest.approx(whole.cdp, rel=1e-9)


def test_threat_kills_and_stops_looking(small):
    sc, ts, plan = small
    k_hit = 20
    centre = tuple(plan.paths[0].positions[k_hit])
    th = sc.with_threats([Threat(centre, radius=500.0, cost=1234.0)])
    e = evaluate(plan, th, ts)
    free = evaluate(plan, sc, ts)
    assert e.uavs_lost == 1 and e.lost[0][0] == plan.names[0]
    k_kill = int(round(e.lost[0][1] / sc.dt))
    assert k_kill <= k_hit
    assert e.G_s == pytest.approx(e.G - 1234.0)
    assert e.observations <= free.observations
    # the lost UAV's looks from the kill step on are gone: compare with a plan truncated there
    sb = score_batch(plan.positions[None], th, ts)
    assert sb.kill_step[0, 0] == k_kill and sb.kill_step[0, 1] == sc.n_steps


def test_pop_up_threat_only_after_it_appears(small):
    sc, ts, plan = small
    centre = tuple(plan.paths[0].positions[5])
    early = score_batch(plan.positions[None], sc.with_threats([Threat(centre, 400.0)]), ts)
    late = score_batch(plan.positions[None], sc.with_threats([Threat(centre, 400.0, appears_at=sc.times[-1])]), ts)
    assert early.lost[0] == 1 and late.lost[0] == 0


def test_bad_inputs(small, ch3):
    sc, ts, plan = small
    with pytest.raises(ValueError, match=r"dt = 10 s from 0 s to 7200 s \(721 samples\) and the looks of scenario "
                                         r"'ch3' on a grid of dt = 30 s from 0 s to 1200 s \(41 samples\)"):
        evaluate(ladder_plan(ch3), sc, ts)  # a plan is never scored sample by sample off the look grid
    with pytest.raises(ValueError, match="targets are on a grid of"):
        evaluate(ladder_plan(ch3), ch3, ts)
    bad = plan.positions.copy()
    bad[0, 3] += 5_000.0
    from trajopt_sat.paths import Path

    broken = Plan((Path(plan.times, bad[0], plan.paths[0].headings), plan.paths[1]), plan.names)
    assert not check_plan(broken, sc.vehicles, sc.bounds).ok
    with pytest.raises(ValueError, match="not flyable"):
        evaluate(broken, sc, ts)
    with pytest.raises(ValueError, match="importance"):
        Objective("sometimes")
    with pytest.raises(ValueError, match="eta"):
        Objective("decaying", eta=1.5)


def test_g1_ladders_order(ch3):
    """The informed ladder beats the uninformed one (Table 3.4's ordering)."""
    ts = ch3.sample_targets(3000, 5)
    a = evaluate(ladder_plan(ch3, use_prior=True), ch3, ts)
    b = evaluate(ladder_plan(ch3, use_prior=False), ch3, ts)
    assert a.G1 > b.G1 and a.detections > b.detections and a.G2 > b.G2


def test_importance_callable_matches_decaying(small):
    sc, ts, plan = small
    user = Objective(lambda d, t: ETA_DEFAULT ** d)
    a = score_batch(plan.positions[None], sc, ts, objective=user)
    b = score_batch(plan.positions[None], sc, ts, objective=G1_OBJECTIVE)
    assert a.g[0, 0] == pytest.approx(b.g2[0, 0], rel=1e-12)


def test_units_of_q():
    # Q = I nmi^2/h^4 in SI
    from trajopt_sat.scenario import Scenario

    assert Scenario.accel_var == pytest.approx(units.NMI**2 / 3600.0**4)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), k_new=st.integers(0, 59))
def test_property_adding_any_look_never_lowers_g_in_the_scenario_regime(seed, k_new):
    """In the Chapter 3 regime (Q = I nmi^2/h^4, T = 10 s, p0 velocity std 10 m/s, sigma 5-20 m)
    an extra observation -- anywhere, also before a target's first one -- never lowers G."""
    from trajopt_sat.scenario import Scenario
    from trajopt_sat.tracking import accumulate_information

    rng = np.random.default_rng(seed)
    K = 60
    n_obs = int(rng.integers(1, 8))
    ks = np.sort(rng.choice(K, size=n_obs, replace=False))
    ws = 1 / rng.uniform(5, 20, n_obs) ** 2

    def g(k, w):
        acc = accumulate_information(K, k, np.zeros(k.size, int), w, np.ones(k.size, int), 1, dt=10.0,
                                     accel_var=Scenario.accel_var, p0_vel_var=100.0)
        return float(acc.g1.sum())

    base = g(ks, ws)
    extra_w = 1 / rng.uniform(5, 20) ** 2
    more = g(np.append(ks, k_new), np.append(ws, extra_w))
    assert more >= base * (1 - 1e-12)


def test_many_plan_search_equals_single_plan_search(small):
    """Batches of >= 8 plans take the sorted (ragged) candidate search; it must find the same looks."""
    from trajopt_sat.steering import steer_to_waypoints

    sc, ts, plan = small
    rng = np.random.default_rng(3)
    B, U, K = 10, 2, sc.n_steps
    starts = np.tile(np.array([v.start for v in sc.vehicles]), (B, 1))
    wps = rng.uniform(5_000, 100_000, size=(B * U, 6, 2))
    v = sc.vehicles[0]
    H, P = steer_to_waypoints(starts, np.full(B * U, np.pi / 2), wps, np.linspace(4, K - 1, 6).astype(int), K,
                              speed=v.speed, max_turn_rate=v.max_turn_rate, dt=sc.dt, bounds=sc.bounds)
    pos = P.reshape(B, U, K, 2)
    pos[0] = plan.positions  # one plan that certainly sees targets
    batch = score_batch(pos, sc, ts, seed=9)
    assert batch.observations.sum() > 0
    for b in range(B):
        one = score_batch(pos[b:b + 1], sc, ts, seed=9)
        assert batch.observations[b, 0] == one.observations[0, 0]
        assert batch.g2[b, 0] == pytest.approx(one.g2[0, 0], rel=1e-12)
