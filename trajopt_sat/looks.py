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
evaluator's blocked search over many candidate plans and all steps (targets
far from a path are never touched), and the mission truth's search at one
sample (:class:`trajopt_sat.mission.truth.Truth`).
"""

from __future__ import annotations

import numpy as np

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


def find_looks(positions: np.ndarray, alive_until: np.ndarray, scenario: Scenario, targets: TargetSet, seed: int,
               block_seconds: float = 300.0):
    """Every detecting look of B candidate team plans, by a blocked bounding-box search.

    positions : (B, U, K, 2) m; alive_until : (B, U) first step each UAV no
    longer looks. The steps are taken in blocks of ``block_seconds``; in each
    block only the targets inside a UAV path's bounding box (grown by the
    largest footprint radius and by how far the target can move in the
    block) are tested.

    Returns arrays (plan b, UAV u, step k, target n, inverse variance
    1/sigma², 1/m²), one entry per detecting look.
    """
    B, U, K, _ = positions.shape
    check_look_keys(U, K)
    if targets.n and int(targets.ids.max()) >= MAX_TARGET_ID:
        raise ValueError(f"target ids must be below 2**40 (the look keys' 40 bits), got {int(targets.ids.max())}")
    world = scenario.world
    sensor = scenario.sensor
    tpos = targets.positions
    alts = scenario.team.altitudes
    r_max = scenario.max_detection_range()
    # per-target slack: how far a target can move in one block
    dt = scenario.dt
    nb = max(1, int(round(block_seconds / dt)))
    tspeed = targets.speeds
    uav_flat = positions.reshape(B * U, K, 2)
    alive_flat = alive_until.reshape(B * U)
    out_b, out_u, out_k, out_n, out_w = [], [], [], [], []
    for k0 in range(0, K, nb):
        k1 = min(K, k0 + nb)
        seg = uav_flat[:, k0:k1]
        lo = seg.min(axis=1)  # (BU, 2)
        hi = seg.max(axis=1)
        slack = r_max + tspeed * dt * (k1 - k0) + 1.0  # (N,)
        p0 = tpos[k0]
        tx = p0[:, 0].astype(float)
        ty = p0[:, 1].astype(float)
        live = alive_flat > k0
        if not live.any():
            break
        bu_idx = np.flatnonzero(live)
        if bu_idx.size < 16:
            # few UAV paths: a dense box test over all targets is cheapest
            inbox = ((tx[None, :] >= lo[bu_idx, 0, None] - slack) & (tx[None, :] <= hi[bu_idx, 0, None] + slack)
                     & (ty[None, :] >= lo[bu_idx, 1, None] - slack) & (ty[None, :] <= hi[bu_idx, 1, None] + slack))
            pr, pn = np.nonzero(inbox)
        else:
            # many candidate plans: targets sorted by x, each UAV's x-range found by
            # bisection (a ragged gather), then the exact box test on the few in range
            order = np.argsort(tx, kind="stable")
            sx = tx[order]
            smax = float(slack.max())
            i0 = np.searchsorted(sx, lo[bu_idx, 0] - smax, side="left")
            i1 = np.searchsorted(sx, hi[bu_idx, 0] + smax, side="right")
            cnt = i1 - i0
            tot = int(cnt.sum())
            rows = np.repeat(np.arange(bu_idx.size), cnt)
            starts = np.repeat(i0 - (np.cumsum(cnt) - cnt), cnt)
            cn = order[starts + np.arange(tot)]
            sl = slack[cn]
            rb = bu_idx[rows]
            ok = ((tx[cn] >= lo[rb, 0] - sl) & (tx[cn] <= hi[rb, 0] + sl)
                  & (ty[cn] >= lo[rb, 1] - sl) & (ty[cn] <= hi[rb, 1] + sl))
            pr, pn = rows[ok], cn[ok]
        if pr.size == 0:
            continue
        pbu = bu_idx[pr]
        # distances over the block steps: (pairs, nb)
        tp = tpos[k0:k1][:, pn, :].astype(float)  # (nb, pairs, 2)
        up = uav_flat[pbu, k0:k1]  # (pairs, nb, 2)
        d2 = (tp[..., 0].T - up[..., 0]) ** 2 + (tp[..., 1].T - up[..., 1]) ** 2
        cand = d2 < r_max * r_max
        steps_abs = np.arange(k0, k1)
        cand &= steps_abs[None, :] < alive_flat[pbu, None]
        ci, cs = np.nonzero(cand)
        if ci.size == 0:
            continue
        n_c = pn[ci]
        bu_c = pbu[ci]
        k_c = k0 + cs
        u_c = bu_c % U
        hit, sig = detect(sensor, world, targets, seed, n_c, k_c, u_c, d2[ci, cs], alts[u_c])
        if hit.size == 0:
            continue
        out_b.append(bu_c[hit] // U)
        out_u.append(u_c[hit])
        out_k.append(k_c[hit])
        out_n.append(n_c[hit])
        out_w.append(1.0 / (sig * sig))
    if out_b:
        return (np.concatenate(out_b), np.concatenate(out_u), np.concatenate(out_k),
                np.concatenate(out_n), np.concatenate(out_w))
    e = np.zeros(0, dtype=np.int64)
    return e, e, e, e, np.zeros(0)
