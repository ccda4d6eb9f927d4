"""Plans out: waypoint missions a ground station or an autopilot loads, and maps a GIS opens.

Formats (all WGS84 longitude/latitude, altitudes in metres above sea level):

``geojson``
    One FeatureCollection; one LineString Feature per vehicle whose
    coordinates are ``[lon, lat, alt]`` waypoints, with the properties
    ``vehicle``, ``times_s`` (the plan's time at each waypoint, s from the
    plan's start), ``speed_m_s``, ``altitude_m``, ``max_turn_rate_deg_s``,
    ``tolerance_m``, ``max_deviation_m``, ``acceptance_radius_m``, ``crs``
    (the map's projected CRS) and ``loiters`` (the loiter items: ``after_waypoint``,
    ``command``, ``center`` ``[lon, lat]``, ``radius_m``, ``clockwise``,
    ``turns``, ``seconds``, ``plan_samples``).
``qgc``
    QGroundControl ``.plan`` files (JSON, ``fileType`` ``"Plan"``, ``version``
    1): a mission of a ``MAV_CMD_DO_CHANGE_SPEED`` (178) item setting the
    cruise speed, then one ``MAV_CMD_NAV_WAYPOINT`` (16) item per waypoint,
    frame ``MAV_FRAME_GLOBAL`` (0, altitude above sea level, QGC altitude mode
    2 "absolute"), ``params = [hold 0, acceptance radius, pass radius 0, yaw
    NaN (null), lat, lon, alt]``, and after a waypoint where the plan enters
    an orbit a ``MAV_CMD_NAV_LOITER_TURNS`` (18, ``[whole turns, heading
    required 0, radius, xtrack 1, centre lat, lon, alt]``, the radius positive
    clockwise, negative counter-clockwise, as MAVLink defines it) or
    ``MAV_CMD_NAV_LOITER_TIME`` (19, ``[whole seconds, 0, radius, 1, ...]``)
    item (:func:`mission_items`); ``cruiseSpeed`` is the vehicle's speed and
    ``plannedHomePosition`` its start over the terrain there. The mission
    begins in the air at the plan's first sample (no take-off or landing).
``wpl``
    The MAVLink plain-text mission ``QGC WPL 110``: line 0 is the home
    position (the start), then the speed item and the navigation items (as
    ``qgc``; the yaw written 0), each line 12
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
:func:`thin_path` keeps the samples needed for two things to stay within
``tolerance`` metres of the plan's track (Hausdorff distance, both as
polylines): the route's straight lines and loiter circles
(:func:`route_polyline`, what a line-following L1 autopilot flies and what
the JSBSim flight check flies), and a modelled autopilot flying it (from
waypoint to waypoint at the vehicle's speed and turn rate, steering once
per plan step along the pure-pursuit arc through the next waypoint,
switching legs within the acceptance radius, default
:func:`default_acceptance`, ArduPlane's rule, or once past a waypoint, and
flying loiter items around their circle: :func:`~trajopt_sat.steering.fly_route`).
A plan whose single steps turn too far for their chords is thinned on its
track resampled finer (:func:`chord_factor`). Every export measures both
distances and a tolerance that cannot be met is an error. Where no long leg
holds (S-turns at the turn limit) the waypoints follow the plan's own arcs;
where the plan circles a point it becomes a loiter item
(:func:`find_orbits`). ``tolerance=0`` keeps every sample.
``docs/reference/exports.md`` has the details and the figures.

A plan on a map without a CRS (the built-in synthetic maps) is placed with
:func:`trajopt_sat.geo.georeference` (``crs=`` and ``origin=``) or refused.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path as FsPath
from typing import Sequence
from xml.sax.saxutils import escape

import numpy as np

from .files import atomic_write_text, check_output
from .flight import circle_points, loiter_entry
from .paths import Path, Plan, check_plan, integrate_headings, resample_path, wrap_angle
from .steering import Loiter, _fly_leg, _fly_loiter, fly_route
from .vehicles import Vehicle

FORMATS = ("geojson", "qgc", "wpl", "kml", "html")
SUFFIXES = {"geojson": ".geojson", "qgc": ".plan", "wpl": ".waypoints", "kml": ".kml", "html": ".html"}
DEFAULT_TOLERANCE = 25.0  # m
#: the searches thin_path runs: (legs held to this fraction of the tolerance, arrival heading error allowed as a
#: fraction of min(held tolerance / turn radius, MAX_HEADING_ERROR))
SEARCHES = ((1.0, 1.0), (1.0, 0.25), (0.7, 0.5))
GALLOP_WITHOUT_A_LEG = 8  # samples on: the gallop gives up when no leg up to this one held
BACKTRACK = 8  # shorter legs tried at a dead end before flying the plan's own arcs from the last anchor
MAX_HEADING_ERROR = 0.1  # rad: a leg holds only if it ends this close to the plan's heading (or tolerance/R)
#: plans are thinned on samples whose polyline is within this fraction of the tolerance of their arcs
CHORD_FRACTION = 0.1

#: ArduPlane's L1 navigation defaults (NAVL1_PERIOD, s; NAVL1_DAMPING): :func:`default_acceptance`
L1_PERIOD = 17.0
L1_DAMPING = 0.75
#: how an orbit of the plan is written: LOITER_TURNS items, LOITER_TIME items, or waypoints only
LOITER_MODES = ("turns", "time", "none")

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TURNS = 18
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_GLOBAL = 0
MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_GENERIC = 0
QGC_ALTITUDE_MODE_ABSOLUTE = 2


@dataclass(frozen=True, eq=False)
class Route:
    """One vehicle's thinned mission (immutable).

    indices : (M,) sample of each waypoint (first and last included) on the
    path resampled ``factor`` times finer (exactly, on its arcs: ``factor``
    is 1 unless one step of the plan turns too far for its chord to hold the
    tolerance, :func:`chord_factor`); waypoints : (M, 2) local metres; times :
    (M,) s; flown : the route flown by :func:`fly_route` (flyable);
    deviation : the larger Hausdorff distance to the plan's track of that
    flight and of the route's polyline (:func:`route_polyline`, what a
    line-following autopilot flies), m; acceptance : the acceptance radius
    it was flown with, m; loiters : the
    :class:`~trajopt_sat.steering.Loiter` items, each flown on reaching the
    waypoint ``after`` (written after it); samples : the path ``indices``
    index (the plan's path, resampled ``factor`` times).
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
    loiters: tuple[Loiter, ...] = ()
    factor: int = 1
    samples: Path | None = None


def default_acceptance(vehicle: Vehicle, step: float | None = None) -> float:
    """The acceptance radius (m) exported for ``vehicle`` by default: ``min(turn radius, L1 distance)``.

    ArduPlane completes a waypoint within ``turn_distance = min(WP_RADIUS, L1
    distance)`` of it (for a turn of 90 deg or more; less for gentler turns),
    its L1 distance being ``NAVL1_DAMPING * NAVL1_PERIOD * speed / pi``
    (defaults 0.75 and 17 s: 4.06 s of flight); PX4's L1 controller switches
    at ``min(acceptance radius, L1 distance)`` the same way. With WP_RADIUS set
    to the vehicle's turn radius (ArduPlane's advice: at least the turn
    radius, the controller turns when it needs to), that is this rule.

    step : s between the modelled autopilot's steering steps (the plan's
    ``dt`` / ``substeps``); given, the radius is at most half the distance
    flown in a step, so that waypoints one step apart (the dense waypoints
    of S-turns) are each reached rather than skipped (on a fine grid:
    ArduPlane's turn distance shrinks the same way for the small turn
    angles between such waypoints, ``turn_angle / 90 deg`` of it).
    """
    r = min(vehicle.turn_radius, L1_DAMPING * L1_PERIOD * vehicle.speed / math.pi)
    return float(r if step is None else min(r, 0.5 * vehicle.speed * step))


def _track_distances(points: np.ndarray, track: np.ndarray) -> np.ndarray:
    """Distance of each point (N, 2) to the polyline ``track`` (M, 2) (many points: through an R-tree of its
    segments)."""
    import shapely

    if len(track) < 2:
        return np.hypot(*(np.asarray(points) - np.asarray(track)[0]).T)
    pts = shapely.points(points)
    if len(points) * len(track) < 200_000:
        return shapely.distance(pts, shapely.LineString(track))
    segments = shapely.linestrings(np.stack([track[:-1], track[1:]], axis=1))
    _, dist = shapely.STRtree(segments).query_nearest(pts, return_distance=True, all_matches=False)
    return dist


def route_deviation(flown: Path, path: Path) -> float:
    """Hausdorff distance (m) between a flown track and a planned track (both as polylines of their samples)."""
    d1 = _track_distances(path.positions, flown.positions)
    d2 = _track_distances(flown.positions, path.positions)
    return float(max(d1.max(), d2.max()))


def loiter_ring(loiter: Loiter, prev, speed: float) -> np.ndarray:
    """The points a line-following autopilot flies for ``loiter`` coming from ``prev``: the tangent entry on its
    circle, then a point every 10 deg of its turns (its seconds at ``speed``, for a timed loiter)."""
    r = loiter.radius
    turns = loiter.turns if loiter.seconds is None else loiter.seconds * speed / (2 * math.pi * r)
    a0 = loiter_entry(prev, loiter.center, r, not loiter.clockwise)
    start = np.asarray(loiter.center) + r * np.array([math.cos(a0), math.sin(a0)])
    ring = circle_points(loiter.center, r, a0, (-1 if loiter.clockwise else 1) * 2 * math.pi * turns)
    return np.concatenate([start[None], ring])


def route_polyline(route: Route) -> np.ndarray:
    """(N, 2) the route as a line-following (L1) autopilot flies it: its waypoints joined by straight legs, each
    loiter's circle (:func:`loiter_ring`) after its waypoint -- the route the flight check flies."""
    rings = {lo.after: lo for lo in route.loiters}
    pts = []
    for k, w in enumerate(route.waypoints):
        pts.append(np.asarray(w, dtype=float)[None])
        if k in rings:
            pts.append(loiter_ring(rings[k], w, route.vehicle.speed))
    return np.concatenate(pts)


def _densified(points: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline ``points`` (N, 2) with points added along each segment at most ``spacing`` m apart."""
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(1, int(math.ceil(math.hypot(*(b - a)) / spacing)))
        out.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(out)


def polyline_deviation(points: np.ndarray, path: Path, spacing: float = 1.0) -> float:
    """Hausdorff distance (m) between the polyline ``points`` (its segments, to ``spacing / 2`` m: measured at
    points ``spacing`` apart) and the plan's track (the polyline of its samples)."""
    d1 = _track_distances(path.positions, points)
    d2 = _track_distances(_densified(points, spacing), path.positions)
    return float(max(d1.max(), d2.max()))


def step_sag(path: Path) -> float:
    """The most (m) the polyline of ``path``'s samples cuts inside its arcs: over its steps, ``s (1 - cos(a/2)) / a``
    for a step of length ``s`` turning ``a``."""
    return 0.0 if len(path) < 2 else _sag(*_step_turn(path))


def _step_turn(path: Path) -> tuple[float, float]:
    """``(s, a)``: the length of ``path``'s steps (m) and the most one of them turns (rad)."""
    return (float(np.hypot(*(path.positions[1] - path.positions[0]))),
            float(np.abs(wrap_angle(np.diff(path.headings))).max()))


def _sag(s: float, a: float) -> float:
    return 0.0 if a <= 1e-12 else s * (1 - math.cos(a / 2)) / a


def chord_factor(path: Path, tolerance: float, fraction: float = CHORD_FRACTION) -> int:
    """How many times finer ``path`` is resampled (exactly, on its arcs) before thinning: the least ``f`` for
    which every step's chord strays at most ``fraction`` of the tolerance from the arc (:func:`step_sag`), so
    that the thinner, measuring against the polyline of those samples, measures the plan's arcs to that much
    (and holds the tolerance less it)."""
    if tolerance <= 0 or len(path) < 2:
        return 1
    s, a = _step_turn(path)
    return next((f for f in range(1, 64) if _sag(s / f, a / f) <= fraction * tolerance), 64)


def _check_tolerance(tolerance) -> None:
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not (
            math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a number of metres >= 0, got {tolerance!r}")


def _check_acceptance(acceptance) -> float:
    if isinstance(acceptance, bool) or not isinstance(acceptance, (int, float, np.integer, np.floating)) or not (
            math.isfinite(acceptance) and acceptance > 0):
        raise ValueError(f"acceptance must be a positive number of metres, got {acceptance!r}")
    return float(acceptance)


def _check_loiter(loiter) -> str:
    if loiter not in LOITER_MODES:
        raise ValueError(f"loiter must be one of {', '.join(LOITER_MODES)}, got {loiter!r}")
    return loiter


def thin_path(path: Path, vehicle: Vehicle, tolerance: float = DEFAULT_TOLERANCE, *, name: str | None = None,
              acceptance: float | None = None, substeps: int = 1, loiter: str = "turns") -> Route:
    """Few waypoints (and loiter items) of ``path`` such that :func:`fly_route` through them stays within ``tolerance``.

    path : a flyable path of ``vehicle``; tolerance : m (0 keeps every sample,
    no loiter); acceptance : the acceptance radius flown and exported, m
    (default :func:`default_acceptance` with the steering step; legs also end once past their
    waypoint, as autopilots do); substeps : the modelled autopilot steers
    ``substeps`` times per plan step (default once; more is a faster control
    loop, and slower to thin); loiter : where the plan circles a point,
    ``"turns"`` writes ``MAV_CMD_NAV_LOITER_TURNS``, ``"time"``
    ``MAV_CMD_NAV_LOITER_TIME``, ``"none"`` waypoints only.

    The search (:class:`_Thinning`) goes forward from the start: from each
    waypoint, the farthest sample whose leg holds within the tolerance;
    at a dead end (S-turns at the turn limit leave pursuit no margin),
    shorter legs into the last waypoints, then back 1, 2, 4, ... waypoints
    (at most to the last one reached in the plan's own state, or a loiter's
    end) and on through the plan's constant-turn-rate arcs (each flown
    exactly from the plan's state) past that point. It runs with the
    :data:`SEARCHES` settings and keeps the route of fewest items. The route
    found is flown again whole and its Hausdorff distance to the plan's
    track is ``Route.deviation``. Raises ValueError when no route is
    found (an acceptance radius beyond the plan's step, a tolerance far below
    what the step ``speed*dt`` resolves).
    """
    _check_tolerance(tolerance)
    label = vehicle.name if name is None else name
    _check_loiter(loiter)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    factor = chord_factor(path, float(tolerance))
    if factor > 1:
        path = resample_path(path, vehicle, factor)
    acc = default_acceptance(vehicle, path.dt / substeps) if acceptance is None else _check_acceptance(acceptance)
    if tolerance == 0:
        idx = np.arange(len(path))
        return Route(label, idx, path.positions.copy(), path.times.copy(), vehicle, 0.0, acc, 0.0, None,
                     factor=factor, samples=path)
    found, err = None, None
    for hold, heading in SEARCHES:  # the search is chaotic in its settings: a few of them, the fewest items kept
        try:
            r = _Thinning(path, vehicle, float(tolerance), acc, int(substeps), loiter, label, hold, heading).run()
        except ValueError as exc:
            err = exc
            continue
        if found is None or len(r.indices) + len(r.loiters) < len(found.indices) + len(found.loiters):
            found = r
    if found is None:
        raise err
    return replace(found, factor=factor, samples=path)


def _fit_circle(pts: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares circle through ``pts`` (N, 2): centre, radius, largest radial residual (m)."""
    mean = pts.mean(axis=0)
    q = pts - mean
    A = np.column_stack([2 * q, np.ones(len(q))])
    sol = np.linalg.lstsq(A, (q ** 2).sum(axis=1), rcond=None)[0]
    c = sol[:2]
    r = math.sqrt(max(sol[2] + float(c @ c), 0.0))
    return c + mean, r, float(np.abs(np.hypot(*(q - c).T) - r).max())


def find_orbits(path: Path, vehicle: Vehicle, fit: float) -> list[Loiter]:
    """Where ``path`` circles a point: runs of one turning direction of at least one whole turn on a circle.

    From each sample, the most whole turns ``N >= 1`` of heading change
    without a reversal whose samples all lie within ``fit`` metres of one
    circle (least squares); the orbit found is skipped over. Returns
    :class:`~trajopt_sat.steering.Loiter` items (``after`` unset, ``start``
    the entry sample, ``end`` the sample after the ``N`` turns, never the
    last; radius at least the vehicle's turn radius, rounded to 1 cm).
    """
    h = np.unwrap(path.headings)
    p = path.positions
    n = len(h)
    s = np.sign(np.where(np.abs(np.diff(h)) > 1e-12, np.diff(h), 0.0))
    nxt = {+1: np.full(n, n - 1), -1: np.full(n, n - 1)}  # next step index >= i turning each way
    for k in range(n - 2, -1, -1):
        for sg in (+1, -1):
            nxt[sg][k] = k if s[k] == sg else nxt[sg][k + 1]
    out: list[Loiter] = []
    i = 0
    while i < n - 2:
        if s[i] == 0:  # an orbit starts where the turning does
            i += 1
            continue
        sg = +1 if nxt[+1][i] <= nxt[-1][i] else -1
        e = min(nxt[-sg][i], n - 2)  # samples i..e turn one way (the last sample is never an orbit's end)
        turned = np.abs(h[i:e + 1] - h[i])
        best = None
        for N in range(int(turned[-1] // (2 * math.pi)), 0, -1):
            j = i + int(np.searchsorted(turned, 2 * math.pi * N - 1e-9))
            c, r, resid = _fit_circle(p[i:j + 1])
            if resid <= fit:
                best = Loiter(after=-1, center=(float(c[0]), float(c[1])),
                              radius=math.ceil(max(r, vehicle.turn_radius) * 100) / 100,
                              clockwise=sg < 0, turns=N, start=i, end=j)
                break
        if best is None:
            i += 1
            continue
        out.append(best)
        i = best.end
    return out


class _Thinning:
    """:func:`thin_path`'s search on one path (see there); :meth:`run` returns the :class:`Route`.

    A node is ``[sample, state, exact, loiter, resume, a, before, covered, cap]``:
    the waypoint's plan sample, the state the vehicle leaves it in (after
    its loiter, if any), whether that state is the plan's own there, the
    loiter item, the sample the next leg starts from, the point the next
    leg's finish line is measured from, (with a loiter) the node without it,
    whether the resume sample is already within the tolerance of the flight
    so far, and the farthest sample its next leg may go to (lowered when a
    leg from it led to a dead end).
    """

    def __init__(self, path, vehicle, tolerance, acc, substeps, loiter, label, hold=1.0, heading=1.0):
        self.path, self.v, self.tol, self.acc, self.m, self.label = path, vehicle, tolerance, acc, substeps, label
        self.fine = resample_path(path, vehicle, substeps) if substeps > 1 else path
        self.sag = step_sag(self.fine)  # the samples' polyline is within this of the plan's arcs
        self.target = hold * tolerance - self.sag  # legs and loiters hold to this (the route: the tolerance)
        self.mode = loiter
        self.p, self.h, self.dt = self.fine.positions, self.fine.headings, self.fine.dt
        self.n = len(path)
        self.dpsi_max = heading * min(self.target / vehicle.turn_radius, MAX_HEADING_ERROR)
        self.orbits = {} if loiter == "none" else {o.start: o for o in find_orbits(path, vehicle, tolerance)}
        self.arc_end = self._arc_ends()

    def _arc_ends(self) -> np.ndarray:
        """For each sample, the last sample of the plan's constant-turn-rate arc from it (under 120 deg of turn)."""
        h = np.unwrap(self.path.headings)
        d = np.diff(h)
        out = np.arange(1, self.n + 1)
        out[-1] = self.n - 1
        for i in range(self.n - 3, -1, -1):
            j = out[i + 1]
            same = abs(d[i] - d[i + 1]) <= 1e-9 * max(abs(d[i]), 1e-12) + 1e-12
            out[i] = j if same and abs(h[j] - h[i]) < 2 * math.pi / 3 else i + 1
        return out

    def leg(self, node, j, dpsi_max=None, chord=True):
        """``(state, covered)`` at sample ``j`` flying the leg from ``node`` when it holds, else None.

        The plan's samples from the node's (unless its arriving leg or loiter covered it) up to ``j``
        must lie within the tolerance of this leg's flight, but ``j``'s own may be left to the next leg
        (the leg ends up to the acceptance radius before it), except the last's; ``covered`` says whether
        this leg covered it.
        """
        m, p = self.m, self.p
        A, B = node[4] * m, j * m
        if chord and not self._chord_holds(node[5], A, B):
            return None
        end, hs, ok = _fly_leg(self.v, node[1], node[5], p[B], self.dt, self.acc, 4 * (B - A) + 20 * m)
        limit = self.dpsi_max if dpsi_max is None else dpsi_max
        if not ok or abs(float(wrap_angle(end[2] - self._heading_near(end, B)))) > limit:
            return None
        flown = integrate_headings(np.array(node[1][:2]), np.array([node[1][2]] + hs), self.v.speed, self.dt)
        lo, hi = max(A - m, 0), min(B + m + 1, len(p))
        if _track_distances(flown, p[lo:hi]).max() > self.target:
            return None
        d = _track_distances(p[A + (m if node[7] else 0):B + 1], flown)
        covered = bool(d[-1] <= self.target)
        if (d[:-1] > self.target).any() or (j == self.n - 1 and not covered):
            return None
        return end, covered

    def _heading_near(self, state, B) -> float:
        """The plan's heading where a leg to sample ``B`` ending at ``state`` (up to the acceptance radius short
        of it) is: on the arc into ``B``, as far before it as ``state`` is from it."""
        if B == 0:
            return float(self.h[0])
        short = math.hypot(state[0] - self.p[B, 0], state[1] - self.p[B, 1]) / (self.v.speed * self.dt)
        return float(self.h[B] - min(short, 1.0) * wrap_angle(self.h[B] - self.h[B - 1]))

    def _chord_holds(self, a, A, B) -> bool:
        """The straight line from ``a`` to the plan's sample ``B`` (what a line-following autopilot flies) within
        the tolerance of the plan's samples ``A..B``, and they of it.

        From the plan's sample ``A`` the second follows from the first: the plan's polyline from ``A`` to ``B``
        passes within the tolerance of the line at every point of it (the distance to a line is convex along a
        segment). From elsewhere (a loiter's end) the line is checked at points ``spacing`` apart, against
        the tolerance less half the spacing (the distance changes at most that much between them).
        """
        p, spacing = self.p, 0.1 * self.target
        line = np.stack([np.asarray(a, dtype=float), p[B]])
        if _track_distances(p[A:B + 1], line).max() > self.target:
            return False
        if math.hypot(*(line[0] - p[A])) <= 1e-9:
            return True
        lo, hi = max(A - self.m, 0), min(B + self.m + 1, len(p))
        return _track_distances(_densified(line, spacing), p[lo:hi]).max() <= self.target - 0.5 * spacing

    def _holds(self, flown, A, B) -> bool:
        """Flown samples within the tolerance of the plan near ``A..B``, and the plan's there of the flown track."""
        lo, hi = max(A - self.m, 0), min(B + self.m + 1, len(self.p))
        return (_track_distances(flown, self.p[lo:hi]).max() <= self.target
                and _track_distances(self.p[A:B + 1], flown).max() <= self.target)

    def loiter(self, node, orbit):
        """``node`` with ``orbit`` flown from it as a loiter item when that holds, else None."""
        m = self.m
        item = orbit if self.mode == "turns" else replace(
            orbit, seconds=float(round(orbit.turns * 2 * math.pi * orbit.radius / self.v.speed)))
        steps = 2 * (orbit.end - orbit.start) * m + 20 * m
        end, hs, ok = _fly_loiter(self.v, node[1], item, self.dt, steps)
        if not ok:
            return None
        flown = integrate_headings(np.array(node[1][:2]), np.array([node[1][2]] + hs), self.v.speed, self.dt)
        if not self._holds(flown, orbit.start * m, orbit.end * m):
            return None
        return [node[0], end, False, item, orbit.end, np.array(end[:2]), None, True, self.n - 1]

    def farthest(self, node, limit):
        """The farthest ``(j, state)`` up to ``limit`` whose leg holds: 1, 2, 4, ... samples on (all of them:
        whether a leg holds is not monotone in its length), then bisect beyond the farthest that held."""
        i = node[4]
        best, bad, step = None, None, 1
        while True:
            j = min(limit, i + step)
            end = self.leg(node, j)
            if end is not None:
                best, bad = (j, end), None
            elif bad is None:
                bad = j
            if j == limit or (best is None and step >= GALLOP_WITHOUT_A_LEG):
                break
            step *= 2
        if best is not None and bad is not None:
            lo, hi = best[0], bad
            while hi - lo > 1:
                mid = (lo + hi) // 2
                end = self.leg(node, mid)
                if end is None:
                    hi = mid
                else:
                    lo, best = mid, (mid, end)
        return best

    def along_arcs(self, node, limit):
        """The nodes of the leg along the plan's own arc from ``node`` (exact from the plan's state), through
        the fewest samples on it that keep the straight lines between them within the tolerance
        (:meth:`_stops`: a line-following autopilot flies those lines), each leg flown by the model from
        the last; else the one-sample leg; None if neither holds."""
        i = node[4]
        for j in dict.fromkeys((min(int(self.arc_end[i]), limit), i + 1)):
            via = self._stops(node[5], i, j)
            if via is None:
                continue
            out, last = [], node
            for k in via + [j]:
                got = self.leg(last, k, MAX_HEADING_ERROR, chord=False)
                if got is None:
                    break
                last = self._plain_node(k, *got)
                out.append((k, got))
            else:
                return out
        return None

    def _stops(self, a, i, j):
        """The fewest samples between ``i`` and ``j`` (greedily, each the farthest whose line from the last
        holds, :meth:`_chord_holds`) for the line from ``a`` through them to ``j``; None if none does."""
        m, via, start = self.m, [], a
        while True:
            if self._chord_holds(start, i * m, j * m):
                return via
            k = next((k for k in range(j - 1, i, -1) if self._chord_holds(start, i * m, k * m)), None)
            if k is None:
                return None
            via.append(k)
            i, start = k, self.p[k * m]

    def exact(self, j, state) -> bool:
        P, psi = self.p[j * self.m], self.h[j * self.m]
        return math.hypot(state[0] - P[0], state[1] - P[1]) <= 1e-3 and abs(float(wrap_angle(state[2] - psi))) <= 1e-6

    def run(self) -> Route:
        n, p, h = self.n, self.p, self.h
        nodes = [[0, (float(p[0, 0]), float(p[0, 1]), float(h[0])), True, None, 0, p[0], None, True, n - 1]]
        st = {"dense_until": 0, "tried": set(), "frontier": -1, "retries": 0, "level": 0}
        self.stuck = 0
        for _ in range(20 * n):  # each dead end shortens a leg, moves dense_until on, drops a loiter or raises
            if nodes[-1][4] >= n - 1:
                return self._route(nodes)
            node, du = nodes[-1], st["dense_until"]
            i = node[4]
            limit = min([s for s in self.orbits if s > i and s >= du] + [n - 1])
            legs = None
            if i < du:
                legs = self.along_arcs(node, limit)
            elif min(limit, node[8]) > i:
                got = self.farthest(node, min(limit, node[8]))
                legs = None if got is None else [got]
            if legs is not None:
                nodes += [self._node(got, du) for got in legs]
            else:
                self.stuck += 1
                self._dead_end(nodes, i, st)
        raise ValueError(f"vehicle {self.label!r}: no thinned route within tolerance {self.tol:g} m found; raise "
                         f"the tolerance")

    def _dead_end(self, nodes, i, st) -> None:
        """No leg from the last node (at sample ``i``): change ``nodes`` and the search state ``st`` to go on.

        First a shorter leg into the last waypoint (:data:`BACKTRACK` times per new farthest sample), then
        back 1, 2, 4, ... waypoints, at most to the last anchor (a node in the plan's own state, or a
        loiter's end), and along the plan's own arcs past ``i``; stuck on those from the anchor, its loiter
        is dropped, or ValueError.
        """
        node = nodes[-1]
        if i > st["frontier"]:
            st.update(frontier=i, retries=BACKTRACK, level=0)
        if i >= st["dense_until"] and st["retries"] > 0 and len(nodes) > 1 and nodes[-2][3] is None:
            st["retries"] -= 1
            nodes.pop()
            nodes[-1][8] = node[0] - 1
            return
        anchor = max(q for q, nd in enumerate(nodes) if nd[2] or nd[3] is not None)
        k = max(anchor, len(nodes) - 1 - 2 ** st["level"])
        st["level"] += 1
        if k == anchor and (anchor, st["frontier"]) in st["tried"] or k == len(nodes) - 1 and i < st["dense_until"]:
            if nodes[anchor][3] is None:
                raise ValueError(f"vehicle {self.label!r}: no leg from plan sample {i} holds within tolerance "
                                 f"{self.tol:g} m with acceptance radius {self.acc:g} m (is it beyond the plan's "
                                 f"step of {self.v.speed * self.path.dt:.4g} m?); lower the acceptance radius or "
                                 f"raise the tolerance")
            self.orbits.pop(nodes[anchor][3].start, None)  # the loiter's end leads nowhere: waypoints there
            nodes[anchor:] = [nodes[anchor][6]]
            return
        if k == anchor:
            st["tried"].add((anchor, st["frontier"]))
        del nodes[k + 1:]
        st["dense_until"] = max(st["dense_until"], i + 1)

    def _plain_node(self, j, end, covered):
        """The node of a waypoint at sample ``j`` left in state ``end`` (no loiter)."""
        return [j, end, self.exact(j, end), None, j, self.p[j * self.m], None, covered, self.n - 1]

    def _node(self, got, dense_until):
        """The node reached by a leg ``got = (j, state)``, with the loiter of an orbit starting there if it holds."""
        j, (end, covered) = got
        nd = self._plain_node(j, end, covered)
        if j in self.orbits and j >= dense_until:
            lo = self.loiter(nd, self.orbits[j])
            if lo is not None:
                lo[6] = nd
                return lo
        return nd

    def _route(self, nodes) -> Route:
        idx = np.asarray([nd[0] for nd in nodes])
        loiters = tuple(replace(nd[3], after=k) for k, nd in enumerate(nodes) if nd[3] is not None)
        path, v = self.path, self.v
        flown, done = fly_route(v, path.positions[idx], self.dt, start_heading=float(self.h[0]), acceptance=self.acc,
                                max_steps=4 * len(self.p) + 100, t0=float(path.times[0]), loiters=loiters)
        route = Route(self.label, idx, path.positions[idx].copy(), path.times[idx].copy(), v, self.tol, self.acc,
                      math.inf, flown, loiters)
        line = polyline_deviation(route_polyline(route), self.fine, 0.05 * self.tol) if done else math.inf
        worst = max(route_deviation(flown, self.fine), line) + self.sag if done else math.inf  # to the arcs
        if worst > self.tol * (1 + 1e-9):
            raise ValueError(f"vehicle {self.label!r}: the thinned route strays {worst:.3g} m from the plan, more "
                             f"than the tolerance {self.tol:g} m; raise the tolerance")
        return replace(route, deviation=worst)


def _check_flyable(plan: Plan, vehicles: Sequence[Vehicle]) -> None:
    if len(plan.paths) != len(vehicles):
        raise ValueError(f"plan has {len(plan.paths)} paths but {len(vehicles)} vehicles were given")
    f = check_plan(plan, vehicles, None, tol=1e-5, check_start=False)
    if not f.ok:
        raise ValueError(f"plan is not flyable for the vehicles: {f.summary(3)}")


def thin_plan(plan: Plan, vehicles: Sequence[Vehicle], tolerance: float = DEFAULT_TOLERANCE, *,
              acceptance: float | None = None, loiter: str = "turns") -> tuple[Route, ...]:
    """:func:`thin_path` for every vehicle of a flyable plan (checked with :func:`check_plan`).

    acceptance : m, one radius for every vehicle (default each vehicle's :func:`default_acceptance`);
    loiter : as :func:`thin_path`.
    """
    _check_flyable(plan, vehicles)
    if acceptance is not None:
        _check_acceptance(acceptance)
    return tuple(thin_path(p, v, tolerance, name=n, acceptance=acceptance, loiter=loiter)
                 for p, v, n in zip(plan.paths, vehicles, plan.names))


def _page_routes(plan: Plan, vehicles: Sequence[Vehicle], tolerance: float, layers, acceptance=None,
                 loiter="turns") -> list:
    """:func:`thin_plan` for the html page: each path up to its vehicle's loss; a reason where none is found."""
    from .webmap import flown_until, lost_at

    _check_tolerance(tolerance)
    _check_flyable(plan, vehicles)
    lost = lost_at(layers)
    out: list = []
    for p, v, n in zip(plan.paths, vehicles, plan.names):
        try:
            out.append(thin_path(flown_until(p, lost.get(n)), v, tolerance, name=n, acceptance=acceptance,
                                 loiter=loiter))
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
                "crs": world.crs, "loiters": _loiter_dicts(r, world),
            },
        })
    return {"type": "FeatureCollection", "features": feats}


def mission_items(route: Route, world) -> list[tuple[int, list, float, float]]:
    """The route's navigation items in order: ``(command, [p1, p2, p3, p4], lat, lon)``.

    A waypoint is ``MAV_CMD_NAV_WAYPOINT`` ``[hold 0, acceptance radius,
    pass radius 0, yaw NaN]``; a loiter after it ``MAV_CMD_NAV_LOITER_TURNS``
    ``[turns, heading required 0, radius (positive clockwise), xtrack 1]``
    or ``MAV_CMD_NAV_LOITER_TIME`` ``[seconds, 0, radius, 1]`` at its centre.
    """
    lon, lat = _lonlat(world, route.waypoints)
    by_wp = {lo.after: lo for lo in route.loiters}
    out: list[tuple[int, list, float, float]] = []
    for k, (a, b) in enumerate(zip(lat, lon)):
        out.append((MAV_CMD_NAV_WAYPOINT, [0.0, float(route.acceptance), 0.0, math.nan], float(a), float(b)))
        if k in by_wp:
            lo = by_wp[k]
            c_lon, c_lat = (float(c) for c in _lonlat(world, np.array(lo.center)))
            first = float(lo.turns) if lo.seconds is None else float(lo.seconds)
            out.append((lo.command, [first, 0.0, float(lo.signed_radius), 1.0], c_lat, c_lon))
    return out


def _loiter_dicts(route: Route, world) -> list[dict]:
    """The route's loiter items as GeoJSON / KML properties (centre ``[lon, lat]``)."""
    out = []
    for lo in route.loiters:
        c_lon, c_lat = (float(c) for c in _lonlat(world, np.array(lo.center)))
        out.append({"after_waypoint": int(lo.after), "command": lo.command, "center": [c_lon, c_lat],
                    "radius_m": float(lo.radius), "clockwise": bool(lo.clockwise), "turns": int(lo.turns),
                    "seconds": lo.seconds, "plan_samples": [int(lo.start), int(lo.end)]})
    return out


def qgc_plan_dict(route: Route, world) -> dict:
    """The QGroundControl ``.plan`` document of one vehicle's route (module docstring)."""
    alt = float(route.vehicle.altitude)
    items = [{
        "autoContinue": True, "command": MAV_CMD_DO_CHANGE_SPEED, "doJumpId": 1, "frame": 2,
        "params": [0, float(route.vehicle.speed), -1, 0, 0, 0, 0], "type": "SimpleItem",
    }]
    for k, (cmd, prm, a, b) in enumerate(mission_items(route, world)):
        items.append({
            "AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": QGC_ALTITUDE_MODE_ABSOLUTE,
            "autoContinue": True, "command": cmd, "doJumpId": k + 2, "frame": MAV_FRAME_GLOBAL,
            "params": [None if math.isnan(x) else x for x in prm] + [a, b, alt], "type": "SimpleItem",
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
        f = [str(i), str(current), str(frame), str(cmd), *(_param(x) for x in (p1, p2, p3, p4)),
             f"{la:.12f}", f"{lo:.12f}", f"{z:.3f}", "1"]
        return "\t".join(f)

    rows = ["QGC WPL 110",
            line(0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, lat[0], lon[0],
                 _ground(world, route.waypoints[0])),
            line(1, 0, 2, MAV_CMD_DO_CHANGE_SPEED, 0, route.vehicle.speed, -1, 0, 0, 0, 0)]
    for k, (cmd, prm, a, b) in enumerate(mission_items(route, world)):
        rows.append(line(k + 2, 0, MAV_FRAME_GLOBAL, cmd, *[0.0 if math.isnan(x) else x for x in prm], a, b, alt))
    return "\n".join(rows) + "\n"


def _param(x: float) -> str:
    """A WPL parameter: 8 significant digits (a float32 holds about 7)."""
    return f"{float(x):.8g}"


def kml_text(routes: Sequence[Route], world, name: str = "plan") -> str:
    """The KML document of ``routes`` (module docstring)."""
    parts = ['<?xml version="1.0" encoding="UTF-8"?>', '<kml xmlns="http://www.opengis.net/kml/2.2">',
             f"<Document><name>{escape(name)}</name>"]
    for r in routes:
        lon, lat = _lonlat(world, r.waypoints)
        alt = r.vehicle.altitude
        coords = " ".join(f"{a:.12f},{b:.12f},{alt:.3f}" for a, b in zip(lon, lat))
        data = {"speed_m_s": r.vehicle.speed, "altitude_m": alt, "tolerance_m": r.tolerance,
                "max_deviation_m": r.deviation, "acceptance_radius_m": r.acceptance,
                "times_s": " ".join(f"{t:g}" for t in r.times), "loiters": json.dumps(_loiter_dicts(r, world))}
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
                tolerance: float = DEFAULT_TOLERANCE, crs=None, origin=None, layers=None,
                acceptance: float | None = None, loiter: str = "turns") -> list[FsPath]:
    """Write ``plan`` (made on ``world`` for ``vehicles``) as ``fmt`` to ``out``; returns the files written.

    fmt : one of :data:`FORMATS`; tolerance : m (see the module docstring);
    acceptance : the waypoints' acceptance radius, m (default each vehicle's
    :func:`default_acceptance`); loiter : ``"turns"``, ``"time"`` or
    ``"none"`` (:func:`thin_path`);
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
    if acceptance is not None:
        _check_acceptance(acceptance)
    _check_loiter(loiter)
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
        routes = _page_routes(plan, vehicles, tolerance, layers, acceptance, loiter)
        atomic_write_text(out, html_page(page_data(plan, routes, world, layers, title=out.stem)))
        return [out]
    routes = thin_plan(plan, vehicles, tolerance, acceptance=acceptance, loiter=loiter)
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


__all__ = ["FORMATS", "SUFFIXES", "DEFAULT_TOLERANCE", "LOITER_MODES", "Loiter", "Route", "default_acceptance",
           "find_orbits", "fly_route", "route_deviation", "route_polyline", "polyline_deviation", "chord_factor",
           "step_sag",
           "loiter_ring", "thin_path", "thin_plan", "vehicles_from_plan",
           "geojson_dict", "mission_items", "qgc_plan_dict", "wpl_text", "kml_text", "per_vehicle_paths",
           "export_plan"]
