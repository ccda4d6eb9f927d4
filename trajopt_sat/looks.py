"""The look model: which UAV sees which target at which sample, and what it measures.

At every sample each live UAV *looks*. A target at horizontal distance ``d``
from the UAV is in view when the sensor says so for the UAV's height above
the terrain under the target, ``dalt = altitude - terrain altitude``
(:meth:`~trajopt_sat.sensors.Sensor.visible`, eq. 3.4 for the camera). A look
at a target in view detects it when its *common random number*
:func:`look_uniforms` ``(seed, target id, step, UAV)`` is below the sensor's
P_D (eq. 3.5-3.6, by the target's terrain and road flag), and the detection
measures the position with standard deviation
:meth:`~trajopt_sat.sensors.Sensor.sigma` ``(dalt)`` per axis.

The uniform of a look depends only on those four numbers, so every plan
scored with the same seed and targets sees the same draws (particle
comparisons are not noise), and the evaluator scoring the paths a mission
flew against its true targets sees exactly the detections the mission saw.

Two searches feed the same test :func:`detect`: :func:`find_looks`, the
evaluator's compiled search over many candidate plans and all steps
(targets far from a path are never tested), and the mission truth's search
at one sample (:class:`trajopt_sat.mission.truth.Truth`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .scenario import Scenario
from .targets import TargetSet
from .world import World

__all__ = ["detect", "find_looks", "look_uniforms", "check_look_keys", "MAX_UAVS", "MAX_STEPS", "MAX_TARGET_ID"]


# ---------------------------------------------------------------------------
# common random numbers


def _splitmix64(x: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        z = x + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))


#: the common random numbers key a look by 40 bits of target id, 20 of step and 4 of UAV index
MAX_UAVS = 16
MAX_STEPS = 2 ** 20
MAX_TARGET_ID = 2 ** 40


def check_look_keys(n_uavs: int, n_steps: int) -> None:
    """Refuse a team or a grid the look keys cannot tell apart (:data:`MAX_UAVS` UAVs, :data:`MAX_STEPS` steps)."""
    if n_uavs > MAX_UAVS:
        raise ValueError(f"a team of {n_uavs} UAVs: the evaluator's common random numbers tell at most "
                         f"{MAX_UAVS} UAVs apart (score a larger fleet as teams of at most {MAX_UAVS})")
    if n_steps > MAX_STEPS:
        raise ValueError(f"{n_steps} steps: the evaluator's common random numbers tell at most {MAX_STEPS:,} "
                         "steps apart (use a longer look period or a shorter mission)")


def look_uniforms(seed: int, target_id: np.ndarray, step: np.ndarray, uav: np.ndarray) -> np.ndarray:
    """Uniform(0, 1) numbers that depend only on (seed, target id, step, UAV index).

    Ids below :data:`MAX_TARGET_ID`, steps below :data:`MAX_STEPS`, UAV
    indices below :data:`MAX_UAVS` (:func:`check_look_keys`): the key packs
    them into 64 bits without overlap.
    """
    key = (np.asarray(target_id, dtype=np.uint64) << np.uint64(24)) | (
        np.asarray(step, dtype=np.uint64) << np.uint64(4)) | np.asarray(uav, dtype=np.uint64)
    s = _splitmix64(np.array([int(seed) & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64))[0]
    z = _splitmix64(key ^ s)
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


# ---------------------------------------------------------------------------
# the footprint test and the detection draws


def detect(sensor, world: World, targets: TargetSet, seed: int, n: np.ndarray, k: np.ndarray, u: np.ndarray,
           d2: np.ndarray, uav_altitude: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which of the candidate looks detect their target, and the measurement sigma of each.

    n, k, u : (M,) int target index, step and UAV index of each candidate;
    d2 : (M,) squared horizontal UAV-target distance, m²; uav_altitude : the
    UAV's altitude above sea level, m, per candidate (M,) or one for all.
    ``sensor`` is any :class:`~trajopt_sat.sensors.Sensor`.

    Returns ``hit`` (H,) int, the indices into the candidates of the looks
    that detect (ascending), and ``sigma`` (H,) m, their position noise per
    axis (module docstring).
    """
    dalt = uav_altitude - world.altitude.ravel()[world.flat_index(targets.positions[k, n].astype(float))]
    idx = np.flatnonzero(sensor.visible(np.sqrt(d2), dalt))
    if idx.size == 0:
        return idx, np.zeros(0)
    n, k, u, dalt = n[idx], k[idx], u[idx], dalt[idx]
    pd = sensor.detection_probability(targets.terrain[k, n], targets.on_road[n])
    draw = look_uniforms(seed, targets.ids[n], k, u) < pd
    return idx[draw], sensor.sigma(dalt[draw])


# ---------------------------------------------------------------------------
# the evaluator's search


@njit(cache=True, inline="always")
def _near(sx, sy, start, ux, uy, x0, y0, cell, nx, ny, r2, p, k, sn, ob, ok_, on, od, m):
    """The targets of the binned step within ``sqrt(r2)`` of (ux, uy): their count, written at ``m`` on
    (``m < 0``: counted only)."""
    cx = min(max(int(np.floor((ux - x0) / cell)), 0), nx - 1)
    cy = min(max(int(np.floor((uy - y0) / cell)), 0), ny - 1)
    h = 0
    for yy in range(max(cy - 1, 0), min(cy + 2, ny)):
        for xx in range(max(cx - 1, 0), min(cx + 2, nx)):
            c = yy * nx + xx
            for i in range(start[c], start[c + 1]):
                d2 = (sx[i] - ux) ** 2 + (sy[i] - uy) ** 2
                if d2 < r2:
                    if m >= 0:
                        ob[m + h] = p
                        ok_[m + h] = k
                        on[m + h] = sn[i]
                        od[m + h] = d2
                    h += 1
    return h


@njit(cache=True)
def _still(tpos):
    """Whether every target is at its step-0 position at every step (without a (K, N, 2) temporary)."""
    for k in range(1, tpos.shape[0]):
        for n in range(tpos.shape[1]):
            if tpos[k, n, 0] != tpos[0, n, 0] or tpos[k, n, 1] != tpos[0, n, 1]:
                return False
    return True


@njit(cache=True)
def _bin(tpos, k, sel, nsel, lox, loy, hix, hiy, x0, y0, cell, nx, ny, start, fill, tc, sn, sx, sy):
    """Counting sort by cell of the targets ``sel[:nsel]`` (ascending) at step ``k`` inside the box: cell
    ``c`` holds entries ``start[c]:start[c + 1]`` of ``sn`` (target index), ``sx``, ``sy`` (its position as
    float64)."""
    nc = nx * ny
    start[:] = 0
    for j in range(nsel):
        n = sel[j]
        x = np.float64(tpos[k, n, 0])
        y = np.float64(tpos[k, n, 1])
        if x < lox or x > hix or y < loy or y > hiy:
            tc[j] = -1
            continue
        cx = min(max(int(np.floor((x - x0) / cell)), 0), nx - 1)
        cy = min(max(int(np.floor((y - y0) / cell)), 0), ny - 1)
        c = cy * nx + cx
        tc[j] = c
        start[c + 1] += 1
    for c in range(nc):
        start[c + 1] += start[c]
        fill[c] = start[c]
    for j in range(nsel):
        c = tc[j]
        if c >= 0:
            n = sel[j]
            i = fill[c]
            sn[i] = n
            sx[i] = np.float64(tpos[k, n, 0])
            sy[i] = np.float64(tpos[k, n, 1])
            fill[c] = i + 1


@njit(cache=True)
def _grow(ob, ok_, on, od, m, cap):
    """The candidate arrays with room for ``cap`` entries, the first ``m`` kept."""
    ob2 = np.empty(cap, np.int32)
    ok2 = np.empty(cap, np.int32)
    on2 = np.empty(cap, np.int32)
    od2 = np.empty(cap, np.float64)
    ob2[:m] = ob[:m]
    ok2[:m] = ok_[:m]
    on2[:m] = on[:m]
    od2[:m] = od[:m]
    return ob2, ok2, on2, od2


@njit(cache=True, inline="always")
def _direct(tpos, k, sel, nsel, ux, uy, r2, p, ob, ok_, on, od, m):
    """The targets ``sel[:nsel]`` within ``sqrt(r2)`` of (ux, uy) at step ``k``, tested one by one: their
    count, written at ``m`` on (``m < 0``: counted only)."""
    h = 0
    for j in range(nsel):
        n = sel[j]
        d2 = (np.float64(tpos[k, n, 0]) - ux) ** 2 + (np.float64(tpos[k, n, 1]) - uy) ** 2
        if d2 < r2:
            if m >= 0:
                ob[m + h] = p
                ok_[m + h] = k
                on[m + h] = n
                od[m + h] = d2
            h += 1
    return h


@njit(cache=True, inline="always")
def _query(direct, tpos, k, sel, nsel, sx, sy, start, sn, ux, uy, x0, y0, cell, nx, ny, r2, p, ob, ok_, on, od, m):
    """The candidates of one UAV position at step ``k``: tested one by one (``direct``) or through the
    step's bins; their count, written at ``m`` on (``m < 0``: counted only)."""
    if direct:
        return _direct(tpos, k, sel, nsel, ux, uy, r2, p, ob, ok_, on, od, m)
    return _near(sx, sy, start, ux, uy, x0, y0, cell, nx, ny, r2, p, k, sn, ob, ok_, on, od, m)


@njit(cache=True)
def _candidates(uav, alive, tpos, r_max, x0, y0, cell, nx, ny, static, tspeed, dt, nb):
    """Every (path, step, target) with the target within ``r_max`` of the UAV: ``(bu, k, n, d2)``.

    uav (P, K, 2) float64 (P = B*U paths), alive (P,) first step each path no
    longer looks, tpos (K, N, 2) float32, tspeed (N,) m/s, dt the step (s).
    The steps go in blocks of ``nb``: per block the targets that can come
    within ``r_max`` of a live path in it (their block-start position inside
    the paths' box grown by ``r_max`` and the target's own reach in the
    block); per step those inside the live paths' box (grown by ``r_max``)
    are binned into square cells of side ``cell >= r_max`` (indices clamped
    to the grid, which keeps neighbours neighbours) and copied in cell order;
    each live path's position tests the 3 x 3 cells around its own. Ordered
    by step, then path, then cell, then target index. ``d2`` is computed as
    the NumPy search did, from the float32 positions cast to float64.
    ``static``: every target is at the same position at every step, so all of
    them are binned once, at step 0. With at most 8 paths nothing is binned:
    each path tests the block's targets one by one (ordered by step, path,
    target index).
    """
    P, K = uav.shape[0], uav.shape[1]
    N = tpos.shape[1]
    nc = nx * ny
    start = np.zeros(nc + 1, np.int64)
    fill = np.zeros(nc, np.int64)
    tc = np.empty(N, np.int64)
    sn = np.empty(N, np.int64)
    sx = np.empty(N, np.float64)
    sy = np.empty(N, np.float64)
    sel = np.arange(N)
    nsel = N
    cap = 1024
    ob = np.empty(cap, np.int32)
    ok_ = np.empty(cap, np.int32)
    on = np.empty(cap, np.int32)
    od = np.empty(cap, np.float64)
    m = 0
    r2 = r_max * r_max
    direct = P <= 8  # few paths: test each of the block's targets against each path, no binning
    for k0 in range(0, K, nb):
        k1 = min(K, k0 + nb)
        bx0, by0, bx1, by1 = np.inf, np.inf, -np.inf, -np.inf
        for p in range(P):
            for k in range(k0, min(k1, alive[p])):
                bx0 = min(bx0, uav[p, k, 0])
                bx1 = max(bx1, uav[p, k, 0])
                by0 = min(by0, uav[p, k, 1])
                by1 = max(by1, uav[p, k, 1])
        if bx0 > bx1:
            break  # no live path from this block on (alive only falls)
        if direct or not static:
            nsel = 0
            for n in range(N):
                g = r_max + tspeed[n] * dt * (k1 - k0) + 1.0
                x = np.float64(tpos[k0, n, 0])
                y = np.float64(tpos[k0, n, 1])
                if bx0 - g <= x <= bx1 + g and by0 - g <= y <= by1 + g:
                    sel[nsel] = n
                    nsel += 1
        for k in range(k0, k1):
            lox, loy, hix, hiy = np.inf, np.inf, -np.inf, -np.inf
            for p in range(P):
                if alive[p] > k:
                    lox = min(lox, uav[p, k, 0])
                    hix = max(hix, uav[p, k, 0])
                    loy = min(loy, uav[p, k, 1])
                    hiy = max(hiy, uav[p, k, 1])
            if lox > hix:
                break
            if not direct:  # (direct: nothing binned, each position tests the block's targets)
                if not static:  # the block's targets that can be near a live path at step k
                    _bin(tpos, k, sel, nsel, lox - r_max, loy - r_max, hix + r_max, hiy + r_max, x0, y0, cell,
                         nx, ny, start, fill, tc, sn, sx, sy)
                elif k == 0:  # every target, once
                    _bin(tpos, 0, sel, N, -np.inf, -np.inf, np.inf, np.inf, x0, y0, cell, nx, ny, start, fill,
                         tc, sn, sx, sy)
            # two passes over the step's queries: count the hits, make room, then write them
            hits = 0
            for p in range(P):
                if alive[p] > k:
                    hits += _query(direct, tpos, k, sel, nsel, sx, sy, start, sn, uav[p, k, 0], uav[p, k, 1], x0,
                                   y0, cell, nx, ny, r2, p, ob, ok_, on, od, -1)
            if m + hits > cap:
                cap = max(2 * cap, m + hits)
                ob, ok_, on, od = _grow(ob, ok_, on, od, m, cap)
            for p in range(P):
                if alive[p] > k:
                    m += _query(direct, tpos, k, sel, nsel, sx, sy, start, sn, uav[p, k, 0], uav[p, k, 1], x0, y0,
                                cell, nx, ny, r2, p, ob, ok_, on, od, m)
    return ob[:m], ok_[:m], on[:m], od[:m]


#: candidates passed to :func:`detect` at a time
_DETECT_CHUNK = 1 << 18


def find_looks(positions: np.ndarray, alive_until: np.ndarray, scenario: Scenario, targets: TargetSet, seed: int):
    """Every detecting look of B candidate team plans.

    positions : (B, U, K, 2) m; alive_until : (B, U) first step each UAV no
    longer looks. The candidates -- a live UAV within the sensor's largest
    detection range of a target -- come from a compiled search
    (:func:`_candidates`: per 5-minute block the targets that can reach a live
    path; with more than 8 paths those binned per step into cells of that
    range, each UAV position testing the 3 x 3 cells around it), so the work
    is the number of targets near the paths, not of the targets in the paths'
    bounding boxes; :func:`detect` then applies the footprint and the draws,
    in chunks of :data:`_DETECT_CHUNK` candidates. Looks at the same
    (plan, target, step) come in ascending UAV order, so fusing them sums in
    the same order whatever the search.

    Returns arrays (plan b, UAV u, step k, target n, inverse variance
    1/sigma², 1/m²), one entry per detecting look.
    """
    B, U, K, _ = positions.shape
    check_look_keys(U, K)
    if targets.n and int(targets.ids.max()) >= MAX_TARGET_ID:
        raise ValueError(f"target ids must be below 2**40 (the look keys' 40 bits), got {int(targets.ids.max())}")
    e = np.zeros(0, dtype=np.int64)
    if targets.n == 0 or K == 0 or B * U == 0:
        return e, e, e, e, np.zeros(0)
    world = scenario.world
    r_max = float(scenario.max_detection_range())
    x0, x1, y0, y1 = scenario.bounds
    # cells no smaller than r_max (a hair larger, so rounding in the cell index never hides a neighbour), and
    # at most 256 x 256 of them (a grid cleared at every step; a short range only makes the cells hold more)
    cell = max(r_max * (1.0 + 1e-9) + 1e-6, max(x1 - x0, y1 - y0) / 256.0)
    nx = max(1, int(math.ceil((x1 - x0) / cell)))
    ny = max(1, int(math.ceil((y1 - y0) / cell)))
    uav = np.ascontiguousarray(positions.reshape(B * U, K, 2), dtype=np.float64)
    alive = np.ascontiguousarray(alive_until.reshape(B * U), dtype=np.int64)
    tpos = targets.positions  # float32 as sampled: cast to float64 per distance, as the NumPy search did
    if tpos.dtype != np.float32 or not tpos.dtype.isnative:
        tpos = tpos.astype(np.float64)  # any other dtype: the values the NumPy search used
    tpos = np.ascontiguousarray(tpos)
    # stationary targets (the lost hiker) are binned once
    static = bool(np.all(targets.speeds == 0)) and _still(tpos)
    speeds = np.ascontiguousarray(targets.speeds, dtype=np.float64)
    nb = max(1, int(round(300.0 / scenario.dt)))  # blocks of 5 min
    bu, k, n, d2 = _candidates(uav, alive, tpos, r_max, float(x0), float(y0), float(cell), nx, ny, static,
                               speeds, float(scenario.dt), nb)
    if bu.size == 0:
        return e, e, e, e, np.zeros(0)
    u = bu % U
    hits, sigs = [], []
    for c0 in range(0, bu.size, _DETECT_CHUNK):  # in chunks: detect's work arrays stay small
        c = slice(c0, c0 + _DETECT_CHUNK)
        hit, sig = detect(scenario.sensor, world, targets, seed, n[c], k[c], u[c], d2[c], scenario.team.altitudes[u[c]])
        hits.append(hit + c0)
        sigs.append(sig)
    hit, sig = np.concatenate(hits), np.concatenate(sigs)
    return ((bu[hit] // U).astype(np.int64), u[hit].astype(np.int64), k[hit].astype(np.int64),
            n[hit].astype(np.int64), 1.0 / (sig * sig))
