"""Particle swarm optimisation of search paths (eq. 5.1-5.4) and the modified PSO (eq. 5.5).

Particles
---------
A particle is the time-stamped waypoint sequence of the whole team: an array
``(U, J, 2)`` metres, waypoint ``j`` of UAV ``u`` due at step ``s_j`` of the
scenario grid, ``s_j = min(e*(j+1), K-1)`` for ``e = waypoint_every`` (so the
last waypoint is due at the last step). The swarm is an array ``(P, U, J, 2)``
and its velocities have the same shape; everything below is vectorised over
particles.

Update (one iteration)
----------------------
With ``r1, r2, r3`` uniform(0, 1) draws from the planner's Generator (``r1``,
``r2`` per particle, waypoint and coordinate; ``r3`` per particle and
waypoint)::

    v <- w_I v + w_GB r1 (gbest - p) + w_LB r2 (pbest - p)               (5.2)
    |v| clipped per waypoint to max_velocity * ell
    v <- v + r3 a(p)                                                       (5.5)
    p <- repair(p + v)                                                     (5.1)

(with ``clip_attraction=True`` the attraction is added before the clip).
    v <- p_new - p_old          (the velocity is the move actually made)

``ell`` is the distance a UAV flies between two waypoints (speed x
``waypoint_every`` x dt). The defaults ``w_I = 0.7298``, ``w_GB = w_LB =
1.49618`` are Clerc and Kennedy's constriction coefficients (chi = 0.7298,
c1 = c2 = 2.05) written in inertia form; they are options because the seed
leaves the choice of weights to future work.

The modified term a(p) (eq. 5.5, the sum over guide targets of w_t v_t):
every waypoint, due at step ``s_j``, is pulled toward each guide target's
sampled position at the same step with a magnitude proportional to 1/d^2,
softened by a length ``eps`` (default: the sensor's largest footprint
radius) so a target under the waypoint does not give an infinite pull::

    g(x) = A / (pi T) * sum_t (y_t - x) / |y_t - x| / (|y_t - x|^2 + eps^2)
    a(x) = min(w_target * ell * |g|, attraction_cap * ell) * g / |g|

``A`` is the region's area and ``T`` the number of guide targets, so ``g`` is
dimensionless and independent of the sample size (the pull of a uniform
prior of one target per ``A/T``, in units of footprints); the cap keeps one
close target from throwing a waypoint across the map. With the waypoint
forms (``attraction="all"``, ``"uncovered"``, ``"nearest"``) only the guide
targets' positions at the waypoint steps are used (J positions per target).

The default form, ``attraction="path"``, follows the seed's description
more closely ("for every discrete-time location the UAV has, every target
will have a corresponding location"): ``g`` is evaluated at the particle's
flown path samples ``x_k`` against the targets' positions at the same steps,
and carried to the waypoints by the hat functions of linear interpolation
(each waypoint gets the mean pull on the stretch of path it moves). A
target that the particle's path already sees (within the typical footprint
radius) on another UAV's path or more than ``waypoint_every`` steps away
pulls nothing: only the part of the path that sees it is held by it, the
rest is pulled toward unseen targets (the seed's Section 5.6: "reducing the
attraction to undetectable targets", "cover more area rather than
revisiting").

In every form, a guide target position inside the kill radius of a threat
active at that step attracts nothing (:func:`safe_targets`): the prior
should not pull a UAV into a threat.

Repair
------
Before scoring, each particle's waypoints are flown by
:func:`trajopt_sat.steering.steer_to_waypoints` (constant speed, turn rate
clipped, kept inside the region) and the waypoints are replaced by the
flown positions at the waypoint steps, so particles stay on flyable paths
(``repair="geometric"``). ``repair="nlp"`` calls
``solvers.nlp.repair_positions(scenario, waypoints, wp_steps, models=...)``
instead, on the planner's own models (``planner.models``, built at its
first plan and reused by its later ones; imported lazily; an error says so
when it is not available).

Scoring (the seed's scheme, made fair)
--------------------------------------
Every candidate is scored by the evaluator
(:meth:`PlanningProblem.score_positions`). The initial swarm is scored on
all score sets. Each iteration draws ONE score set ``s`` at random; the
particles are scored on ``s`` and each is compared with its personal best
scored on the *same* set ``s`` (common random numbers: the comparison is not
noise). Personal-best scores are cached per set, so a personal best is
scored on a set at most once. The global best is the best of the
``gbest_candidates`` personal bests on ``s``, re-scored on *all* score sets
and accepted only when its mean beats the current global best's mean; the
history is that mean (what :meth:`PlanningProblem.score_positions` returns),
so it never decreases, and ``history[0]`` is the initial swarm's best.

The same initial swarm for both variants: pass ``initial=`` (an array
``(P, U, J, 2)``, e.g. from :func:`initial_swarm`) to :meth:`PSOPlanner.plan`,
or set the option ``init_seed`` (the initial swarm is then drawn from
``numpy.random.default_rng(init_seed)``, independent of ``rng``).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from trajopt_sat.scenario import Scenario
from trajopt_sat.paths import Path, Plan

from trajopt_sat.planning import (Planner, PlanningProblem, PlanResult, Status, Termination, nonnegative,
                                  positive_int)

from .waypoints import repair_geometric, waypoint_steps

RepairFn = Callable[[Scenario, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]

#: Clerc-Kennedy constriction coefficients in inertia form.
CONSTRICTION_INERTIA = 0.7298
CONSTRICTION_ACCEL = 1.49618


# ---------------------------------------------------------------------------
# small functions (the pieces of the loop)


def waypoint_spacing(scenario: Scenario, every: int) -> np.ndarray:
    """(U,) metres each UAV flies between two waypoints (speed x every x dt)."""
    return scenario.team.speeds * every * scenario.dt


def softening_length(scenario: Scenario) -> float:
    """Default softening length of the attraction: the sensor's largest footprint radius, m."""
    return float(scenario.max_detection_range())


def typical_footprint(scenario: Scenario) -> float:
    """Prior-weighted mean footprint radius of the team's sensor, m."""
    d = scenario.density()
    h = float(np.mean(scenario.team.altitudes))
    r = scenario.sensor.detection_range(h - scenario.world.altitude)
    return float((d * r).sum())


def covered_radius(scenario: Scenario, every: int) -> float:
    """Distance from a waypoint within which a target counts as seen by the path, m.

    A target beside the path midway between two waypoints is
    ``sqrt(r^2 + (ell/2)^2)`` from the nearest one, with ``r`` the typical
    footprint radius and ``ell`` the longest distance flown between waypoints.
    """
    ell = float(waypoint_spacing(scenario, every).max())
    r = typical_footprint(scenario)
    return math.hypot(r, 0.5 * ell)


def nlp_repair(models=None) -> RepairFn:
    """``solvers.nlp.repair_positions``, imported lazily (building its models in ``models``, a
    :class:`solvers.nlp_model.ModelCache`, when given); a clear error when it is not available."""
    try:
        from . import nlp  # noqa: PLC0415 - optional back end, imported on demand
    except ModuleNotFoundError as exc:
        raise ValueError("repair='nlp' needs the module solvers.nlp, which is not available "
                         f"({exc}); use repair='geometric'") from None
    fn = getattr(nlp, "repair_positions", None)
    if fn is None:
        raise ValueError("repair='nlp' needs solvers.nlp.repair_positions(scenario, waypoints, wp_steps), "
                         "which this build of solvers.nlp does not provide; use repair='geometric'")
    return fn if models is None else functools.partial(fn, models=models)


def safe_targets(scenario: Scenario, guide_xy: np.ndarray, steps: np.ndarray | None = None) -> np.ndarray | None:
    """(S, T) mask of guide target positions outside every active threat's kill radius (None: no threats).

    guide_xy : (S, T, 2) m, positions at the steps ``steps`` (default 0..S-1);
    a threat is active at step k when :meth:`~trajopt_sat.scenario.Threat.active` at ``t_k``. A target inside
    a kill radius cannot be looked at safely, so it attracts nothing (the
    seed's "modifying the weights to improve the safety of the searcher",
    Section 5.6).
    """
    if not scenario.threats:
        return None
    y = np.asarray(guide_xy, dtype=float)
    idx = np.arange(y.shape[0]) if steps is None else np.asarray(steps, dtype=np.int64)
    t = np.asarray(scenario.times, dtype=float)[idx]
    ok = np.ones(y.shape[:2], dtype=bool)
    for th in scenario.threats:
        d2 = (y[..., 0] - th.position[0]) ** 2 + (y[..., 1] - th.position[1]) ** 2
        ok &= ~((d2 <= th.radius ** 2) & th.active(t)[:, None])
    return ok


def _pull_chunks(points: np.ndarray, guide: np.ndarray, softening: float, chunk_pairs: int,
                 mask: np.ndarray | None = None):
    """The terms of the 1/d^2 pull of guide targets on points, in chunks of particles.

    points : (P, U, S, 2) m; guide : (S, T, 2) m, each target's position at
    the step of each point; mask : (S, T), 0/False drops a target position.
    Yields ``(rows, dx, dy, d2, w)`` per chunk of about ``chunk_pairs``
    (point, target) pairs: ``rows`` the slice of particles, the offsets
    ``dx, dy`` and squared distances ``d2`` (c, U, S, T), and the weights
    ``w = mask / (d (d^2 + eps^2))``. A target exactly on a point has dx = dy
    = 0 and adds nothing. float32 arithmetic (relative error ~1e-5 of the
    field, far below the randomness of the update) is ~20x faster than
    float64 here.
    """
    x32 = np.asarray(points).astype(np.float32)
    y32 = np.asarray(guide).astype(np.float32)
    P, U, S = x32.shape[:3]
    T = y32.shape[1]
    eps2 = np.float32(float(softening) ** 2)
    step = max(1, int(chunk_pairs // max(U * S * T, 1)))
    yx = y32[None, None, :, :, 0]  # (1, 1, S, T)
    yy = y32[None, None, :, :, 1]
    for p0 in range(0, P, step):
        xs = x32[p0:p0 + step]
        dx = yx - xs[..., 0, None]
        dy = yy - xs[..., 1, None]
        d2 = dx * dx
        d2 += dy * dy
        w = np.sqrt(d2)
        w *= d2 + eps2
        np.maximum(w, np.float32(1e-30), out=w)
        np.reciprocal(w, out=w)
        if mask is not None:
            w *= mask
        yield slice(p0, p0 + step), dx, dy, d2, w


def attraction_field(waypoints: np.ndarray, guide_xy: np.ndarray, softening: float, area: float,
                     *, nearest: bool = False, covered_radius: float | None = None,
                     target_mask: np.ndarray | None = None, chunk_pairs: int = 500_000) -> np.ndarray:
    """The dimensionless 1/d^2 pull ``g`` of guide targets on every waypoint.

    waypoints : (P, U, J, 2) m; guide_xy : (J, T, 2) m, each guide target's
    position at the step each waypoint is due; softening : eps, m; area : the
    region's area, m^2. Returns (P, U, J, 2)::

        g = area / (pi T) * sum_t (y_t - x) / |y_t - x| / (|y_t - x|^2 + eps^2)

    With ``nearest``, each target pulls only the waypoint of each particle
    nearest to it (its weight w_t is zero for the particle's other
    waypoints), so a particle's waypoints share the targets out instead of
    all crowding to the same dense spots. With ``covered_radius`` (m), a
    target that already lies within that distance of one of the particle's
    waypoints (at the waypoint's step) has weight 0 for that particle: only
    targets the path does not yet see pull it, so the path spreads over
    uncovered target mass instead of revisiting what it covers (the seed's
    suggested "reducing the attraction to undetectable targets" and "cover
    more area rather than revisiting", Section 5.6). Computed in chunks of
    about ``chunk_pairs`` (waypoint, target) pairs. ``target_mask`` (J, T)
    bool: False drops that target position (e.g. :func:`safe_targets`).
    """
    x = np.asarray(waypoints, dtype=float)
    y = np.asarray(guide_xy)
    P, U, J, _ = x.shape
    if y.ndim != 3 or y.shape[0] != J or y.shape[2] != 2:
        raise ValueError(f"guide_xy must have shape ({J}, T, 2), got {y.shape}")
    T = y.shape[1]
    out = np.empty_like(x)
    for rows, dx, dy, d2, w in _pull_chunks(x, y, softening, chunk_pairs, target_mask):  # (c, U, J, T)
        c = d2.shape[0]
        if covered_radius is not None:
            dmin = d2.reshape(c, U * J, T).min(axis=1)  # (c, T)
            w *= (dmin > np.float32(covered_radius) ** 2)[:, None, None, :]
        if nearest:
            flat = d2.reshape(c, U * J, T)
            own = flat.argmin(axis=1)  # (c, T): the waypoint of each particle nearest to each target
            keep = np.zeros(flat.shape, dtype=bool)
            keep[np.arange(c)[:, None], own, np.arange(T)[None, :]] = True
            w *= keep.reshape(w.shape)
        out[rows, ..., 0] = np.einsum("...t,...t->...", dx, w)
        out[rows, ..., 1] = np.einsum("...t,...t->...", dy, w)
    return out * (area / (math.pi * T))


def hat_weights(n_steps: int, wp_steps: np.ndarray) -> np.ndarray:
    """(J, K) weights of waypoint j on path sample k, normalised to sum 1 per waypoint.

    The hat function of linear interpolation between the waypoints (the
    start, sample 0, is a fixed knot): waypoint j's weight rises from 0 at
    the previous waypoint's step to 1 at its own and falls to 0 at the next
    one's. Averaging a per-sample field with these weights gives each
    waypoint the pull on the stretch of path it moves.
    """
    steps = np.asarray(wp_steps, dtype=np.int64)
    knots = np.r_[0, steps].astype(float)
    k = np.arange(n_steps, dtype=float)
    W = np.zeros((steps.size, n_steps))
    for j in range(steps.size):
        a, b = knots[j], knots[j + 1]
        rise = (k > a) & (k <= b)
        W[j, rise] = (k[rise] - a) / (b - a)
        if j + 2 < knots.size:
            c = knots[j + 2]
            fall = (k > b) & (k < c)
            W[j, fall] = (c - k[fall]) / (c - b)
    return W / W.sum(axis=1, keepdims=True)


def path_field_stride(scenario: Scenario, softening: float, every: int) -> int:
    """Steps between the path samples the attraction of ``attraction="path"`` is evaluated at.

    About eps of flight apart (the field is smooth on that scale), and at
    least two samples per waypoint leg: ``max(1, min(every // 2,
    round(eps / (speed dt))))``.
    """
    fly = float(scenario.team.speeds.max()) * scenario.dt
    return max(1, min(int(every) // 2, int(round(float(softening) / fly))))


def path_attraction_field(positions: np.ndarray, guide_xy: np.ndarray, softening: float, area: float,
                          wp_steps: np.ndarray, *, footprint: float | None = None, window: int = 6,
                          stride: int = 1, target_mask: np.ndarray | None = None,
                          chunk_pairs: int = 200_000) -> np.ndarray:
    """The 1/d^2 pull of guide targets on the path samples, carried to the waypoints.

    positions : (P, U, K, 2) m, the particles' flown paths; guide_xy :
    (K, T, 2) m, every guide target's position at every step (the seed's
    "for every discrete-time location the UAV has, every target will have
    a corresponding location"); softening : eps, m; area : the region's
    area, m^2; wp_steps : (J,) the waypoint steps. Returns (P, U, J, 2)::

        g_k = area / (pi T) * sum_t w_tk (y_tk - x_k) / |y_tk - x_k| / (|y_tk - x_k|^2 + eps^2)
        g_j = sum_k h_jk g_k        (h: :func:`hat_weights`)

    over the samples k = 0, stride, 2 stride, ... and the waypoint steps
    (the field is smooth on the scale of eps, so samples about eps of flight
    apart lose little of it: :func:`path_field_stride`).
    With ``footprint`` (m), ``w_tk = 0`` when target t lies within that
    distance of the particle's path elsewhere: on another UAV's path, or
    on this UAV's path more than ``window`` steps away from step k. So a
    target the path already sees holds the part of the path that sees it
    and pulls no other part: the path spreads over unseen target mass
    instead of revisiting what it covers (the seed's Section 5.6 future
    work). ``w_tk = 1`` otherwise, and 0 where ``target_mask`` (K, T) bool
    is False (e.g. :func:`safe_targets`).
    """
    x = np.asarray(positions)
    y = np.asarray(guide_xy)
    P, U, K, _ = x.shape
    if y.ndim != 3 or y.shape[0] != K or y.shape[2] != 2:
        raise ValueError(f"guide_xy must have shape ({K}, T, 2), got {y.shape}")
    stride = positive_int("stride", stride)
    # every stride-th sample and every waypoint's own step (so each waypoint's hat has weight)
    ks = np.union1d(np.arange(0, K, stride), np.asarray(wp_steps, dtype=np.int64))
    T = y.shape[1]
    Ks = ks.size
    mask = None if target_mask is None else np.asarray(target_mask, dtype=bool)[ks]
    g = np.empty((P, U, Ks, 2), dtype=np.float32)
    kk = ks[None, None, :, None]
    for rows, dx, dy, d2, w in _pull_chunks(x[:, :, ks], y[ks], softening, chunk_pairs, mask):  # (c, U, Ks, T)
        if footprint is not None:
            seen = d2 <= np.float32(footprint) ** 2  # (c, U, Ks, T)
            seen_u = seen.any(axis=2)  # (c, U, T)
            first = np.where(seen_u, ks[seen.argmax(axis=2)], K)
            last = np.where(seen_u, ks[Ks - 1 - seen[:, :, ::-1].argmax(axis=2)], -1)
            # target t pulls sample k of UAV u only if no other UAV sees it and
            # every sample of u that sees it is within `window` steps of k:
            # last - window <= k <= first + window (any k when u does not see it)
            by_other = (seen_u.sum(axis=1)[:, None, :] - seen_u) > 0  # (c, U, T)
            lo = np.where(by_other, K + 1, np.where(seen_u, last - window, -1))[:, :, None, :]
            hi = np.where(by_other, -1, np.where(seen_u, first + window, K + 1))[:, :, None, :]
            w *= (kk >= lo) & (kk <= hi)
        g[rows, ..., 0] = np.einsum("...t,...t->...", dx, w)
        g[rows, ..., 1] = np.einsum("...t,...t->...", dy, w)
    H = hat_weights(K, wp_steps)[:, ks]
    H /= H.sum(axis=1, keepdims=True)
    return np.einsum("jk,pukc->pujc", H, g.astype(float)) * (area / (math.pi * T))


def attraction_step(g: np.ndarray, spacing: np.ndarray, w_target: float, cap: float) -> np.ndarray:
    """Attraction displacement (P, U, J, 2) m from the field ``g`` (P, U, J, 2).

    Magnitude ``min(w_target * ell_u * |g|, cap * ell_u)`` along ``g``, with
    ``spacing`` (U,) the distance ``ell_u`` flown between waypoints.
    """
    ell = np.asarray(spacing, dtype=float)[None, :, None]
    mag = np.hypot(g[..., 0], g[..., 1])
    want = np.minimum(w_target * ell * mag, cap * ell)
    scale = np.where(mag > 0, want / np.maximum(mag, 1e-300), 0.0)
    return g * scale[..., None]


def clip_velocity(v: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Clip each waypoint's velocity (P, U, J, 2) to magnitude vmax (U,) m."""
    m = np.hypot(v[..., 0], v[..., 1])
    lim = np.asarray(vmax, dtype=float)[None, :, None]
    f = np.where(m > lim, lim / np.maximum(m, 1e-300), 1.0)
    return v * f[..., None]


def velocity_update(v: np.ndarray, p: np.ndarray, pbest: np.ndarray, gbest: np.ndarray, rng: np.random.Generator,
                    *, inertia: float, w_global: float, w_local: float,
                    attraction: np.ndarray | None = None) -> np.ndarray:
    """Eq. 5.2 (and 5.5 with ``attraction``): the new velocity (P, U, J, 2) m.

    v, p, pbest : (P, U, J, 2); gbest : (U, J, 2); attraction : (P, U, J, 2)
    displacement already weighted (e.g. :func:`attraction_step`), multiplied
    here by a uniform r3 per particle and waypoint.
    """
    r1 = rng.random(p.shape)
    r2 = rng.random(p.shape)
    out = inertia * v + w_global * r1 * (gbest[None] - p) + w_local * r2 * (pbest - p)
    if attraction is not None:
        r3 = rng.random(p.shape[:-1] + (1,))
        out = out + r3 * attraction
    return out


def initial_swarm(problem: PlanningProblem | Scenario, n_particles: int, rng: np.random.Generator | int | None,
                  *, waypoint_every: int = 6, turn_sigma: tuple[float, float] = (0.15, 1.0)) -> np.ndarray:
    """A random initial swarm (P, U, J, 2) m of flyable waypoint sequences.

    Each UAV's waypoints are a correlated random walk from its start: the
    heading changes by a normal step (standard deviation drawn per particle
    and UAV, uniform in ``turn_sigma`` rad per waypoint) and each leg is 60-100 %
    of the distance flown between waypoints; legs that would leave the
    region turn back inward. The walk is then flown by
    :func:`repair_geometric` and the flown positions at the waypoint steps
    are returned, so every particle is a flyable path. Deterministic in
    ``rng``; give the result to both PSO variants as ``initial=``.
    """
    scenario = problem.scenario if isinstance(problem, PlanningProblem) else problem
    n = positive_int("particles", n_particles)
    rng = np.random.default_rng(rng)
    steps = waypoint_steps(scenario.n_steps, waypoint_every)
    J = steps.size
    U = len(scenario.vehicles)
    for v in scenario.vehicles:
        v.check_start(scenario.bounds)
    ell = (scenario.team.speeds * scenario.dt)[None, :] * np.diff(np.r_[0, steps])[:, None, None]
    xmin, xmax, ymin, ymax = scenario.bounds
    pos = np.broadcast_to(scenario.team.starts, (n, U, 2)).copy()
    head = np.broadcast_to(scenario.team.headings, (n, U)).copy()
    lo, hi = (float(t) for t in turn_sigma)
    if not (0 <= lo <= hi and math.isfinite(hi)):
        raise ValueError(f"turn_sigma must be (lo, hi) with 0 <= lo <= hi (rad), got {tuple(turn_sigma)!r}")
    sigma = rng.uniform(lo, hi, size=(n, U))
    wps = np.empty((n, U, J, 2))
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    for j in range(J):
        head = head + sigma * rng.standard_normal((n, U))
        leg = ell[j] * rng.uniform(0.6, 1.0, size=(n, U))
        nxt = pos + leg[..., None] * np.stack([np.cos(head), np.sin(head)], axis=-1)
        out = (nxt[..., 0] < xmin) | (nxt[..., 0] > xmax) | (nxt[..., 1] < ymin) | (nxt[..., 1] > ymax)
        if out.any():
            inward = np.arctan2(cy - pos[..., 1], cx - pos[..., 0]) + rng.uniform(-0.8, 0.8, size=(n, U))
            head = np.where(out, inward, head)
            nxt = pos + leg[..., None] * np.stack([np.cos(head), np.sin(head)], axis=-1)
        nxt[..., 0] = np.clip(nxt[..., 0], xmin, xmax)
        nxt[..., 1] = np.clip(nxt[..., 1], ymin, ymax)
        wps[:, :, j] = nxt
        pos = nxt
    P_, _ = repair_geometric(scenario, wps, steps)
    return P_[:, :, steps]


# ---------------------------------------------------------------------------
# planners


@dataclass(frozen=True)
class PSOOptions:
    """Options of the PSO planners (see the module docstring for the maths).

    particles : swarm size P; iterations : number of updates after the
        initial swarm; waypoint_every : steps between waypoints (J =
        ceil((K-1)/waypoint_every));
    inertia, w_global, w_local : w_I, w_GB, w_LB (>= 0);
    guide : add the modified term of eq. 5.5 (needs guide sets);
    attraction : ``"path"`` (every guide target pulls every sample of the
        flown path, targets seen elsewhere on the path excluded, carried to
        the waypoints: :func:`path_attraction_field`), ``"all"`` (every
        guide target pulls every waypoint, the
        literal sum of eq. 5.5), ``"uncovered"`` (the same sum over the
        targets the particle's path does not yet see, see
        :func:`attraction_field`), ``"uncovered-nearest"`` (both rules) or
        ``"nearest"`` (each target pulls only
        each particle's nearest waypoint);
    w_target : weight of the attraction (dimensionless, >= 0);
    attraction_cap : the attraction step is at most this many waypoint
        spacings; softening : eps in metres (None: the largest footprint
        radius);
    max_velocity : a waypoint moves at most this many waypoint spacings per
        iteration;
    repair : ``"geometric"`` (steer_to_waypoints) or ``"nlp"``;
    nlp_elites : with ``repair="nlp"``, only the best this many particles of
        each step (scored, after the geometric repair, on the set the step is
        judged on) are repaired by the NLP, the others keep the geometric
        repair (None: every particle);
    init_seed : draw the initial swarm from this seed (None: from ``rng``);
    gbest_candidates : personal bests re-scored on all score sets per
        iteration as global-best candidates;
    time_limit : stop after this many seconds (None: no limit);
    clip_attraction : the attraction is clipped with the PSO terms to
        ``max_velocity`` (True) or added after that clip (False; it is
        capped by ``attraction_cap`` either way);
    path_stride : steps between the path samples of ``attraction="path"``
        (None: :func:`path_field_stride`);
    attraction_decay : the attraction's weight and cap are multiplied by
        this factor each iteration (``w_target * decay**(k-1)`` at iteration
        k; 1: constant), so the prior shapes the paths early and the PSO
        terms refine them late.
    """

    particles: int = 256
    iterations: int = 20
    waypoint_every: int = 6
    inertia: float = CONSTRICTION_INERTIA
    w_global: float = CONSTRICTION_ACCEL
    w_local: float = CONSTRICTION_ACCEL
    guide: bool = False
    attraction: str = "all"
    w_target: float = 4.0
    attraction_cap: float = 1.0
    softening: float | None = None
    max_velocity: float = 2.0
    repair: str = "geometric"
    nlp_elites: int | None = None
    init_seed: int | None = None
    gbest_candidates: int = 4
    time_limit: float | None = None
    clip_attraction: bool = True
    path_stride: int | None = None
    attraction_decay: float = 1.0


@dataclass(frozen=True)
class MPSOOptions(PSOOptions):
    """Options of the modified PSO: :class:`PSOOptions` with ``guide=True``.

    Defaults: the attraction acts on every sample of the flown path and
    counts only the targets the rest of the path does not see
    (``attraction="path"``, :func:`path_attraction_field`), ``w_target =
    8``, a cap of two waypoint spacings, added after the PSO terms are
    clipped (``clip_attraction=False``) to one waypoint spacing
    (``max_velocity=1``): the pull of the prior is not diluted by the pull
    toward a global best that, in the first iterations, is a random path.
    The attraction fades by ``attraction_decay = 0.9`` per iteration, so the
    late iterations refine with the PSO terms instead of hovering where the
    prior pulls (without it the swarm stalled after ~8 iterations on the
    lost-hiker study). On the lost-hiker study these beat the waypoint forms
    (``"all"``, the literal sum of eq. 5.5, and ``"uncovered"``) at 3 and at
    25 iterations (README, "Lost hiker"); the waypoint forms stay available.
    """

    guide: bool = True
    attraction: str = "path"
    w_target: float = 8.0
    attraction_cap: float = 2.0
    max_velocity: float = 1.0
    clip_attraction: bool = False
    attraction_decay: float = 0.9


class PSOPlanner(Planner):
    """Particle swarm optimisation of the team's waypoints (eq. 5.1-5.4); ``guide=True`` adds eq. 5.5."""

    name = "pso"
    Options = PSOOptions
    takes_warm_start = True
    takes_initial_swarm = True
    anytime = True
    iteration_unit = "swarm iteration"
    iteration_units = "swarm iterations"

    def _validate(self, o: PSOOptions) -> None:
        positive_int("particles", o.particles)
        if isinstance(o.iterations, bool) or not isinstance(o.iterations, (int, np.integer)) or o.iterations < 0:
            raise ValueError(f"option iterations must be a non-negative integer, got {o.iterations!r}")
        positive_int("waypoint_every", o.waypoint_every)
        positive_int("gbest_candidates", o.gbest_candidates)
        for name in ("inertia", "w_global", "w_local", "w_target", "attraction_cap"):
            nonnegative(name, getattr(o, name))
        if not (float(o.max_velocity) > 0 and math.isfinite(float(o.max_velocity))):
            raise ValueError(f"option max_velocity must be positive (waypoint spacings), got {o.max_velocity!r}")
        if o.softening is not None and not (float(o.softening) > 0 and math.isfinite(float(o.softening))):
            raise ValueError(f"option softening must be a positive length in metres, got {o.softening!r}")
        if o.attraction not in ("all", "nearest", "uncovered", "uncovered-nearest", "path"):
            raise ValueError("option attraction must be 'path', 'all', 'uncovered', 'uncovered-nearest' or 'nearest', "
                             f"got {o.attraction!r}")
        if o.repair not in ("geometric", "nlp"):
            raise ValueError(f"option repair must be 'geometric' or 'nlp', got {o.repair!r}")
        if o.time_limit is not None and not (float(o.time_limit) > 0):
            raise ValueError(f"option time_limit must be positive (s), got {o.time_limit!r}")
        if o.path_stride is not None:
            positive_int("path_stride", o.path_stride)
        if not (0 < float(o.attraction_decay) <= 1):
            raise ValueError(f"option attraction_decay must be in (0, 1], got {o.attraction_decay!r}")
        if not isinstance(o.clip_attraction, (bool, np.bool_)):
            raise ValueError(f"option clip_attraction must be True or False, got {o.clip_attraction!r}")
        if not isinstance(o.guide, (bool, np.bool_)):
            raise ValueError(f"option guide must be True or False, got {o.guide!r}")
        if o.nlp_elites is not None:
            positive_int("nlp_elites", o.nlp_elites)
            if o.repair != "nlp":
                raise ValueError(f"option nlp_elites needs repair='nlp', got repair={o.repair!r}")

    #: the NLP models of ``repair="nlp"`` (a :class:`solvers.nlp_model.ModelCache`, made by the first
    #: :meth:`repair_function` that needs one; later plans reuse them)
    models = None

    def repair_function(self) -> RepairFn:
        """The repair used by this planner (``repair_geometric`` or the NLP one, on :attr:`models`)."""
        if self.options.repair == "geometric":
            return repair_geometric
        if self.models is None:
            from .nlp_model import ModelCache

            self.models = ModelCache()
        return nlp_repair(self.models)

    def _plan(self, problem: PlanningProblem, *, rng: np.random.Generator | int | None,
              warm_start: Plan | None, initial: np.ndarray | None, termination: Termination,
              progress: Callable[[int, float], None] | None) -> PlanResult:
        """Run the swarm; ``initial`` (P, U, J, 2) m replaces the random initial swarm.

        rng : Generator or seed of every random draw (same seed, same plan).
        warm_start : a plan on the problem's grid; its positions at the
            waypoint steps become particle 0.
        termination : the budget; its iterations cap ``iterations``, its
            seconds and evaluations are checked before every iteration.
        progress : called as ``progress(iteration, best_score)`` after the
            initial swarm (iteration 0) and after every iteration.
        """
        t0 = time.perf_counter()
        o = self.options
        sc = problem.scenario
        for v in sc.vehicles:
            v.check_start(sc.bounds)
        if o.guide and not problem.guide_sets:
            raise ValueError(f"planner {self.name!r} (guide=True) needs guide target sets: the problem has none "
                             "(build it with PlanningProblem.sample(..., n_guide>=1))")
        repair = self.repair_function()
        rng = np.random.default_rng(rng)
        steps = waypoint_steps(sc.n_steps, o.waypoint_every)
        J, U, K = steps.size, len(sc.vehicles), sc.n_steps
        spacing = waypoint_spacing(sc, o.waypoint_every)
        if initial is not None:
            swarm = np.array(initial, dtype=float)
            if swarm.ndim != 4 or swarm.shape[1:] != (U, J, 2):
                raise ValueError(f"initial swarm must have shape (P, {U}, {J}, 2) for waypoint_every="
                                 f"{o.waypoint_every}, got {swarm.shape}")
            if not np.all(np.isfinite(swarm)):
                raise ValueError("initial swarm contains NaN or infinite values")
        else:
            init_rng = rng if o.init_seed is None else np.random.default_rng(o.init_seed)
            swarm = initial_swarm(sc, o.particles, init_rng, waypoint_every=o.waypoint_every)
        if warm_start is not None:
            ws = np.asarray(warm_start.positions, dtype=float)
            if ws.shape != (U, K, 2):
                raise ValueError(f"warm start has positions of shape {ws.shape}; the problem grid needs ({U}, {K}, 2)")
            swarm = swarm.copy()
            swarm[0] = ws[:, steps]
        history: list[float] = []
        evaluations = 0
        S = len(problem.score_sets)

        def score(pos: np.ndarray, s: int | None) -> np.ndarray:
            nonlocal evaluations
            n = pos.shape[0] * (S if s is None else 1)
            evaluations += n
            termination.spend(n)
            return problem.score_positions(pos, s)

        def repair_step(wps: np.ndarray, s: int | None) -> tuple[np.ndarray, np.ndarray]:
            if o.nlp_elites is None or o.nlp_elites >= wps.shape[0]:
                return repair(sc, wps, steps)
            gpos, ghead = repair_geometric(sc, wps, steps)
            top = np.argsort(-score(gpos, s), kind="stable")[:o.nlp_elites]
            gpos[top], ghead[top] = repair(sc, wps[top], steps)
            return gpos, ghead

        # --- iteration 0: the initial swarm on every score set
        pos, head = repair_step(swarm, None)
        p = pos[:, :, steps]
        P = p.shape[0]
        v = np.zeros_like(p)
        cache = np.column_stack([score(pos, s) for s in range(S)])  # (P, S) pbest scores per set
        pb_w, pb_pos, pb_head = p.copy(), pos.copy(), head.copy()
        mean0 = cache.mean(axis=1)
        g = int(np.argmax(mean0))
        g_w, g_pos, g_head, g_score = p[g].copy(), pos[g].copy(), head[g].copy(), float(mean0[g])
        history.append(g_score)
        if progress is not None:
            progress(0, g_score)

        guide_xy = [np.asarray(gs.positions if o.attraction == "path" else gs.positions[steps], dtype=float)
                    for gs in problem.guide_sets] if o.guide else []
        guide_ok = [safe_targets(sc, y, None if o.attraction == "path" else steps) for y in guide_xy]
        foot = typical_footprint(sc)
        eps = softening_length(sc) if o.softening is None else float(o.softening)
        cov = covered_radius(sc, o.waypoint_every)
        stride = path_field_stride(sc, eps, o.waypoint_every) if o.path_stride is None else int(o.path_stride)
        xmin, xmax, ymin, ymax = sc.bounds
        area = (xmax - xmin) * (ymax - ymin)
        vmax = o.max_velocity * spacing
        status = Status.SUCCESS
        done = 0
        for it in range(1, termination.iterations(o.iterations) + 1):
            if o.time_limit is not None and time.perf_counter() - t0 > o.time_limit:
                status = Status.TIME_LIMIT
                break
            stop = termination.reason()
            if stop is not None:
                status = stop
                break
            att = None
            fade = float(o.attraction_decay) ** (it - 1)  # the attraction's weight and cap at this iteration
            if o.guide:
                gi = int(rng.integers(len(guide_xy)))
                if o.attraction == "path":
                    field_ = path_attraction_field(pos, guide_xy[gi], eps, area, steps, footprint=foot,
                                                   window=o.waypoint_every, stride=stride, target_mask=guide_ok[gi])
                else:
                    field_ = attraction_field(p, guide_xy[gi], eps, area, nearest=o.attraction.endswith("nearest"),
                                              covered_radius=cov if o.attraction.startswith("uncovered") else None,
                                              target_mask=guide_ok[gi])
                att = attraction_step(field_, spacing, o.w_target * fade, o.attraction_cap * fade)
            s = int(rng.integers(S))
            v_new = velocity_update(v, p, pb_w, g_w, rng, inertia=o.inertia, w_global=o.w_global,
                                    w_local=o.w_local, attraction=att if o.clip_attraction else None)
            v_new = clip_velocity(v_new, vmax)
            if att is not None and not o.clip_attraction:
                # the attraction (already capped) is added after the clip, so a
                # strong pull toward the global best does not dilute it
                v_new = v_new + rng.random(p.shape[:-1] + (1,)) * att
            pos, head = repair_step(p + v_new, s)
            p_new = pos[:, :, steps]
            v = p_new - p
            p = p_new
            cur = score(pos, s)
            missing = np.flatnonzero(np.isnan(cache[:, s]))
            if missing.size:
                cache[missing, s] = score(pb_pos[missing], s)
            better = cur > cache[:, s]
            if better.any():
                pb_w[better], pb_pos[better], pb_head[better] = p[better], pos[better], head[better]
                cache[better] = np.nan
                cache[better, s] = cur[better]
            # global best: the top personal bests on set s, judged on all sets
            k = min(o.gbest_candidates, P)
            cand = np.argsort(-cache[:, s], kind="stable")[:k]
            for ss in range(S):
                miss = cand[np.isnan(cache[cand, ss])]
                if miss.size:
                    cache[miss, ss] = score(pb_pos[miss], ss)
            means = cache[cand].mean(axis=1)
            c = int(cand[int(np.argmax(means))])
            if float(cache[c].mean()) > g_score:
                g_w, g_pos, g_head, g_score = pb_w[c].copy(), pb_pos[c].copy(), pb_head[c].copy(), float(cache[c].mean())
            history.append(g_score)
            done = it
            if progress is not None:
                progress(it, g_score)
        times = sc.times
        plan = Plan(tuple(Path(times, g_pos[u], g_head[u]) for u in range(U)), tuple(vh.name for vh in sc.vehicles))
        return self._finish(self.name, problem, plan, status, history, t0, evaluations, done,
                            particles=P, waypoints=J, guide=bool(o.guide))


class MPSOPlanner(PSOPlanner):
    """The modified PSO (eq. 5.5): PSO plus the 1/d^2 attraction toward guide targets."""

    name = "mpso"
    Options = MPSOOptions
    uses_guide_sets = True


__all__ = [
    "PSOOptions", "MPSOOptions", "PSOPlanner", "MPSOPlanner", "initial_swarm", "waypoint_steps",
    "waypoint_spacing", "softening_length", "safe_targets", "path_attraction_field", "hat_weights",
    "path_field_stride", "repair_geometric", "nlp_repair", "attraction_field", "attraction_step", "clip_velocity", "velocity_update", "CONSTRICTION_INERTIA", "CONSTRICTION_ACCEL",
]
