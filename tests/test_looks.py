"""The evaluator's candidate search (trajopt_sat.looks) against a dense reference."""

from __future__ import annotations

import numpy as np
import pytest

from trajopt_sat.evaluation import kill_steps, score_batch
from trajopt_sat.looks import _candidates, find_looks


def dense_reference(uav, alive, tpos, r_max):
    """Every (path, step, target) with d2 < r_max**2 and the path alive, by one dense NumPy pass."""
    d2 = ((tpos[None, :, :, 0].astype(float) - uav[:, :, None, 0]) ** 2
          + (tpos[None, :, :, 1].astype(float) - uav[:, :, None, 1]) ** 2)  # (P, K, N)
    live = np.arange(uav.shape[1])[None, :] < alive[:, None]
    p, k, n = np.nonzero((d2 < r_max * r_max) & live[:, :, None])
    return p, k, n, d2[p, k, n]


def _sorted(arrays, keys=3):
    """``arrays`` in one canonical order: sorted by the first ``keys`` of them (first one first)."""
    o = np.lexsort(tuple(np.asarray(a) for a in arrays[:keys][::-1]))
    return tuple(np.asarray(a)[o] for a in arrays)


@pytest.mark.parametrize("seed, P", [(0, 3), (1, 12), (2, 12)])
def test_grid_search_equals_dense_search(seed, P):
    """Up to 8 paths the block's targets are tested one by one, beyond that through the grid."""
    rng = np.random.default_rng(seed)
    K, N, r, dt = 40, 400, 2500.0, 10.0
    x0, y0, side = 0.0, 0.0, 40_000.0
    # paths and targets partly outside the grid (clamped cells), targets starting near the paths and moving
    # at their own speeds (up to 40 m/s, some stationary)
    uav = np.cumsum(rng.normal(0, 600, (P, K, 2)), axis=1) + rng.uniform(-10_000, side + 10_000, (P, 1, 2))
    speed = rng.uniform(0, 40, N) * (rng.random(N) < 0.8)
    ang = rng.uniform(0, 2 * np.pi, N)
    p0 = uav[rng.integers(0, P, N), rng.integers(0, K, N)] + rng.normal(0, 3000, (N, 2))
    steps = dt * np.arange(K)[:, None, None]
    tpos = (p0[None] + steps * (speed[:, None] * np.c_[np.cos(ang), np.sin(ang)])[None]).astype(np.float32)
    alive = rng.integers(0, K + 1, P).astype(np.int64)
    alive[0] = K
    ref = _sorted(dense_reference(uav, alive, tpos, r))
    assert ref[0].size > 500  # not vacuous
    for cell, nb in ((r * (1 + 1e-9) + 1e-6, 1), (r * (1 + 1e-9) + 1e-6, 7), (1.7 * r, 30), (r * 1.001, 100)):
        nx = ny = int(np.ceil(side / cell))
        got = _sorted(_candidates(uav, alive, tpos, r, x0, y0, cell, nx, ny, False, speed, dt, nb))
        for a, b in zip(got, ref):
            assert np.array_equal(a, b)  # the same looks, and d2 to the bit
    # stationary targets, binned once
    still = np.repeat(tpos[:1], K, axis=0)
    nx = ny = int(np.ceil(side / r))
    got = _sorted(_candidates(uav, alive, still, r, x0, y0, r * 1.0001, nx, ny, True, np.zeros(N), dt, 7))
    ref = _sorted(dense_reference(uav, alive, still, r))
    assert ref[0].size > 500
    for a, b in zip(got, ref):
        assert np.array_equal(a, b)


def test_boundary_distances_are_found():
    """Targets at distances within a hair of r_max, across cell edges: the strict test d2 < r_max**2 decides."""
    r = 2000.0
    cell = r * (1 + 1e-9) + 1e-6
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    ux, uy = 3 * cell - 1e-7, 5 * cell + 1e-7  # the UAV a hair from a cell corner
    rad = np.concatenate([np.full(64, r * (1 - 1e-7)), np.full(64, r * (1 + 1e-7))])
    pts = np.c_[ux + rad * np.tile(np.cos(ang), 2), uy + rad * np.tile(np.sin(ang), 2)].astype(np.float32)
    uav = np.array([[[ux, uy]]])
    got = _candidates(uav, np.array([1]), pts[None], r, 0.0, 0.0, cell, 20, 20, False, np.zeros(len(pts)), 1.0, 1)
    ref = dense_reference(uav, np.array([1]), pts[None], r)
    assert np.array_equal(np.sort(got[2]), np.sort(ref[2]))
    assert 50 <= got[2].size <= 78  # the inner ring (rounded to float32) in, the outer ring out


def test_looks_at_one_step_come_in_uav_order(ch3_short):
    """Fused looks sum their inverse variances in UAV order, as before the grid search."""
    from dataclasses import replace

    from solvers.patterns import ladder_plan

    plan = ladder_plan(ch3_short)
    sc = ch3_short.with_vehicles(ch3_short.vehicles + (replace(ch3_short.vehicles[0], name="uav3"),))
    ts = sc.sample_targets(2000, 4)
    pos = np.concatenate([plan.positions, plan.positions[:1]])[None]  # three UAVs, the first and the third together
    ks, _ = kill_steps(pos, sc, ts.times)
    b, u, k, n, w = find_looks(pos, ks, sc, ts, 3)
    assert b.size > 100
    key = (b * ts.n + n) * sc.n_steps + k
    same = np.flatnonzero(key[1:] == key[:-1])
    assert same.size > 0  # two UAVs on one track see the same targets at the same steps
    assert np.all(u[same] < u[same + 1])
    # and the scores do not depend on how the plans are batched
    two = score_batch(np.concatenate([pos, pos[:, ::-1]]), sc, ts, seed=3)
    assert two.g1[0, 0] == score_batch(pos, sc, ts, seed=3).g1[0, 0]  # to the bit


def test_stationary_sets_are_recognised():
    from trajopt_sat.looks import _still

    p = np.repeat(np.random.default_rng(1).uniform(0, 1e4, (1, 50, 2)).astype(np.float32), 12, axis=0)
    assert _still(p)
    p[11, 49, 1] += 0.5  # one target moves at the last step
    assert not _still(p)


def _reference_looks(pos, alive, sc, ts, seed):
    """find_looks by a dense search: every candidate within the largest range, then the same detect()."""
    from trajopt_sat.looks import detect

    B, U, K, _ = pos.shape
    p, k, n, d2 = dense_reference(pos.reshape(B * U, K, 2), alive.reshape(-1), ts.positions,
                                  sc.max_detection_range())
    u = p % U
    hit, sig = detect(sc.sensor, sc.world, ts, seed, n, k, u, d2, sc.team.altitudes[u])
    return p[hit] // U, u[hit], k[hit], n[hit], 1.0 / sig ** 2


@pytest.mark.parametrize("B", [1, 4, 9])  # 2, 8 (one by one) and 18 paths (the grid)
@pytest.mark.parametrize("stationary", [False, True])
def test_find_looks_equals_dense_search(ch3_short, B, stationary):
    """The whole of find_looks (its grid, its stationary test, its detect chunks) against a dense search, with
    paths partly outside the region and some UAVs lost early; looks at one (plan, target, step) in UAV order."""
    from dataclasses import replace

    import trajopt_sat.looks as looks
    from solvers.patterns import ladder_plan

    sc = ch3_short
    ts = sc.sample_targets(8000, 6)
    if stationary:
        ts = replace(ts, positions=np.repeat(ts.positions[:1], sc.n_steps, axis=0),
                     terrain=np.repeat(ts.terrain[:1], sc.n_steps, axis=0), speeds=np.zeros(ts.n))
    rng = np.random.default_rng(B)
    base = ladder_plan(sc).positions
    pos = base[None] + np.cumsum(rng.normal(0, 400, (B,) + base.shape), axis=2)
    pos[0] = base
    pos[0, 1] = base[0]  # UAV 2 of plan 0 flies UAV 1's track: shared looks
    alive = np.full((B, base.shape[0]), sc.n_steps)
    alive[-1, 0] = 7 if B > 1 else sc.n_steps
    ref = _sorted(_reference_looks(pos, alive, sc, ts, 5), 4)
    assert ref[0].size > 100
    old_chunk = looks._DETECT_CHUNK
    try:
        for chunk in (old_chunk, 97):  # detect over one chunk and over many
            looks._DETECT_CHUNK = chunk
            got = looks.find_looks(pos, alive, sc, ts, 5)
            for a, r in zip(_sorted(got, 4), ref):
                assert np.array_equal(a, r)
    finally:
        looks._DETECT_CHUNK = old_chunk
    b, u, k, n, w = got
    key = (b * ts.n + n) * sc.n_steps + k
    o = np.argsort(key, kind="stable")
    same = np.flatnonzero(key[o][1:] == key[o][:-1])
    assert same.size > 0 and np.all(u[o][same] < u[o][same + 1])


def test_other_position_dtypes_give_the_same_looks(ch3_short):
    """Positions in float64, big-endian float32 or long double: the looks of the float32 set's values."""
    from dataclasses import replace

    from solvers.patterns import ladder_plan

    sc = ch3_short
    ts = sc.sample_targets(5000, 2)
    pos = ladder_plan(sc).positions[None]
    alive = np.full((1, pos.shape[1]), sc.n_steps)
    ref = _sorted(find_looks(pos, alive, sc, ts, 1), 4)
    assert ref[0].size > 50
    for dt in (np.float64, ">f4", np.longdouble):
        got = _sorted(find_looks(pos, alive, sc, replace(ts, positions=ts.positions.astype(dt)), 1), 4)
        for a, r in zip(got, ref):
            assert np.array_equal(a, r)


def test_nothing_to_find(ch3_short):
    from solvers.patterns import ladder_plan

    sc = ch3_short
    ts = sc.sample_targets(200, 3)
    pos = np.repeat(ladder_plan(sc).positions[None], 10, axis=0)
    dead = find_looks(pos, np.zeros((10, pos.shape[1]), dtype=np.int64), sc, ts, 1)  # every UAV lost at step 0
    assert all(x.size == 0 for x in dead)
