"""Steering: the fast geometric controllers that fly waypoints flyably (used by patterns, PSO and missions).

:func:`steer_to_waypoints` flies a batch of vehicles through time-stamped
waypoints (a pursuit controller); :func:`follow_route` flies one vehicle
along an ordered route; :func:`fly_route` is the exports' model of an
autopilot flying a mission's waypoints and loiter items
(:mod:`trajopt_sat.export`). All clip the turn to the vehicle's limit and fly
exact constant-speed arcs, so what they return is flyable by construction
(:func:`trajopt_sat.paths.check_plan`); the first two also turn back inward
near the region's edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .paths import Path, _region_excess, arc_extreme_points, integrate_headings, wrap_angle
from .vehicles import Vehicle


def _steer_step(x, y, psi, desired, *, v, R, dmax, dt, bounds):
    """One flyable step toward heading ``desired``: the turn clipped to ``dmax``,
    an exact arc of length ``v*dt``, and a turn back toward the region's
    centre instead when the look-ahead point (one turn radius and one step
    ahead) is within a turn radius of the edge. Works on scalars and arrays.
    Returns the new ``x, y, psi``.
    """
    xmin, xmax, ymin, ymax = bounds
    lx = x + (R + v * dt) * np.cos(psi)
    ly = y + (R + v * dt) * np.sin(psi)
    near = (lx < xmin + R) | (lx > xmax - R) | (ly < ymin + R) | (ly > ymax - R)
    if np.any(near):
        desired = np.where(near, np.arctan2(0.5 * (ymin + ymax) - y, 0.5 * (xmin + xmax) - x), desired)
    return _arc_end(x, y, psi, np.clip(wrap_angle(desired - psi), -dmax, dmax), v, dt)


def _arc_end(x, y, psi, turn, v, dt):
    """The end ``x, y, psi`` of one step's constant-rate arc of length ``v*dt`` turning by ``turn`` (scalars or arrays)."""
    mid = psi + 0.5 * turn
    s = v * dt * np.sinc(turn / (2 * np.pi))
    return x + s * np.cos(mid), y + s * np.sin(mid), psi + turn


def _viability(x: float, y: float, psi: float, R: float, bounds: tuple[float, float, float, float]) -> float:
    """m of room left: the least, over the four edges, of the distance to the edge minus how far a full
    turn (radius ``R``) away from it still carries the vehicle toward it, ``R (1 - |sin|)`` of the angle
    between the heading and the edge's normal (0 when heading away). Negative: that edge will be crossed."""
    xmin, xmax, ymin, ymax = bounds
    c, s_ = math.cos(psi), math.sin(psi)
    room = math.inf
    for d, toward, along in ((xmax - x, c, s_), (x - xmin, -c, s_), (ymax - y, s_, c), (y - ymin, -s_, c)):
        room = min(room, d - (R * (1.0 - abs(along)) if toward > 0.0 else 0.0))
    return room


def _arc_excess(x: float, y: float, psi: float, turn: float, v: float, dt: float,
                bounds: tuple[float, float, float, float]) -> float:
    """How far (m) one step's arc, its end and the extremes between, goes outside ``bounds`` (<= 0: inside)."""
    ex, ey, _ = _arc_end(x, y, psi, turn, v, dt)
    _, pts = arc_extreme_points(np.array([[x, y], [ex, ey]]), np.array([psi, psi + turn]), v, dt)
    return float(_region_excess(np.vstack([pts, [[ex, ey]]]), bounds, 0.0)[0].max())


def steer_to_waypoints(
    start: np.ndarray,
    heading0: np.ndarray,
    waypoints: np.ndarray,
    wp_steps: np.ndarray,
    n_steps: int,
    *,
    speed: np.ndarray | float,
    max_turn_rate: np.ndarray | float,
    dt: float,
    bounds: tuple[float, float, float, float],
    margin: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fly a batch of vehicles through time-stamped waypoints, flyably.

    A vectorised pursuit controller: at every step each vehicle turns toward
    the waypoint it is due at next (``waypoints[..., j, :]`` is due at step
    ``wp_steps[j]``), with the turn clipped to ``max_turn_rate*dt``; near the
    region's edge it turns back inward, so every sample stays inside
    ``bounds``. The result is flyable by construction.

    start : (B, 2) m; heading0 : (B,) rad; waypoints : (B, J, 2) m;
    wp_steps : (J,) increasing step indices in 1..n_steps-1;
    speed, max_turn_rate : scalar or (B,). Returns headings (B, n_steps) and
    positions (B, n_steps, 2).
    """
    start = np.asarray(start, dtype=float)
    B = start.shape[0]
    wps = np.asarray(waypoints, dtype=float)
    steps = np.asarray(wp_steps, dtype=np.int64)
    v = np.broadcast_to(np.asarray(speed, dtype=float), (B,))
    wmax = np.broadcast_to(np.asarray(max_turn_rate, dtype=float), (B,))
    dmax = wmax * dt
    R = v / wmax
    if margin is None:
        margin_b = 1.05 * R + v * dt
    else:
        margin_b = np.broadcast_to(np.asarray(margin, dtype=float), (B,))
    xmin, xmax, ymin, ymax = bounds
    # index of the waypoint due at or after each step
    due = np.searchsorted(steps, np.arange(n_steps), side="left")
    due = np.minimum(due, len(steps) - 1)
    H = np.empty((B, n_steps))
    P = np.empty((B, n_steps, 2))
    psi = np.asarray(heading0, dtype=float).copy()
    x = start[:, 0].copy()
    y = start[:, 1].copy()
    H[:, 0] = psi
    P[:, 0, 0] = x
    P[:, 0, 1] = y
    ar = np.arange(B)
    for k in range(1, n_steps):
        j = due[k]
        tx = wps[ar, j, 0]
        ty = wps[ar, j, 1]
        # keep waypoints inside the safe box so pursuit never aims outside
        tx = np.clip(tx, xmin + margin_b, xmax - margin_b)
        ty = np.clip(ty, ymin + margin_b, ymax - margin_b)
        desired = np.arctan2(ty - y, tx - x)
        x, y, psi = _steer_step(x, y, psi, desired, v=v, R=R, dmax=dmax, dt=dt, bounds=bounds)
        H[:, k] = psi
        P[:, k, 0] = x
        P[:, k, 1] = y
    return H, P


def follow_route(
    vehicle: Vehicle,
    route: np.ndarray,
    n_steps: int,
    dt: float,
    bounds: tuple[float, float, float, float],
    *,
    start: Sequence[float] | None = None,
    heading: float | None = None,
    t0: float = 0.0,
    capture: float | None = None,
    cycle: bool = True,
    guard: bool | None = None,
) -> Path:
    """Fly waypoints in order (not time-stamped), flyably, for ``n_steps`` samples.

    The vehicle turns toward the current waypoint at up to its turn rate and
    moves on to the next one when within ``capture`` metres (default
    ``0.6 * turn radius + v*dt``) or when the waypoint falls behind it within
    1.2 turn radii (it cannot be reached without circling). At the end of the
    route it flies the route backwards (``cycle``) or holds the last heading.
    Near the region's edge it turns inward, so the path stays inside. When
    that look-ahead turns too late (a route along an edge flown by a vehicle
    whose step and turn radius are large against the region), the route is
    flown again with a guard (``guard=None``, the default, does this only
    then): every step keeps a state from which a full turn away from each
    edge stays inside (:func:`_viability`).
    """
    if guard is None:
        path = follow_route(vehicle, route, n_steps, dt, bounds, start=start, heading=heading, t0=t0,
                            capture=capture, cycle=cycle, guard=False)
        from .paths import check_path

        if check_path(path, vehicle, bounds, check_start=False).ok:
            return path
        guard = True
    route = np.asarray(route, dtype=float)
    if route.ndim != 2 or route.shape[1] != 2 or len(route) < 1:
        raise ValueError(f"route must have shape (M, 2), got {route.shape}")
    v, wmax = vehicle.speed, vehicle.max_turn_rate
    R = v / wmax
    cap = 0.6 * R + v * dt if capture is None else float(capture)
    xmin, xmax, ymin, ymax = bounds
    x, y = (vehicle.start if start is None else start)
    psi = vehicle.heading if heading is None else heading
    H = np.empty(n_steps)
    P = np.empty((n_steps, 2))
    H[0], P[0] = psi, (x, y)
    order = list(range(len(route)))
    idx = 0
    direction = 1
    for k in range(1, n_steps):
        tx, ty = route[order[idx]]
        dx, dy = tx - x, ty - y
        dist = math.hypot(dx, dy)
        behind = dist < 1.2 * R and abs(float(wrap_angle(math.atan2(dy, dx) - psi))) > math.pi / 2
        if dist < cap or behind:
            nxt = idx + direction
            if 0 <= nxt < len(order):
                idx = nxt
            elif cycle and len(order) > 1:
                direction = -direction
                idx = idx + direction
            tx, ty = route[order[idx]]
        desired = math.atan2(ty - y, tx - x)
        nx, ny, npsi = (float(a) for a in _steer_step(x, y, psi, desired, v=v, R=R, dmax=wmax * dt, dt=dt,
                                                      bounds=bounds))
        if guard and (_arc_excess(x, y, psi, npsi - psi, v, dt, bounds) > 0.0
                      or _viability(nx, ny, npsi, R, bounds) < 0.0):
            # keep a state from which a full turn away from every edge stays inside: of the turns
            # that do, the one nearest the controller's; if none does, the one that gets closest
            dmax = wmax * dt
            want = npsi - psi
            best = None
            for turn in np.linspace(-dmax, dmax, 25):
                if _arc_excess(x, y, psi, float(turn), v, dt, bounds) > 0.0:
                    continue
                ex, ey, epsi = _arc_end(x, y, psi, float(turn), v, dt)
                m = _viability(ex, ey, epsi, R, bounds)
                key = (m < 0.0, -m if m < 0.0 else abs(float(turn) - want))
                if best is None or key < best[0]:
                    best = (key, ex, ey, epsi)
            if best is None:
                raise ValueError(f"vehicle {vehicle.name!r} cannot stay inside the region at step {k} "
                                 f"(x = {x:.1f} m, y = {y:.1f} m): its route runs too close to the edge for its "
                                 f"turn radius {R:.0f} m and step {v * dt:.0f} m")
            nx, ny, npsi = best[1:]
        x, y, psi = nx, ny, npsi
        H[k], P[k] = psi, (x, y)
    return Path(t0 + dt * np.arange(n_steps), P, H)




# --------------------------------------------------------------------------- the exports' autopilot model

@dataclass(frozen=True)
class Loiter:
    """A loiter item of an exported route (immutable): circle ``center`` at ``radius`` after a waypoint.

    after : index, in the route's waypoints, of the waypoint the loiter starts at (on the circle);
    center : (x, y) m; radius : m; clockwise : the direction seen from above (x east, y north);
    turns : whole turns (``MAV_CMD_NAV_LOITER_TURNS``) or, with ``seconds`` given, the loiter lasts
    ``seconds`` (``MAV_CMD_NAV_LOITER_TIME``); start, end : the plan samples it covers (entry and
    the sample the plan reaches after the turns).
    """

    after: int
    center: tuple[float, float]
    radius: float
    clockwise: bool
    turns: int
    seconds: float | None = None
    start: int = 0
    end: int = 0

    @property
    def command(self) -> int:
        """The MAVLink command: 18 (``MAV_CMD_NAV_LOITER_TURNS``) or 19 (``MAV_CMD_NAV_LOITER_TIME``)."""
        return 18 if self.seconds is None else 19

    @property
    def signed_radius(self) -> float:
        """MAVLink's loiter radius: positive clockwise, negative counter-clockwise."""
        return self.radius if self.clockwise else -self.radius


def _pursuit_turn(x, y, psi, tx, ty, v, dt, dmax) -> float:
    """The turn of one step along the arc tangent to the heading through ``(tx, ty)`` (clipped to ``dmax``)."""
    dist = math.hypot(tx - x, ty - y)
    alpha = math.remainder(math.atan2(ty - y, tx - x) - psi, 2 * math.pi)
    if abs(alpha) >= math.pi / 2 or dist <= 0:
        return math.copysign(dmax, alpha)
    return min(dmax, max(-dmax, 2 * math.sin(alpha) * v * dt / dist))


def _step(x, y, psi, turn, v, dt):
    """One exact constant-rate arc of length ``v*dt`` turning by ``turn`` (scalars)."""
    half = 0.5 * turn
    s = v * dt * (math.sin(half) / half if half != 0 else 1.0)
    mid = psi + half
    return x + s * math.cos(mid), y + s * math.sin(mid), psi + turn


def _fly_leg(vehicle, state, a, b, dt, acceptance, max_steps):
    """One leg of :func:`fly_route` from ``state = (x, y, psi)`` toward ``b`` (from ``a``): end state, headings, done.

    Pure pursuit of ``b`` once per step; done within ``acceptance`` of ``b`` or once past the line through
    ``b`` perpendicular to ``a -> b``; not done after a full turn without that.
    """
    v, dmax = vehicle.speed, vehicle.max_turn_rate * dt
    x, y, psi = state
    ax, ay = float(a[0]), float(a[1])
    tx, ty = float(b[0]), float(b[1])
    L = math.hypot(tx - ax, ty - ay)
    heads: list[float] = []
    if L == 0:
        return (x, y, psi), heads, True
    ux, uy = (tx - ax) / L, (ty - ay) / L
    turned = 0.0
    for _ in range(max(0, max_steps)):
        if math.hypot(tx - x, ty - y) <= acceptance or (x - ax) * ux + (y - ay) * uy >= L:
            return (x, y, psi), heads, True
        turn = _pursuit_turn(x, y, psi, tx, ty, v, dt, dmax)
        x, y, psi = _step(x, y, psi, turn, v, dt)
        heads.append(psi)
        turned += abs(turn)
        if turned > 2 * math.pi:  # circling a waypoint it cannot reach
            return (x, y, psi), heads, False
    return (x, y, psi), heads, math.hypot(tx - x, ty - y) <= acceptance or (x - ax) * ux + (y - ay) * uy >= L


def _fly_loiter(vehicle, state, loiter: Loiter, dt, max_steps):
    """Fly ``loiter`` from ``state``: end state, headings, done.

    Each step pursues the point of the circle one step (``speed*dt`` of arc) ahead of the vehicle's own
    bearing from the centre (from on the circle and tangent to it, that flies the circle exactly), the
    turn clipped to the limit. It ends at the step nearest to ``turns`` whole turns of heading change
    (or ``seconds`` of time) counted from the start.
    """
    v, dmax = vehicle.speed, vehicle.max_turn_rate * dt
    cx, cy = loiter.center
    r = loiter.radius
    sgn = -1.0 if loiter.clockwise else 1.0
    goal = 2 * math.pi * loiter.turns if loiter.seconds is None else float(loiter.seconds)
    x, y, psi = state
    heads: list[float] = []
    done = 0.0
    for _ in range(max(0, max_steps)):
        th = math.atan2(y - cy, x - cx) + sgn * v * dt / r
        turn = _pursuit_turn(x, y, psi, cx + r * math.cos(th), cy + r * math.sin(th), v, dt, dmax)
        gain = sgn * turn if loiter.seconds is None else dt
        if done + 0.5 * max(gain, 0.0) >= goal:
            return (x, y, psi), heads, True
        x, y, psi = _step(x, y, psi, turn, v, dt)
        heads.append(psi)
        done += gain
    return (x, y, psi), heads, False


def fly_route(vehicle: Vehicle, waypoints: np.ndarray, dt: float, *, start_heading: float | None = None,
              acceptance: float, max_steps: int, t0: float = 0.0,
              loiters: Sequence[Loiter] = ()) -> tuple[Path, bool]:
    """Fly a route (waypoints and loiter items) as the exports' model of an autopilot does, flyably.

    Starts at ``waypoints[0]`` with ``start_heading`` (default the vehicle's
    heading). Each step it follows the arc, tangent to its heading, through
    the waypoint it flies to (pure pursuit, the turn clipped to
    ``max_turn_rate*dt``; from on a planned arc of constant turn rate that is
    the planned arc), and moves one exact constant-speed arc of ``speed*dt``.
    A leg is done within ``acceptance`` metres of its end or once past it (the
    line through the waypoint perpendicular to the leg, as ArduPlane and PX4
    do); a leg on which it turns a full turn without that is not completed. A
    :class:`Loiter` whose ``after`` is a waypoint's index is flown on reaching
    that waypoint (:func:`_fly_loiter`); the next leg then starts where the
    loiter ends (its finish line from there). Returns the flown
    :class:`~trajopt_sat.paths.Path` (up to the step that completed the last
    item, or ``max_steps`` samples) and whether every item was completed.
    """
    wp = np.asarray(waypoints, dtype=float)
    by_wp = {int(lo.after): lo for lo in loiters}
    state = (float(wp[0, 0]), float(wp[0, 1]), float(vehicle.heading if start_heading is None else start_heading))
    heads = [state[2]]
    a = wp[0]
    for j in range(len(wp)):
        if j > 0:
            state, hs, ok = _fly_leg(vehicle, state, a, wp[j], dt, acceptance, max_steps - len(heads))
            heads += hs
            a = wp[j]
            if not ok:
                return _as_path(wp[0], heads, vehicle.speed, dt, t0), False
        if j in by_wp:
            state, hs, ok = _fly_loiter(vehicle, state, by_wp[j], dt, max_steps - len(heads))
            heads += hs
            a = np.array(state[:2])
            if not ok:
                return _as_path(wp[0], heads, vehicle.speed, dt, t0), False
    return _as_path(wp[0], heads, vehicle.speed, dt, t0), True


def _as_path(start, heads, speed, dt, t0) -> Path:
    h = np.asarray(heads, dtype=float)
    if h.size < 2:
        h = np.array([h[0], h[0]])
    return Path(t0 + dt * np.arange(h.size), integrate_headings(np.asarray(start, dtype=float), h, speed, dt), h)


__all__ = ["Loiter", "follow_route", "fly_route", "steer_to_waypoints"]
