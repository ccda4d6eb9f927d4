"""Sensors (eq. 3.4-3.6, Table 3.1), the prior (Table 3.2) and target motion (Table 3.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajopt_sat import units
from trajopt_sat.sensors import CameraSensor, DiskSensor
from trajopt_sat.targets import TABLE_3_3, Motion, Prior, sample_targets
from trajopt_sat.world import TERRAIN_NAMES, Terrain


def test_camera_reaches_two_nmi_from_9842_ft():
    s = CameraSensor()
    assert math.degrees(s.half_angle) == pytest.approx(51.0, abs=0.05)
    dalt = 9842.5 * units.FT
    assert float(s.detection_range(dalt)) == pytest.approx(2 * units.NMI, rel=1e-12)
    assert bool(s.visible(2 * units.NMI - 1.0, dalt)) and not bool(s.visible(2 * units.NMI + 1.0, dalt))
    assert not bool(s.visible(0.0, -5.0))  # below the terrain: nothing seen


def test_table_3_1():
    s = CameraSensor()
    t = np.array([Terrain.DESERT, Terrain.MOUNTAIN, Terrain.FOREST] * 2)
    road = np.array([False] * 3 + [True] * 3)
    assert np.allclose(s.detection_probability(t, road), [0.90, 0.50, 0.10, 0.95, 0.75, 0.50])


def test_sigma_model_grows_with_dalt():
    s = CameraSensor(sigma0=2.0, sigma_slope=0.01)
    assert np.allclose(s.sigma([0.0, 1000.0]), [2.0, 12.0])
    with pytest.raises(ValueError, match="sigma0"):
        CameraSensor(sigma0=0.0)
    with pytest.raises(ValueError, match="pd"):
        CameraSensor(pd={"desert": (0.9, 0.2)})
    with pytest.raises(ValueError, match="radius"):
        DiskSensor(radius=-1.0)


def test_prior_sums_to_one_with_table_shares(ch3):
    d = ch3.density()
    assert d.sum() == pytest.approx(1.0, abs=1e-12)
    w = ch3.world
    mountain = w.terrain == TERRAIN_NAMES["mountain"]
    # mountain cells hold 90 % plus the road share that lies on them
    road_on_mountain = 0.01 * (w.road_mask & mountain).sum() / w.road_mask.sum()
    assert d[mountain].sum() == pytest.approx(0.90 + road_on_mountain, abs=1e-12)
    assert d[w.road_mask].sum() >= 0.01


def test_park_prior(park):
    d = park.density()
    assert d.sum() == pytest.approx(1.0, abs=1e-12)
    assert d[park.world.road_mask].sum() >= 0.85 - 1e-12


def test_prior_bad_share():
    with pytest.raises(ValueError, match="mountain"):
        Prior({"mountain": -0.1})
    with pytest.raises(ValueError, match="lava"):
        Prior({"lava": 1.0})


def test_sampling_is_deterministic_and_shares_match(ch3):
    a = ch3.sample_targets(20_000, 7)
    b = ch3.sample_targets(20_000, 7)
    c = ch3.sample_targets(20_000, 8)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.terrain, b.terrain)
    assert not np.array_equal(a.positions, c.positions)
    counts = {cl: int((a.class_index == i).sum()) for i, cl in enumerate(a.classes)}
    for cl, share in (("mountain", 0.90), ("desert", 0.07), ("forest", 0.02), ("road", 0.01)):
        # binomial 4-sigma band
        sd = math.sqrt(20_000 * share * (1 - share))
        assert abs(counts[cl] - 20_000 * share) < 4 * sd
    assert a.positions.shape == (ch3.n_steps, 20_000, 2) and a.terrain.shape == (ch3.n_steps, 20_000)


def test_motion_speeds_terrain_and_roads(ch3):
    ts = ch3.sample_targets(3_000, 3)
    P = ts.positions.astype(float)
    step = np.hypot(*np.diff(P, axis=0).transpose(2, 0, 1))  # (K-1, N)
    dt = ch3.dt
    # nobody moves faster than its class speed (float32 storage: 5 cm slack)
    assert np.all(step <= ts.speeds[None, :] * dt + 0.05)
    off = ~ts.on_road
    # off-road targets keep their terrain type for the whole mission
    assert np.all(ts.terrain[:, off] == ts.terrain[0, off][None, :])
    # and mostly move at their terrain's speed (they pause only when boxed in)
    names = [ts.classes[i] for i in ts.class_index]
    expected = np.array([TABLE_3_3[n] for n in names])
    assert np.allclose(ts.speeds, expected)
    moving = step[:, off] > 0.5 * expected[off] * dt
    assert moving.mean() > 0.97
    # road targets stay on the road network, always at road speed or reflecting at an edge
    w = ch3.world
    pts = P[::37, ts.on_road].reshape(-1, 2)
    assert pts.size and np.all(_distance_to_roads(w, pts) < 1.0)
    assert np.all(w.contains(P))


def _distance_to_roads(world, pts):
    best = np.full(len(pts), np.inf)
    for line in world.roads:
        a, b = line[:-1], line[1:]
        ab = b - a
        t = np.clip(((pts[:, None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
        proj = a + t[..., None] * ab
        best = np.minimum(best, np.hypot(*(pts[:, None, :] - proj).transpose(2, 0, 1)).min(axis=1))
    return best


def test_stationary_targets(park):
    ts = park.sample_targets(500, 1)
    assert np.array_equal(ts.positions[0], ts.positions[-1])


def test_bad_target_count(ch3):
    with pytest.raises(ValueError, match="number of targets"):
        ch3.sample_targets(0, 1)
    with pytest.raises(ValueError, match="speed"):
        Motion({"road": -3.0})


def test_road_targets_reverse_at_the_edge(ch3):
    # a long mission makes every road target reach an edge at least once
    sc = ch3.replace(duration=12 * units.HOUR, dt=60.0)
    ts = sample_targets(sc.world, 400, sc.times, 2, prior=Prior({"road": 1.0}), motion=Motion({"road": 18.0}))
    assert ts.on_road.all()
    P = ts.positions.astype(float)
    v = np.diff(P, axis=0)
    # direction reverses (dot product of successive steps negative) for every target at least once
    dots = (v[1:] * v[:-1]).sum(axis=-1)
    assert np.all((dots < 0).any(axis=0))
    # count is constant and all stay inside
    assert np.all(sc.world.contains(P))


def test_sampling_beyond_memory_is_refused_before_allocating(monkeypatch):
    import time

    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("ch3")
    monkeypatch.setenv("TRAJOPT_SAT_MAX_MEMORY", "1e9")
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match=r"sampling 1,000,000,000 targets over 721 samples needs about 7.2 TB"):
        sc.sample_targets(10**9, np.random.default_rng(0))
    assert time.perf_counter() - t0 < 2.0
