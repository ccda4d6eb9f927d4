"""Plans out: waypoint missions a ground station or an autopilot loads, and maps a GIS opens.

Formats (all WGS84 longitude/latitude, altitudes in metres above sea level):

``geojson``
    One FeatureCollection; one LineString Feature per vehicle whose
    coordinates are ``[lon, lat, alt]`` waypoints, with the properties
    ``vehicle``, ``times_s`` (the plan's time at each waypoint, s from the
    plan's start), ``speed_m_s``, ``altitude_m``, ``max_turn_rate_deg_s``,
    ``tolerance_m``, ``max_deviation_m``, ``acceptance_radius_m`` and ``crs``
    (the map's projected CRS).
``qgc``
    QGroundControl ``.plan`` files (JSON, ``fileType`` ``"Plan"``, ``version``
    1): a mission of a ``MAV_CMD_DO_CHANGE_SPEED`` (178) item setting the
    cruise speed, then one ``MAV_CMD_NAV_WAYPOINT`` (16) item per waypoint,
    frame ``MAV_FRAME_GLOBAL`` (0, altitude above sea level, QGC altitude mode
    2 "absolute"), ``params = [hold 0, acceptance radius, pass radius 0, yaw
    NaN (null), lat, lon, alt]``; ``cruiseSpeed`` is the vehicle's speed and
    ``plannedHomePosition`` its start over the terrain there. The mission
    begins in the air at the plan's first sample (no take-off or landing).
``wpl``
    The MAVLink plain-text mission ``QGC WPL 110``: line 0 is the home
    position (the start), then the speed item and the waypoints, each line 12
    tab-separated fields ``INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT
    AUTOCONTINUE``.
``kml``
    One Placemark LineString per vehicle (``altitudeMode`` absolute,
    ``lon,lat,alt``), with the same facts as GeoJSON's properties in
    ``ExtendedData``.
``html``
    A map a person opens: one self-contained page (Leaflet inlined, no
    network, no base map) with the terrain and prior overlays, roads,
    threats, each vehicle's planned track and thinned waypoints and, for a
    mission run, its detections and track estimates (:mod:`trajopt_sat.webmap`,
    which says what the page shows; ``layers=`` gives the prior, threats,
    detections and tracks).

**Several vehicles.** ``geojson``, ``kml`` and ``html`` hold the whole team in one file.
``qgc`` and ``wpl`` are one mission per autopilot: for a team, ``OUT`` becomes
one file per vehicle, ``STEM_VEHICLE.SUFFIX`` beside it (``area.plan`` ->
``area_uav1.plan``, ``area_uav2.plan``); a one-vehicle plan is written to
``OUT`` itself.

**Thinning.** An autopilot needs far fewer waypoints than the plan's samples.
:func:`thin_path` keeps the samples that a modelled autopilot needs to stay
within ``tolerance`` metres of the plan: flying from waypoint to waypoint at
the vehicle's speed and turn rate, steering once per plan step along the
pure-pursuit arc through the next waypoint, and switching legs within the
acceptance radius or once past a waypoint (:func:`fly_route`), the Hausdorff
distance between its track and the plan's (both as polylines through their
samples) is at most ``tolerance``; every export measures it and a tolerance
that cannot be met is an error. Each leg is the longest that, flown, holds.
``tolerance=0`` keeps every sample. A real autopilot's guidance (L1, turn
anticipation, wind) differs from this model: the tolerance is the model's.

A plan on a map without a CRS (the built-in synthetic maps) is placed with
:func:`trajopt_sat.geo.georeference` (``crs=`` and ``origin=``) or refused.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Sequence
from xml.sax.saxutils import escape

import numpy as np

from .files import atomic_write_text, check_output
from .paths import Path, Plan, check_plan, integrate_headings, resample_path, wrap_angle
from .vehicles import Vehicle

FORMATS = ("geojson", "qgc", "wpl", "kml", "html")
SUFFIXES = {"geojson": ".geojson", "qgc": ".plan", "wpl": ".waypoints", "kml": ".kml", "html": ".html"}
DEFAULT_TOLERANCE = 25.0  # m
MAX_HEADING_ERROR = 0.1  # rad: a leg holds only if it ends this close to the plan's heading (or tolerance/R)

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_GLOBAL = 0
MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_GENERIC = 0
QGC_ALTITUDE_MODE_ABSOLUTE = 2


@dataclass(frozen=True, eq=False)
class Route:
    """One vehicle's thinned waypoints (immutable).

    indices : (M,) plan sample of each waypoint (first and last included);
    waypoints : (M, 2) local metres; times : (M,) s; flown : the route flown
    by :func:`fly_route` (flyable); deviation : its Hausdorff distance to the
    plan's track, m; acceptance : the acceptance radius it was flown with, m.
    """

    name: str
    indices: np.ndarray
    waypoints: np.ndarray
    times: np.ndarray
    vehicle: Vehicle
    tolerance: float
    acceptance: float
    deviation: float
    flown: Path | None


def fly_route(vehicle: Vehicle, waypoints: np.ndarray, dt: float, *, start_heading: float | None = None,
              acceptance: float, max_steps: int, t0: float = 0.0) -> tuple[Path, bool]:
    """Fly straight legs between waypoints as an autopilot would, flyably.

    Starts at ``waypoints[0]`` with ``start_heading`` (default the vehicle's
    heading). Each step it follows the arc, tangent to its heading, through
    the waypoint it flies to (pure pursuit, the turn clipped to
    ``max_turn_rate*dt``; from on a planned arc of constant turn rate that is
    the planned arc), and moves one exact constant-speed
    arc of ``speed*dt`` (:func:`~trajopt_sat.vehicles.integrate_headings`). A
    leg is done within ``acceptance`` metres of its end or once past it; a
    leg on which it turns a full turn without that is not completed. Returns the flown :class:`~trajopt_sat.vehicles.Path` (up to the step that
    completed the last leg, or ``max_steps`` samples) and whether every leg
    was completed.
    """
    wp = np.asarray(waypoints, dtype=float)
    x, y = wp[0]
    psi = float(vehicle.heading if start_heading is None else start_heading)
    heads = [psi]
    done = True
    for j in range(1, len(wp)):
        (x, y, psi), hs, ok = _fly_leg(vehicle, (x, y, psi), wp[j - 1], wp[j], dt, acceptance,
                                       max_steps - len(heads))
        heads += hs
        if not ok:
            done = False
            break
    return _as_path(vehicle, wp[0], heads, dt, t0), done


def _as_path(vehicle, start, heads, dt, t0) -> Path:
    h = np.asarray(heads, dtype=float)
    if h.size < 2:
        h = np.array([h[0], h[0]])
    return Path(t0 + dt * np.arange(h.size), integrate_headings(np.asarray(start, dtype=float), h, vehicle.speed, dt), h)


def _fly_leg(vehicle, state, a, b, dt, acceptance, max_steps):
    """One leg of :func:`fly_route` from ``state = (x, y, psi)``: the end state, the headings flown, done."""
    v, wmax = vehicle.speed, vehicle.max_turn_rate
    dmax = wmax * dt
    x, y, psi = state
    seg = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    L = math.hypot(*seg)
    heads: list[float] = []
    turned = 0.0
    if L == 0:
        return (x, y, psi), heads, True
    u = seg / L
    tx, ty = float(b[0]), float(b[1])
    for _ in range(max(0, max_steps)):
        s = (x - a[0]) * u[0] + (y - a[1]) * u[1]
        if math.hypot(tx - x, ty - y) <= acceptance or s >= L:
            return (x, y, psi), heads, True
        alpha = float(wrap_angle(math.atan2(ty - y, tx - x) - psi))
        dist = math.hypot(tx - x, ty - y)
        # pure pursuit: the arc tangent to the heading through the target point (curvature 2 sin(alpha)/dist)
        if abs(alpha) >= math.pi / 2 or dist <= 0:
            turn = math.copysign(dmax, alpha)
        else:
            turn = float(np.clip(2 * math.sin(alpha) * v * dt / dist, -dmax, dmax))
        mid = psi + 0.5 * turn
        step = v * dt * float(np.sinc(turn / (2 * np.pi)))
        x, y, psi = x + step * math.cos(mid), y + step * math.sin(mid), psi + turn
        heads.append(psi)
        turned += abs(turn)
        if turned > 2 * math.pi:  # circling a waypoint it cannot reach
            return (x, y, psi), heads, False
    s = (x - a[0]) * u[0] + (y - a[1]) * u[1]
    return (x, y, psi), heads, math.hypot(b[0] - x, b[1] - y) <= acceptance or s >= L


def _track_distances(points: np.ndarray, track: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the polyline ``track`` (M, 2)."""
    import shapely

    line = shapely.LineString(track)
    return shapely.distance(shapely.points(points), line)


def route_deviation(flown: Path, path: Path) -> float:
    """Hausdorff distance (m) between a flown track and a planned track (both as polylines of their samples)."""
    d1 = _track_distances(path.positions, flown.positions)
    d2 = _track_distances(flown.positions, path.positions)
    return float(max(d1.max(), d2.max()))


def _check_tolerance(tolerance) -> None:
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not (
            math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a number of metres >= 0, got {tolerance!r}")


def thin_path(path: Path, vehicle: Vehicle, tolerance: float = DEFAULT_TOLERANCE, *, name: str | None = None,
              acceptance: float | None = None, substeps: int = 1) -> Route:
    """Few waypoints of ``path`` such that :func:`fly_route` through them stays within ``tolerance`` of it.

    path : a flyable path of ``vehicle``; tolerance : m (0 keeps every sample);
    acceptance : the acceptance radius flown and exported, m (default 2 % of
    the tolerance, at least 0.5 m; legs also end once past their waypoint,
    as autopilots do); substeps : the modelled autopilot steers ``substeps``
    times per plan step (default once; more is a faster control loop, and
    slower to thin).

    Forward and depth first: from each waypoint (and the state the vehicle
    reaches it in) the next one is the farthest sample whose leg *holds*:
    flown, it keeps every plan sample it passes and every flown sample within
    ``tolerance`` of the plan's track and arrives with a heading within
    ``min(tolerance / R, 0.1)`` rad (``R`` the turn radius) of the plan's there; when
    no leg holds after a waypoint, the leg to it becomes the one-sample leg
    (from the plan's state, pursuit of the next sample flies the plan's own
    arc exactly), and so on backwards. A search that gives up (after ``50 n``
    leg flights) is run again holding legs to half the tolerance, up to three
    times, before ValueError.
    A leg that circles (turns a full turn) without reaching its waypoint does
    not hold. The whole route is then flown
    again and its Hausdorff distance to the plan's track is
    ``Route.deviation``. Raises ValueError when that exceeds the tolerance
    (a tolerance far below what the vehicle's step ``speed*dt`` resolves).
    """
    _check_tolerance(tolerance)
    label = vehicle.name if name is None else name
    n = len(path)
    acc = max(0.5, 0.02 * tolerance) if acceptance is None else float(acceptance)
    if not (math.isfinite(acc) and acc > 0):
        raise ValueError(f"acceptance must be a positive number of metres, got {acceptance!r}")
    if tolerance == 0:
        idx = np.arange(n)
        return Route(label, idx, path.positions.copy(), path.times.copy(), vehicle, 0.0, acc, 0.0, None)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    err = None
    for k in range(4):  # a search that dead-ends at one tolerance often succeeds at a tighter one
        try:
            return _thin(path, vehicle, tolerance, tolerance / 2 ** k, label=label, acc=acc, substeps=substeps)
        except ValueError as exc:
            err = exc
    raise err


def _thin(path, vehicle, tolerance, target, *, label, acc, substeps):
    """:func:`thin_path`'s search with the legs held to ``target`` (<= ``tolerance``)."""
    n = len(path)
    dpsi_max = min(target / vehicle.turn_radius, MAX_HEADING_ERROR)
    # the autopilot steers every dt/m (the plan on that grid is exact: resample_path)
    m = int(substeps)
    fine = resample_path(path, vehicle, m) if m > 1 else path
    p = fine.positions
    h = fine.headings
    dt = fine.dt
    budget = [50 * n]  # leg flights before giving up

    def leg(state, i, j):
        budget[0] -= 1
        a, b = i * m, j * m
        end, hs, ok = _fly_leg(vehicle, state, p[a], p[b], dt, acc, 4 * (b - a) + 20 * m)
        if not ok:
            return None
        flown = integrate_headings(np.array(state[:2]), np.array([state[2]] + hs), vehicle.speed, dt)
        lo, hi = max(a - m, 0), min(b + m + 1, len(p))
        if _track_distances(flown, p[lo:hi]).max() > target:
            return None
        if len(flown) < 2:  # a leg done before a step (its waypoint already passed): the samples it skips
            d = np.hypot(*(p[a:b + 1] - flown[0]).T)
        else:
            d = _track_distances(p[a:b + 1], flown)
        if d.max() > target:
            return None
        if abs(float(wrap_angle(end[2] - h[b]))) > dpsi_max:
            return None
        return end

    def farthest(state, i):
        """The farthest j (and the state there) whose leg holds: gallop i+1, i+2, i+4, ..., then bisect."""
        best = None
        step, j, bad = 1, i + 1, None
        while True:
            end = leg(state, i, j)
            if end is None:
                bad = j
                break
            best = (j, end)
            if j == n - 1:
                break
            step *= 2
            j = min(n - 1, i + step)
        if best is not None and bad is not None:
            lo, hi = best[0], bad
            while hi - lo > 1:
                mid = (lo + hi) // 2
                end = leg(state, i, mid)
                if end is None:
                    hi = mid
                else:
                    lo, best = mid, (mid, end)
        return best

    def shorter(state, i, last):
        """After a dead end: the one-sample leg (the plan's own arc), unless that was the leg tried."""
        if last <= i + 1:
            return None
        end = leg(state, i, i + 1)
        return None if end is None else (i + 1, end)

    # depth first: the farthest leg from each waypoint; when nothing holds after a waypoint, a
    # shorter leg to it (every sample as a waypoint reproduces the plan, so this ends)
    nodes = [[0, (float(p[0, 0]), float(p[0, 1]), float(h[0])), None]]
    while nodes[-1][0] < n - 1:
        if budget[0] < 0:
            raise ValueError(f"vehicle {label!r}: no thinned route within tolerance {tolerance:g} m found; "
                             f"raise the tolerance")
        i, state, last = nodes[-1]
        got = farthest(state, i) if last is None else shorter(state, i, last)
        if got is None:
            if len(nodes) == 1:
                raise ValueError(f"vehicle {label!r}: no leg from the start holds within tolerance "
                                 f"{tolerance:g} m; raise the tolerance")
            nodes.pop()
            continue
        nodes[-1][2] = got[0]
        nodes.append([got[0], got[1], None])
    idx = np.asarray([nd[0] for nd in nodes])
    flown, done = fly_route(vehicle, path.positions[idx], dt, start_heading=float(h[0]), acceptance=acc,
                            max_steps=4 * len(p) + 100, t0=float(path.times[0]))
    worst = route_deviation(flown, fine) if done else math.inf
    if worst > tolerance:
        raise ValueError(f"vehicle {label!r}: the thinned route strays {worst:.3g} m from the plan, more than "
                         f"the tolerance {tolerance:g} m; raise the tolerance")
    return Route(label, idx, path.positions[idx].copy(), path.times[idx].copy(), vehicle, float(tolerance), acc,
                 worst, flown)


def _check_flyable(plan: Plan, vehicles: Sequence[Vehicle]) -> None:
    if len(plan.paths) != len(vehicles):
        raise ValueError(f"plan has {len(plan.paths)} paths but {len(vehicles)} vehicles were given")
    f = check_plan(plan, vehicles, None, tol=1e-5, check_start=False)
    if not f.ok:
        raise ValueError(f"plan is not flyable for the vehicles: {f.summary(3)}")


def thin_plan(plan: Plan, vehicles: Sequence[Vehicle], tolerance: float = DEFAULT_TOLERANCE) -> tuple[Route, ...]:
    """:func:`thin_path` for every vehicle of a flyable plan (checked with :func:`check_plan`)."""
    _check_flyable(plan, vehicles)
    return tuple(thin_path(p, v, tolerance, name=n) for p, v, n in zip(plan.paths, vehicles, plan.names))


def _page_routes(plan: Plan, vehicles: Sequence[Vehicle], tolerance: float, layers) -> list:
    """:func:`thin_plan` for the html page: each path up to its vehicle's loss; a reason where none is found."""
    from .webmap import flown_until, lost_at

    _check_tolerance(tolerance)
    _check_flyable(plan, vehicles)
    lost = lost_at(layers)
    out: list = []
    for p, v, n in zip(plan.paths, vehicles, plan.names):
        try:
            out.append(thin_path(flown_until(p, lost.get(n)), v, tolerance, name=n))
        except ValueError as exc:  # no route within the tolerance: the page draws the track and says so
            out.append(str(exc))
    return out


def vehicles_from_plan(plan: Plan, altitude: float) -> tuple[Vehicle, ...]:
    """Vehicles inferred from a plan: speed from its steps, turn rate its largest one, at ``altitude`` m.

    For exporting a plan file when no scenario gives the team; the turn rate
    is the plan's largest (at least 0.1 deg/s), a lower bound of the vehicle's,
    so the thinning check is the harder one.
    """
    out = []
    for n, p in zip(plan.names, plan.paths):
        dpsi = np.diff(p.headings)
        chord = np.hypot(*np.diff(p.positions, axis=0).T)
        speed = float(np.median(chord / (p.dt * np.sinc(dpsi / (2 * np.pi)))))
        rate = max(float(np.abs(dpsi).max()) / p.dt, math.radians(0.1))
        out.append(Vehicle(n, speed=speed, max_turn_rate=rate * (1 + 1e-9), altitude=float(altitude),
                           start=tuple(p.positions[0]), heading=float(p.headings[0])))
    return tuple(out)


# --------------------------------------------------------------------------- writers

def _lonlat(world, xy):
    from .geo import to_lonlat

    return to_lonlat(world, xy)


def _ground(world, xy) -> float:
    return float(world.altitude_at(np.asarray(xy, dtype=float)))


def _num(v: float) -> float:
    return float(round(float(v), 9))


def geojson_dict(routes: Sequence[Route], world) -> dict:
    """The GeoJSON FeatureCollection of ``routes`` on ``world`` (module docstring)."""
    feats = []
    for r in routes:
        lon, lat = _lonlat(world, r.waypoints)
        alt = r.vehicle.altitude
        feats.append({
            "type": "Feature",
            "geometry": {"type": "LineString",
                         "coordinates": [[float(a), float(b), float(alt)] for a, b in zip(lon, lat)]},
            "properties": {
                "vehicle": r.name, "times_s": [float(t) for t in r.times], "speed_m_s": float(r.vehicle.speed),
                "altitude_m": float(alt), "max_turn_rate_deg_s": math.degrees(r.vehicle.max_turn_rate),
                "tolerance_m": r.tolerance, "max_deviation_m": r.deviation, "acceptance_radius_m": r.acceptance,
                "crs": world.crs,
            },
        })
    return {"type": "FeatureCollection", "features": feats}


def qgc_plan_dict(route: Route, world) -> dict:
    """The QGroundControl ``.plan`` document of one vehicle's route (module docstring)."""
    lon, lat = _lonlat(world, route.waypoints)
    alt = float(route.vehicle.altitude)
    items = [{
        "autoContinue": True, "command": MAV_CMD_DO_CHANGE_SPEED, "doJumpId": 1, "frame": 2,
        "params": [0, float(route.vehicle.speed), -1, 0, 0, 0, 0], "type": "SimpleItem",
    }]
    for k, (a, b) in enumerate(zip(lat, lon)):
        items.append({
            "AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": QGC_ALTITUDE_MODE_ABSOLUTE,
            "autoContinue": True, "command": MAV_CMD_NAV_WAYPOINT, "doJumpId": k + 2, "frame": MAV_FRAME_GLOBAL,
            "params": [0, float(route.acceptance), 0, None, float(a), float(b), alt], "type": "SimpleItem",
        })
    home_lon, home_lat = (float(c) for c in _lonlat(world, route.waypoints[0]))
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "trajopt_sat",
        "mission": {
            "cruiseSpeed": float(route.vehicle.speed),
            "firmwareType": MAV_AUTOPILOT_GENERIC,
            "globalPlanAltitudeMode": QGC_ALTITUDE_MODE_ABSOLUTE,
            "hoverSpeed": float(route.vehicle.speed),
            "items": items,
            "plannedHomePosition": [home_lat, home_lon, _ground(world, route.waypoints[0])],
            "vehicleType": MAV_TYPE_FIXED_WING,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def wpl_text(route: Route, world) -> str:
    """The ``QGC WPL 110`` text of one vehicle's route (module docstring)."""
    lon, lat = _lonlat(world, route.waypoints)
    alt = float(route.vehicle.altitude)

    def line(i, current, frame, cmd, p1, p2, p3, p4, la, lo, z):
        f = [str(i), str(current), str(frame), str(cmd), f"{p1:.6g}", f"{p2:.6g}", f"{p3:.6g}", f"{p4:.6g}",
             f"{la:.12f}", f"{lo:.12f}", f"{z:.3f}", "1"]
        return "\t".join(f)

    rows = ["QGC WPL 110",
            line(0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, lat[0], lon[0],
                 _ground(world, route.waypoints[0])),
            line(1, 0, 2, MAV_CMD_DO_CHANGE_SPEED, 0, route.vehicle.speed, -1, 0, 0, 0, 0)]
    for k, (a, b) in enumerate(zip(lat, lon)):
        rows.append(line(k + 2, 0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, route.acceptance, 0, 0, a, b, alt))
    return "\n".join(rows) + "\n"


def kml_text(routes: Sequence[Route], world, name: str = "plan") -> str:
    """The KML document of ``routes`` (module docstring)."""
    parts = ['<?xml version="1.0" encoding="UTF-8"?>', '<kml xmlns="http://www.opengis.net/kml/2.2">',
             f"<Document><name>{escape(name)}</name>"]
    for r in routes:
        lon, lat = _lonlat(world, r.waypoints)
        alt = r.vehicle.altitude
        coords = " ".join(f"{a:.12f},{b:.12f},{alt:.3f}" for a, b in zip(lon, lat))
        data = {"speed_m_s": r.vehicle.speed, "altitude_m": alt, "tolerance_m": r.tolerance,
                "max_deviation_m": r.deviation, "times_s": " ".join(f"{t:g}" for t in r.times)}
        ext = "".join(f'<Data name="{k}"><value>{escape(str(v))}</value></Data>' for k, v in data.items())
        parts.append(f"<Placemark><name>{escape(r.name)}</name><ExtendedData>{ext}</ExtendedData>"
                     f"<LineString><altitudeMode>absolute</altitudeMode><coordinates>{coords}</coordinates>"
                     f"</LineString></Placemark>")
    parts.append("</Document></kml>")
    return "\n".join(parts) + "\n"


def per_vehicle_paths(out: FsPath, names: Sequence[str]) -> list[FsPath]:
    """Where a one-mission-per-vehicle format writes: ``out`` for one vehicle, ``STEM_NAME.SUFFIX`` for several."""
    out = FsPath(out)
    if len(names) == 1:
        return [out]
    return [out.with_name(f"{out.stem}_{n}{out.suffix}") for n in names]


def export_plan(plan: Plan, world, vehicles: Sequence[Vehicle], fmt: str, out, *,
                tolerance: float = DEFAULT_TOLERANCE, crs=None, origin=None, layers=None) -> list[FsPath]:
    """Write ``plan`` (made on ``world`` for ``vehicles``) as ``fmt`` to ``out``; returns the files written.

    fmt : one of :data:`FORMATS`; tolerance : m (see the module docstring);
    crs, origin : place a world without a CRS on Earth
    (:func:`trajopt_sat.geo.georeference`); layers : for ``html``, a
    :class:`trajopt_sat.webmap.MapLayers` (prior, threats, a mission's
    detections and tracks; ignored by the other formats). Raises ValueError naming the
    problem (an unknown format, a plan outside the map or not flyable, a map
    without a CRS).
    """
    from .geo import georeference

    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    world = georeference(world, crs, origin)
    xmin, xmax, ymin, ymax = world.bounds
    pos = plan.positions
    m = 1e-6 * max(world.width, world.height)
    outside = (pos[..., 0] < xmin - m) | (pos[..., 0] > xmax + m) | (pos[..., 1] < ymin - m) | (pos[..., 1] > ymax + m)
    if outside.any():
        u, k = (int(v) for v in np.argwhere(outside)[0])
        raise ValueError(f"plan path {plan.names[u]!r} leaves map {world.name!r} at sample {k} "
                         f"({pos[u, k, 0]:.1f}, {pos[u, k, 1]:.1f}) m: is it the plan's map?")
    out = check_output(out, option="out")  # before the thinning: a bad path costs nothing
    if fmt == "html":
        from .webmap import check_layers, html_page, page_data

        check_layers(layers, world)
        routes = _page_routes(plan, vehicles, tolerance, layers)
        atomic_write_text(out, html_page(page_data(plan, routes, world, layers, title=out.stem)))
        return [out]
    routes = thin_plan(plan, vehicles, tolerance)
    if fmt == "geojson":
        atomic_write_text(out, json.dumps(geojson_dict(routes, world)))
        return [out]
    if fmt == "kml":
        atomic_write_text(out, kml_text(routes, world, name=out.stem))
        return [out]
    files = per_vehicle_paths(out, [r.name for r in routes])
    for r, f in zip(routes, files):
        if fmt == "qgc":
            atomic_write_text(f, json.dumps(qgc_plan_dict(r, world), indent=2))
        else:
            atomic_write_text(f, wpl_text(r, world))
    return files


__all__ = ["FORMATS", "SUFFIXES", "DEFAULT_TOLERANCE", "Route", "fly_route", "route_deviation", "thin_path",
           "thin_plan", "vehicles_from_plan", "geojson_dict", "qgc_plan_dict", "wpl_text", "kml_text",
           "per_vehicle_paths", "export_plan"]
