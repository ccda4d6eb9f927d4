"""Counter-based target sampling: every target a pure function of ``(seed, id)``.

:func:`trajopt_sat.targets.sample_targets` draws a whole set from one
sequential :class:`numpy.random.Generator`, so target 5,000,001 of a seed can
only be had by drawing the five million before it, all in memory at once.
This module draws the same law -- the prior's class shares, a road by length
and a uniform place on it, or a uniform cell of the class and a uniform place
in it, a uniform heading; the motion rules of :mod:`trajopt_sat.targets` --
with random numbers that depend only on ``(seed, target id, counter)``
(SplitMix64 streams, the same mixer as the evaluator's common random
numbers). So:

* any range of ids can be drawn on its own, in any order, on any machine:
  a 10-million-target Monte Carlo is drawn and scored block by block in
  bounded memory (:mod:`trajopt_sat.streaming`), and the blocks can be Dask
  tasks, with every target identical to the one an unsplit draw gives;
* the draws of one target do not depend on how many other targets there are.

Each target's stream is consumed in order: class, then (road) road, arc
position and direction or (off-road) cell and place in it, then heading; then,
step by step, one number per new heading an off-road target has to try when
its next step would leave the region or its terrain (at most ``max_retries``
per step, after which it stays put for the step -- the rule of
:func:`~trajopt_sat.targets.sample_targets`).

The kernel is compiled with numba (``cache=True``; the first call in a new
environment compiles it, a few seconds): the motion is a loop over steps in
which each target's next move depends on its own last, which NumPy can only
run as ~20 whole-array passes per step, each reading and writing every
target; compiled, each target's state stays in registers. Targets run in
tiles of :data:`_TILE` per thread across the machine's cores (``prange``);
since no target's draws depend on another's, the result does not depend on
the number of threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from .targets import ROAD, Motion, Prior, TargetSet
from .world import TERRAIN_NAMES, World

__all__ = ["sample_targets_counter", "stream_key"]

_TILE = 1024
#: a domain tag mixed into the seed, so the targets' streams are not the looks' streams of the same seed
_DOMAIN = 0x7461726765747321  # "targets!"


@njit(cache=True, inline="always")
def _mix(z):
    # constants are written in the functions: numba may type a module-level np.uint64 as a signed integer
    z = np.uint64(z)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _gamma():
    return np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True, inline="always")
def _uniform(base, counter):
    """The ``counter``-th Uniform[0, 1) number of the stream ``base``."""
    z = _mix(np.uint64(base) + (np.uint64(counter) + np.uint64(1)) * _gamma())
    return np.float64(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def stream_key(seed: int) -> np.uint64:
    """The 64-bit key of a seed's target streams (the seed mixed with this module's domain tag)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return np.uint64(_mix(np.uint64(((int(seed) ^ _DOMAIN) + 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF)))


@njit(cache=True, inline="always")
def _pick(cum, u):
    """The first index i with u < cum[i] (cum ascending, cum[-1] ~ 1); the last one if none."""
    lo, hi = 0, cum.size - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if u < cum[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, inline="always")
def _road_xy(road_xy, road_s, v0, v1, s):
    """Point at arclength ``s`` on the polyline of vertices ``v0 .. v1-1`` (np.interp's rule)."""
    if s <= road_s[v0]:
        return road_xy[v0, 0], road_xy[v0, 1]
    if s >= road_s[v1 - 1]:
        return road_xy[v1 - 1, 0], road_xy[v1 - 1, 1]
    lo, hi = v0, v1 - 1  # road_s[lo] <= s < road_s[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if road_s[mid] <= s:
            lo = mid
        else:
            hi = mid
    d = road_s[hi] - road_s[lo]
    f = (s - road_s[lo]) / d if d > 0 else 0.0
    return (road_xy[lo, 0] + f * (road_xy[hi, 0] - road_xy[lo, 0]),
            road_xy[lo, 1] + f * (road_xy[hi, 1] - road_xy[lo, 1]))


@njit(cache=True, inline="always")
def _cell(x, y, inv, H, W):
    i = np.int64(y * inv)
    j = np.int64(x * inv)
    i = min(max(i, 0), H - 1)
    j = min(max(j, 0), W - 1)
    return i * W + j


@njit(cache=True, parallel=True, nogil=True)
def _start(key, ids, dt, cls_cum, cls_road, cls_speed, cls_code, cells, cell_start, cell_cum, cls_weighted,
           road_cum, road_len,
           road_xy, road_s, road_v, terrain, H, W, cell_size, P, T0, on_road, speeds, cls_out,
           base, x, y, cx, sy, step, home, road, rs, rdir, kind):
    """Each target's start: class, place, heading (counters 0-4 of its stream); state into the arrays."""
    inv = 1.0 / cell_size
    for i in prange(ids.size):
        bq = _mix(np.uint64(key) ^ _mix(np.uint64(ids[i]) + _gamma()))
        base[i] = bq
        c = _pick(cls_cum, _uniform(bq, np.uint64(0)))
        cls_out[i] = c
        sp = cls_speed[c]
        speeds[i] = sp
        step[i] = sp * dt
        h = 2.0 * np.pi * _uniform(bq, np.uint64(4))
        cx[i] = np.cos(h)
        sy[i] = np.sin(h)
        if cls_road[c]:
            on_road[i] = True
            r = _pick(road_cum, _uniform(bq, np.uint64(1)))
            road[i] = r
            rs[i] = _uniform(bq, np.uint64(2)) * road_len[r]
            rdir[i] = -1.0 if _uniform(bq, np.uint64(3)) < 0.5 else 1.0
            x[i], y[i] = _road_xy(road_xy, road_s, road_v[r], road_v[r + 1], rs[i])
            home[i] = -1
            kind[i] = 1 if sp > 0 else 2  # 0 off-road moving, 1 road moving, 2 stationary
        else:
            on_road[i] = False
            s0, s1 = cell_start[c], cell_start[c + 1]
            nc = s1 - s0
            u = _uniform(bq, np.uint64(1))
            if cls_weighted[c]:  # a cell by its weight (the prior's cell weights, cumulated within the class)
                pick = _pick(cell_cum[s0:s1], u)
            else:
                pick = min(np.int64(u * nc), nc - 1)
            cell = cells[s0 + pick]
            ci = cell // W
            cj = cell - ci * W
            x[i] = (cj + _uniform(bq, np.uint64(2))) * cell_size
            y[i] = (ci + _uniform(bq, np.uint64(3))) * cell_size
            road[i] = 0
            home[i] = cls_code[c]
            kind[i] = 0 if sp > 0 else 2
        P[0, i, 0] = np.float32(x[i])
        P[0, i, 1] = np.float32(y[i])
        T0[i] = terrain[_cell(x[i], y[i], inv, H, W)]


@njit(cache=True, inline="always")
def _safe_steps(x, y, cx, sy, step, inv, cell_size, H, W):
    """Steps a straight mover surely stays in its cell: one fewer than its line needs to reach an edge.

    Within them the next position is in the same cell, so the region and
    terrain test would pass: skipping it changes nothing. The rounding of the
    repeated additions is covered by counting each step one ulp (of the
    region's extent) longer, the room two ulps shorter, and one step of margin.
    """
    if step <= 0.0:
        return np.int64(1) << np.int64(40)
    c = _cell(x, y, inv, H, W)
    i = c // W
    j = c - i * W
    t = np.inf
    dx = step * cx
    dy = step * sy
    # each addition may round by up to one ulp of the coordinates: count every step one ulp longer and
    # the room two ulps shorter, so a step of a few ulps along an axis is not under-counted
    u = np.spacing(max(W, H) * cell_size)
    if dx > 0.0:
        t = min(t, ((j + 1) * cell_size - x - 2 * u) / (dx + u))
    elif dx < 0.0:
        t = min(t, (x - j * cell_size - 2 * u) / (u - dx))
    if dy > 0.0:
        t = min(t, ((i + 1) * cell_size - y - 2 * u) / (dy + u))
    elif dy < 0.0:
        t = min(t, (y - i * cell_size - 2 * u) / (u - dy))
    if t < 0.0:
        return np.int64(0)
    if not t < 1e12:
        return np.int64(1) << np.int64(40)
    return max(np.int64(0), np.int64(np.floor(t)) - np.int64(1))


@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _move(K, road_len, road_xy, road_s, road_v, terrain, H, W, cell_size, max_retries, P, T,
          base, x, y, cx, sy, step, home, road, rs, rdir, kind):
    """Steps 1..K-1 of every target, tile by tile (a tile's rows of P stay in cache); T only for road targets.

    An off-road mover tests the region and its terrain only where its next
    step may leave its cell (:func:`_safe_steps`); elsewhere the test would
    pass, so the result is that of testing every step.
    """
    n = x.size
    inv = 1.0 / cell_size
    xmax = W * cell_size
    ymax = H * cell_size
    n_tiles = (n + _TILE - 1) // _TILE
    for t in prange(n_tiles):
        a = t * _TILE
        b = min(n, a + _TILE)
        ctr = np.full(b - a, np.uint64(5))  # the stream's next counter after the start's 0-4
        safe = np.zeros(b - a, dtype=np.int64)
        for k in range(1, K):
            for i in range(a, b):
                kq = kind[i]
                if kq == 0:
                    nx = x[i] + step[i] * cx[i]
                    ny = y[i] + step[i] * sy[i]
                    if safe[i - a] > 0:
                        safe[i - a] -= 1
                        x[i] = nx
                        y[i] = ny
                    else:
                        ok = (nx >= 0) and (nx < xmax) and (ny >= 0) and (ny < ymax) and \
                            terrain[_cell(nx, ny, inv, H, W)] == home[i]
                        tries = 0
                        while not ok and tries < max_retries:
                            h = 2.0 * np.pi * _uniform(base[i], ctr[i - a])
                            ctr[i - a] += np.uint64(1)
                            tries += 1
                            cx[i] = np.cos(h)
                            sy[i] = np.sin(h)
                            nx = x[i] + step[i] * cx[i]
                            ny = y[i] + step[i] * sy[i]
                            ok = (nx >= 0) and (nx < xmax) and (ny >= 0) and (ny < ymax) and \
                                terrain[_cell(nx, ny, inv, H, W)] == home[i]
                        if ok:
                            x[i] = nx
                            y[i] = ny
                        safe[i - a] = _safe_steps(x[i], y[i], cx[i], sy[i], step[i], inv, cell_size, H, W)
                elif kq == 1:
                    r = road[i]
                    L = road_len[r]
                    s = rs[i] + rdir[i] * step[i]
                    if s > L:
                        s = 2 * L - s
                        rdir[i] = -rdir[i]
                    elif s < 0:
                        s = -s
                        rdir[i] = -rdir[i]
                    rs[i] = s
                    x[i], y[i] = _road_xy(road_xy, road_s, road_v[r], road_v[r + 1], s)
                    T[k, i] = terrain[_cell(x[i], y[i], inv, H, W)]
                P[k, i, 0] = np.float32(x[i])
                P[k, i, 1] = np.float32(y[i])


def _cell_weights(prior: Prior, world: World, classes, cell_lists) -> tuple[np.ndarray, np.ndarray]:
    """Per cell of ``cell_lists``, its class's cumulative normalised weight (0 where uniform); per class, a flag."""
    cum, flags = [], []
    for c, cells in zip(classes, cell_lists):
        w = None if c == ROAD else prior.cell_weights(world, c)
        flags.append(w is not None)
        cum.append(np.zeros(cells.size) if w is None else np.cumsum(w) / w.sum())
    return (np.concatenate(cum) if cum else np.zeros(0)), np.array(flags, dtype=bool)


def sample_targets_counter(
    world: World,
    ids: np.ndarray,
    times: np.ndarray,
    seed: int,
    *,
    prior: Prior | None = None,
    motion: Motion | None = None,
    max_retries: int = 8,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> TargetSet:
    """The targets ``ids`` of ``seed``, drawn from ``prior`` and moved over ``times`` (module docstring).

    ids : (N,) distinct non-negative integers (< 2**40: the evaluator's
    common random numbers key a look by id, step and UAV); the target with id
    ``i`` is the same whatever other ids are drawn with it. ``times`` : (K,)
    uniform grid, s. Returns a :class:`~trajopt_sat.targets.TargetSet` in
    the order of ``ids``. ``out`` : ``(positions (K, N, 2) float32, terrain
    (K, N) int8)`` C-contiguous arrays to draw into (reused buffers: the set
    returned holds them, so reuse them only once it is no longer needed).
    """
    ids = np.asarray(ids)
    if ids.ndim != 1 or ids.size < 1 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"ids must be a non-empty 1-D array of integers, got shape {ids.shape} dtype {ids.dtype}")
    if ids.min() < 0 or ids.max() >= 2 ** 40:
        raise ValueError(f"ids must lie in [0, 2**40), got range [{ids.min()}, {ids.max()}]")
    key = stream_key(seed)
    prior = prior or Prior()
    motion = motion or Motion()
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.size < 1 or not np.all(np.isfinite(times)):
        raise ValueError(f"times must be a non-empty 1-D array of finite numbers, got shape {times.shape}")
    dt = float(times[1] - times[0]) if times.size > 1 else 0.0
    if isinstance(max_retries, bool) or int(max_retries) != max_retries or max_retries < 0:
        raise ValueError(f"max_retries must be a non-negative integer, got {max_retries!r}")
    shares = prior.effective_shares(world)
    classes = tuple(shares)
    cum = np.cumsum([shares[c] for c in classes])
    masks = prior.class_masks(world)
    is_road = np.array([c == ROAD for c in classes])
    speed = np.array([motion.speed(c) for c in classes], dtype=float)
    code = np.array([-1 if c == ROAD else TERRAIN_NAMES[c] for c in classes], dtype=np.int64)
    cell_lists = [np.zeros(0, np.int64) if c == ROAD else np.flatnonzero(masks[c].ravel()) for c in classes]
    cell_start = np.concatenate([[0], np.cumsum([c.size for c in cell_lists])]).astype(np.int64)
    cells = np.concatenate(cell_lists).astype(np.int64) if cell_lists else np.zeros(0, np.int64)
    cell_cum, cls_weighted = _cell_weights(prior, world, classes, cell_lists)
    if world.roads:
        L = np.asarray(world.road_lengths, dtype=float)
        road_cum = np.cumsum(L / L.sum())
        road_xy = np.concatenate([np.asarray(r, dtype=float) for r in world.roads])
        road_s = np.concatenate([world.road_arclength(r) for r in range(len(world.roads))])
        road_v = np.concatenate([[0], np.cumsum([len(r) for r in world.roads])]).astype(np.int64)
    else:
        L = np.ones(1)
        road_cum = np.ones(1)
        road_xy = np.zeros((1, 2))
        road_s = np.zeros(1)
        road_v = np.zeros(2, np.int64)
    N, K = ids.size, times.size
    if out is None:
        P = np.empty((K, N, 2), dtype=np.float32)
        T = np.empty((K, N), dtype=np.int8)
    else:
        P, T = out
        for name, a, shape, dtype in (("positions", P, (K, N, 2), np.float32), ("terrain", T, (K, N), np.int8)):
            if not isinstance(a, np.ndarray) or a.shape != shape or a.dtype != dtype or not a.flags.c_contiguous:
                raise ValueError(f"out {name} must be a C-contiguous {np.dtype(dtype).name} array of shape {shape}, "
                                 f"got {getattr(a, 'dtype', type(a).__name__)} {getattr(a, 'shape', '')}")
    on_road = np.empty(N, dtype=bool)
    speeds = np.empty(N)
    cls = np.empty(N, dtype=np.int8)
    H, W = world.shape
    terrain = np.ascontiguousarray(world.terrain.ravel())
    T0 = np.empty(N, dtype=np.int8)
    state = (np.empty(N, np.uint64), np.empty(N), np.empty(N), np.empty(N), np.empty(N), np.empty(N),
             np.empty(N, np.int64), np.empty(N, np.int64), np.empty(N), np.empty(N), np.empty(N, np.int64))
    _start(key, ids.astype(np.int64), dt, cum, is_road, speed, code, cells, cell_start, cell_cum, cls_weighted,
           road_cum, L,
           road_xy, road_s, road_v, terrain, H, W, float(world.cell_size), P, T0, on_road, speeds, cls, *state)
    T[:] = T0  # an off-road or a stationary target keeps its terrain; the road targets' rows follow their road
    if K > 1:
        _move(K, L, road_xy, road_s, road_v, terrain, H, W, float(world.cell_size), int(max_retries), P, T, *state)
    return TargetSet(times=times, positions=P, terrain=T, on_road=on_road, ids=ids.astype(np.int64), speeds=speeds,
                     classes=classes, class_index=cls)
