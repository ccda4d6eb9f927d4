"""Vehicles, paths, feasibility, resampling and plan files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from trajopt_sat import units
from trajopt_sat.paths import Path, Plan, check_path, integrate_headings, resample_path
from trajopt_sat.planfile import read_plan
from trajopt_sat.scenario import Threat
from trajopt_sat.steering import follow_route, steer_to_waypoints
from trajopt_sat.vehicles import Team, Vehicle
from trajopt_sat.planfile import save_plan

BOUNDS = (0.0, 100_000.0, 0.0, 100_000.0)


def uav(**kw):
    args = dict(name="u", speed=50.0, max_turn_rate=2 * units.DEG, altitude=3000.0, start=(50_000.0, 50_000.0),
                heading=0.0)
    args.update(kw)
    return Vehicle(**args)


def test_straight_and_circle_known_answers():
    v = uav()
    p = Path.from_headings(v, np.zeros(11), dt=10.0)
    assert np.allclose(p.positions[-1], (50_000.0 + 50.0 * 100.0, 50_000.0), atol=1e-9)
    # a full circle at the maximum turn rate returns to the start
    n = int(round(2 * math.pi / (v.max_turn_rate * 1.0)))
    h = np.arange(n + 1) * (2 * math.pi / n)
    c = Path.from_headings(v, h, dt=2 * math.pi / n / v.max_turn_rate)
    assert np.allclose(c.positions[-1], c.positions[0], atol=1e-6)
    # all samples lie on the circle of radius v/omega
    centre = np.array(v.start) + v.turn_radius * np.array([0.0, 1.0])
    r = np.hypot(*(c.positions - centre).T)
    assert np.allclose(r, v.turn_radius, rtol=1e-9)


def test_check_path_names_each_limit():
    v = uav()
    dt = 10.0
    h = np.zeros(20)
    h[10:] = 0.5  # a jump of 0.5 rad in 10 s = 2.9 deg/s > 2 deg/s
    p = Path.from_headings(v, h, dt)
    f = check_path(p, v, BOUNDS)
    assert not f.ok and {x.limit for x in f.violations} == {"turn_rate"}
    assert f.violations[0].index == 9
    ok = Path.from_headings(v, np.zeros(20), dt)
    pos = ok.positions.copy()
    pos[5:] += (30.0, 0.0)  # a teleport: the speed is wrong at step 4
    f = check_path(Path(ok.times, pos, ok.headings), v, BOUNDS)
    assert [x.limit for x in f.violations] == ["speed"] and f.violations[0].index == 4
    far = Path.from_headings(uav(start=(99_900.0, 50_000.0)), np.zeros(20), dt)
    f = check_path(far, uav(start=(99_900.0, 50_000.0)), BOUNDS)
    assert "region" in {x.limit for x in f.violations}
    f = check_path(ok, uav(start=(0.0, 0.0)), BOUNDS)
    assert "start" in {x.limit for x in f.violations}
    assert "start" in f.summary()


@pytest.mark.parametrize(
    "field,value",
    [("speed", -1.0), ("speed", float("nan")), ("max_turn_rate", 0.0), ("max_turn_rate", -0.1)],
)
def test_bad_vehicle(field, value):
    with pytest.raises(ValueError, match=field):
        uav(**{field: value})


def test_start_outside_region():
    with pytest.raises(ValueError, match="outside the region"):
        uav(start=(-5.0, 10.0)).check_start(BOUNDS)


def test_nan_in_path():
    with pytest.raises(ValueError, match="non-finite"):
        Path(np.arange(3.0), np.array([[0, 0], [1, np.nan], [2, 0]], float), np.zeros(3))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), up=st.sampled_from([2, 3, 4]))
def test_resampling_keeps_flyable(seed, up):
    rng = np.random.default_rng(seed)
    v = uav()
    dt = 30.0
    rates = rng.uniform(-1, 1, 40) * v.max_turn_rate
    h = np.concatenate([[0.0], np.cumsum(rates * dt)])
    p = Path.from_headings(v, h, dt)
    assert check_path(p, v, None)
    fine = resample_path(p, v, up)
    assert check_path(fine, v, None), check_path(fine, v, None).summary()
    assert np.allclose(fine.positions[::up], p.positions, atol=1e-6)  # upsampling is exact
    back = resample_path(fine, v, 1, up)
    assert check_path(back, v, None)
    assert np.allclose(back.positions, p.positions, atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_steering_is_flyable_and_in_region(seed):
    rng = np.random.default_rng(seed)
    B, J, K = 6, 8, 120
    v = uav()
    starts = rng.uniform(5_000, 95_000, size=(B, 2))
    wps = rng.uniform(-20_000, 120_000, size=(B, J, 2))  # some outside the region on purpose
    H, P = steer_to_waypoints(starts, rng.uniform(0, 2 * np.pi, B), wps, np.linspace(5, K - 1, J).astype(int), K,
                              speed=v.speed, max_turn_rate=v.max_turn_rate, dt=10.0, bounds=BOUNDS)
    for b in range(B):
        vb = uav(start=tuple(starts[b]), heading=float(H[b, 0]))
        f = check_path(Path(10.0 * np.arange(K), P[b], H[b]), vb, BOUNDS)
        assert f.ok, f.summary()


def test_follow_route_flyable():
    v = uav(start=(2_000.0, 2_000.0), heading=math.pi / 2)
    route = np.array([[2_000, 90_000], [10_000, 90_000], [10_000, 5_000], [18_000, 5_000]], float)
    p = follow_route(v, route, 720, 10.0, BOUNDS)
    assert check_path(p, v, BOUNDS).ok
    # it reaches the far corner of the route
    assert np.min(np.hypot(*(p.positions - route[1]).T)) < 3 * v.turn_radius


def test_plan_files_round_trip(tmp_path):
    vs = [uav(name="a"), uav(name="b", start=(10_000.0, 20_000.0), heading=1.0)]
    h = np.cumsum(np.full((2, 30), 0.01), axis=1)
    h -= h[:, :1]
    h += np.array([[0.0], [1.0]])
    plan = Plan.from_headings(vs, h, 10.0)
    for name, unit in (("p.json", "m"), ("p.csv", "nmi"), ("q.json", "km")):
        path = save_plan(plan, tmp_path / name, length_unit=unit)
        back = read_plan(path)
        assert back.names == plan.names
        assert np.allclose(back.positions, plan.positions, atol=1e-6)
        assert np.allclose(back.headings, plan.headings, atol=1e-12)


def test_plan_file_without_headings(tmp_path):
    v = uav()
    p = Path.from_headings(v, np.zeros(10), 10.0)
    d = {"uavs": [{"name": "u", "t": p.times.tolist(), "x": p.positions[:, 0].tolist(),
                   "y": p.positions[:, 1].tolist()}]}
    (tmp_path / "p.json").write_text(json.dumps(d))
    back = read_plan(tmp_path / "p.json")
    assert np.allclose(back.headings, 0.0)


@pytest.mark.parametrize(
    "content,match",
    [("not json", "not valid JSON"), ('{"uavs": [{"t": [0, 1]}]}', "lacks the field 'x'"),
     ('{"uavs": [{"t": [0, 1], "x": [0, "a"], "y": [0, 1]}]}', r"uavs\[0\]\.x\[1\] must be a number, got 'a'"),
     ('{"uavs": [{"t": [0, 1], "x": [0, NaN], "y": [0, 1]}]}', r"uavs\[0\]\.x\[1\] is nan: values must be finite")],
)
def test_unreadable_plan_file(tmp_path, content, match):
    f = tmp_path / "bad.json"
    f.write_text(content)
    with pytest.raises(ValueError, match=match):
        read_plan(f)
    with pytest.raises(ValueError, match="cannot be read"):
        read_plan(tmp_path / "missing.json")


def test_integrate_headings_batched_matches_single():
    rng = np.random.default_rng(1)
    h = np.cumsum(rng.normal(0, 0.02, size=(3, 4, 50)), axis=-1)
    s = rng.uniform(0, 1000, size=(3, 4, 2))
    P = integrate_headings(s, h, 20.0, 5.0)
    for i in range(3):
        for j in range(4):
            assert np.allclose(P[i, j], integrate_headings(s[i, j], h[i, j], 20.0, 5.0))


def test_team_arrays_follow_the_vehicles():
    a = uav(name="a", speed=40.0, start=(1.0, 2.0), heading=0.5)
    b = uav(name="b", speed=60.0, max_turn_rate=0.1, altitude=900.0, start=(3.0, 4.0))
    t = Team((a, b))
    assert len(t) == 2 and t[1] is b and t.names == ("a", "b")
    np.testing.assert_array_equal(t.speeds, [40.0, 60.0])
    np.testing.assert_array_equal(t.turn_rates, [a.max_turn_rate, 0.1])
    np.testing.assert_array_equal(t.altitudes, [3000.0, 900.0])
    np.testing.assert_array_equal(t.starts, [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(t.states, [[1.0, 2.0, 0.5], [3.0, 4.0, b.heading]])
    assert t.speeds is not t.speeds  # fresh arrays: nothing shared to corrupt


def test_threat_active_and_inside():
    th = Threat((0.0, 0.0), radius=10.0, appears_at=100.0)
    np.testing.assert_array_equal(th.active(np.array([0.0, 100.0 - 1e-10, 100.0, 200.0])), [False, True, True, True])
    pts = np.array([[[3.0, 4.0], [10.0, 0.0], [3.0, 4.0]]])  # (1, 3, 2)
    np.testing.assert_array_equal(th.inside(pts), [[True, False, True]])
    np.testing.assert_array_equal(th.inside(pts, np.array([50.0, 150.0, 150.0])), [[False, False, True]])
    assert not th.inside(np.array([3.0, 4.0]), 99.0) and th.inside(np.array([3.0, 4.0]), 101.0)
