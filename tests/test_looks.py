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


def _sorted(p, k, n, d2):
    o = np.lexsort((n, k, p))
    return p[o], k[o], n[o], d2[o]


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
    ref = _sorted(*dense_reference(uav, alive, tpos, r))
    assert ref[0].size > 500  # not vacuous
    for cell, nb in ((r * (1 + 1e-9) + 1e-6, 1), (r * (1 + 1e-9) + 1e-6, 7), (1.7 * r, 30), (r * 1.001, 100)):
        nx = ny = int(np.ceil(side / cell))
        got = _sorted(*_candidates(uav, alive, tpos, r, x0, y0, cell, nx, ny, False, speed, dt, nb))
        for a, b in zip(got, ref):
            assert np.array_equal(a, b)  # the same looks, and d2 to the bit
    # stationary targets, binned once
    still = np.repeat(tpos[:1], K, axis=0)
    nx = ny = int(np.ceil(side / r))
    got = _sorted(*_candidates(uav, alive, still, r, x0, y0, r * 1.0001, nx, ny, True, np.zeros(N), dt, 7))
    ref = _sorted(*dense_reference(uav, alive, still, r))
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
    assert two.g1[0, 0] == pytest.approx(score_batch(pos, sc, ts, seed=3).g1[0, 0], rel=1e-12)


def test_stationary_sets_are_recognised():
    from trajopt_sat.looks import _still

    p = np.repeat(np.random.default_rng(1).uniform(0, 1e4, (1, 50, 2)).astype(np.float32), 12, axis=0)
    assert _still(p)
    p[11, 49, 1] += 0.5  # one target moves at the last step
    assert not _still(p)
