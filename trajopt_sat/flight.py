"""Flying a waypoint route in JSBSim: an aircraft model and a small autopilot, independent of the planner.

The toolkit's paths are Dubins-like (constant speed, bounded turn rate) and
its exports are thinned against its own pure-pursuit model of an autopilot
(:func:`trajopt_sat.export.fly_route`). This module flies the same waypoints
with a flight-dynamics model instead: `JSBSim <https://jsbsim.sourceforge.net>`_
(the ``jsbsim`` package, optional extra ``flight``; imported only inside the
functions here) and one of the aircraft it ships, steered by the autopilot
below on JSBSim's own control channels (``fcs/aileron-cmd-norm``,
``fcs/elevator-cmd-norm``, ``fcs/rudder-cmd-norm``,
``fcs/throttle-cmd-norm``).

**Aircraft** (:func:`aircraft_for`): ``c172x`` (Cessna 172) for vehicles
faster than 30 m/s -- Chapter 3's 100 kt (51.4 m/s) at 3,000 m is its cruise
at about 78 % throttle; ``J3Cub`` (Piper J-3 Cub) for slower ones -- the
park's 50 mph (22.4 m/s) at 3,000 m trims at 67 % throttle with the mixture
leaned (it trims from 20 to 36 m/s there). The park's vehicles are
helicopters, but the toolkit plans them as fixed-wing (constant speed,
6 deg/s); JSBSim's ``ah1s`` helicopter does not trim at 22 m/s
(``simulation/do_simple_trim`` fails and the state diverges to NaN) and
flying it needs a rotorcraft autopilot, so a fixed-wing aircraft at the
park's speed flies the park's missions.

**Autopilot** (:class:`Autopilot`), run every ``1/control_hz`` s:

* *lateral*: L1 guidance (Park, Deyst & How 2004) on the route as a
  polyline: the reference point is ``L1 = damping * period * V / pi`` m
  (ArduPlane's rule) along the route ahead of the aircraft's projection on
  its current leg (continuing over the next legs, so turns are anticipated);
  the lateral acceleration ``2 V^2 sin(eta) / d`` (``eta`` the angle from the
  ground velocity to the reference point, ``d`` its distance) becomes a turn
  rate command ``a / V``, limited to the vehicle's ``max_turn_rate`` (times
  ``turn_rate_factor``, default 1); a turn-rate loop makes it a bank command
  (the coordinated-turn bank ``atan(v omega / g)`` plus a PI correction on
  JSBSim's heading rate, so the aircraft turns at the vehicle's limit, not
  at a bank that only nominally gives it); an aileron PID loop on the bank
  and a rudder loop on the sideslip follow it;
* *altitude hold*: a pitch command from the altitude error and the climb
  rate (limited to +-8 deg), an elevator PI-D loop on the pitch;
* *speed hold*: a throttle PI loop on the true airspeed (the vehicle's speed:
  in wind the ground speed differs, as on a real autopilot), or with
  ``ground_speed`` on the airspeed that holds the ground speed (within 1-1.25
  times the mission's speed: raised into a headwind, never lowered). A flight that strays 300 m from its
  altitude is refused (ValueError): the autopilot lost the aircraft.

A leg is done within the acceptance radius of its end or once past it (the
line through the end perpendicular to the leg), as
:func:`~trajopt_sat.export.fly_route` does, or once the aircraft is nearer
the next leg than this one (the guidance looks ahead and cuts a sharp
corner; without this rule it circles a waypoint it cut, for good). After the last waypoint the
aircraft circles it (radius 1.5 turn radii) until the flight ends.

Positions are local metres of the map (``world.crs`` and ``world.origin``,
as the exports use, through pyproj): JSBSim flies on the WGS84 ellipsoid and
its latitude and longitude are projected at every control step. A steady
wind is ``(speed m/s, direction it blows from, degrees clockwise from true
north)``.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

FT = 0.3048  # m
KT = 1852.0 / 3600.0  # m/s
G0 = 9.80665  # m/s^2
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3


def _need_jsbsim():
    try:
        import jsbsim
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the flight check needs JSBSim: pip install 'trajopt_sat[flight]' (jsbsim, pymavlink)"
                          ) from exc
    jsbsim.FGJSBBase().debug_lvl = 0  # no start-up banner on stdout
    return jsbsim


@dataclass(frozen=True)
class Autopilot:
    """The autopilot's gains and limits (SI; angles in rad).

    l1_period, l1_damping : L1 guidance (period s, damping); the reference
    distance is ``l1_damping * l1_period * V / pi``. rate_kp, rate_ki : bank
    per rad/s of turn-rate error, per rad of its integral (on top of the
    coordinated-turn bank ``atan(V omega / g)``).
    bank_kp, bank_ki, bank_kd : aileron per rad of bank error, per rad s of its
    integral, per rad/s of roll rate.
    yaw_k : rudder per rad of sideslip. pitch_kp, pitch_ki, pitch_kd : elevator
    per rad of pitch error, per rad s of its integral, per rad/s of pitch rate.
    alt_kp, alt_kd : pitch command per m of altitude error, per m/s of climb
    rate; max_pitch : its limit. speed_kp, speed_ki : throttle per m/s of
    airspeed error, per m of its integral. turn_rate_factor : the turn-rate
    command is limited to ``turn_rate_factor * max_turn_rate`` (1: the vehicle's
    own limit).
    """

    l1_period: float = 14.0
    l1_damping: float = 0.75
    rate_kp: float = 0.0
    rate_ki: float = 0.3
    bank_kp: float = 2.0
    bank_ki: float = 0.5
    bank_kd: float = 0.3
    yaw_k: float = 2.0
    pitch_kp: float = 4.0
    pitch_ki: float = 1.0
    pitch_kd: float = 1.0
    alt_kp: float = 0.01
    alt_kd: float = 0.05
    max_pitch: float = math.radians(8.0)
    speed_kp: float = 0.1
    speed_ki: float = 0.01
    turn_rate_factor: float = 1.0

    def __post_init__(self) -> None:
        for f in self.__dataclass_fields__:
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ValueError(f"autopilot {f} must be a number >= 0, got {v!r}")
        if self.l1_period <= 0 or self.turn_rate_factor <= 0:
            raise ValueError(f"autopilot l1_period and turn_rate_factor must be > 0, got {self.l1_period!r}, "
                             f"{self.turn_rate_factor!r}")


@dataclass(frozen=True)
class FlightSettings:
    """How a flight is simulated.

    aircraft : a JSBSim model name (None: :func:`aircraft_for`); sim_hz :
    JSBSim's integration rate; control_hz : the autopilot's rate (a divisor
    of ``sim_hz``); record_hz : the rate of the recorded track (a divisor of
    ``control_hz``); wind : None or ``(speed m/s, from deg)``; autopilot :
    :class:`Autopilot`.
    """

    aircraft: str | None = None
    sim_hz: float = 30.0
    control_hz: float = 10.0
    record_hz: float = 1.0
    wind: tuple[float, float] | None = None
    ground_speed: bool | None = None
    autopilot: Autopilot = field(default_factory=Autopilot)

    def __post_init__(self) -> None:
        for f in ("sim_hz", "control_hz", "record_hz"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"flight {f} must be a positive number (Hz), got {v!r}")
        for a, b in (("sim_hz", "control_hz"), ("control_hz", "record_hz")):
            r = getattr(self, a) / getattr(self, b)
            if abs(r - round(r)) > 1e-9 or round(r) < 1:
                raise ValueError(f"flight {b} = {getattr(self, b)!r} must divide {a} = {getattr(self, a)!r}")
        if self.wind is not None:
            w = tuple(self.wind)
            if len(w) != 2 or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in w) or w[0] < 0:
                raise ValueError(f"wind must be (speed m/s >= 0, from deg), got {self.wind!r}")


@dataclass(frozen=True, eq=False)
class Flight:
    """One simulated flight (immutable).

    times : (K,) s from the route's start; positions : (K, 2) local m;
    altitude : (K,) m above sea level; airspeed : (K,) m/s (true); bank : (K,)
    rad; lonlat : (K, 2) WGS84 degrees. done_time : s when the last waypoint
    was reached (None if never); aircraft : the JSBSim model; steps : JSBSim
    steps run; wall_time : s.
    """

    times: np.ndarray
    positions: np.ndarray
    altitude: np.ndarray
    airspeed: np.ndarray
    bank: np.ndarray
    lonlat: np.ndarray
    done_time: float | None
    aircraft: str
    steps: int
    wall_time: float


def aircraft_for(speed: float) -> str:
    """The shipped JSBSim model that flies ``speed`` m/s (module docstring): ``c172x`` or ``J3Cub``."""
    if not (math.isfinite(speed) and 18.0 <= speed <= 62.0):
        raise ValueError(f"no shipped aircraft for a speed of {speed!r} m/s: the flight check flies 18-30 m/s "
                         f"(J3Cub) and 30-62 m/s (c172x); give settings.aircraft")
    return "J3Cub" if speed < 30.0 else "c172x"


class LocalFrame:
    """WGS84 <-> the map's local metres, cached transformers (one call per control step)."""

    def __init__(self, world) -> None:
        import pyproj

        if world.crs is None:
            raise ValueError(f"map {world.name!r} has no CRS: place it (trajopt_sat.geo.georeference) to fly on it")
        self.fwd = pyproj.Transformer.from_crs("EPSG:4326", world.crs, always_xy=True)
        self.inv = pyproj.Transformer.from_crs(world.crs, "EPSG:4326", always_xy=True)
        self.geod = pyproj.Geod(ellps="WGS84")
        self.origin = np.asarray(world.origin, dtype=float)

    def local(self, lon, lat) -> np.ndarray:
        X, Y = self.fwd.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        return np.stack([np.asarray(X) - self.origin[0], np.asarray(Y) - self.origin[1]], axis=-1)

    def lonlat(self, xy) -> tuple[float, float]:
        xy = np.asarray(xy, dtype=float)
        lon, lat = self.inv.transform(xy[0] + self.origin[0], xy[1] + self.origin[1])
        return float(lon), float(lat)

    def state(self, lon: float, lat: float, v_north: float, v_east: float) -> tuple[np.ndarray, np.ndarray]:
        """Local position and ground velocity (m, m/s) from geodetic position and NE velocity."""
        s2 = math.sin(math.radians(lat)) ** 2
        w = 1.0 - WGS84_E2 * s2
        m = WGS84_A * (1 - WGS84_E2) / w ** 1.5
        n = WGS84_A / math.sqrt(w)
        dlat = math.degrees(v_north / m)
        dlon = math.degrees(v_east / (n * math.cos(math.radians(lat))))
        p = self.local([lon, lon + dlon], [lat, lat + dlat])
        return p[0], p[1] - p[0]

    def azimuth(self, a, b) -> float:
        """True course (deg clockwise from north) from local point ``a`` to ``b``."""
        lo1, la1 = self.lonlat(a)
        lo2, la2 = self.lonlat(b)
        return float(self.geod.inv(lo1, la1, lo2, la2)[0])


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    seg = b - a
    L2 = seg[0] * seg[0] + seg[1] * seg[1]
    u = 0.0 if L2 == 0 else min(max(((p[0] - a[0]) * seg[0] + (p[1] - a[1]) * seg[1]) / L2, 0.0), 1.0)
    return math.hypot(a[0] + u * seg[0] - p[0], a[1] + u * seg[1] - p[1])


def _advance(points: np.ndarray, i: int, p: np.ndarray, acceptance: np.ndarray) -> int:
    """The index of the waypoint flown to after the legs done at ``p`` (``len(points)`` when all are).

    A leg is done within the acceptance radius of its end, once past its end
    (the perpendicular there), or once nearer the next leg than this one (a
    corner cut by the guidance, which looks ahead along the route).
    """
    n = len(points)
    while i < n:
        a, b = points[i - 1], points[i]
        seg = b - a
        L = math.hypot(seg[0], seg[1])
        if L == 0 or math.hypot(b[0] - p[0], b[1] - p[1]) <= acceptance[i]:
            i += 1
            continue
        if ((p[0] - a[0]) * seg[0] + (p[1] - a[1]) * seg[1]) / L >= L:
            i += 1
            continue
        if i + 1 < n and _segment_distance(p, b, points[i + 1]) < _segment_distance(p, a, b):
            i += 1
            continue
        break
    return i


def _carrot(points: np.ndarray, i: int, p: np.ndarray, ahead: float) -> np.ndarray:
    """The point ``ahead`` m along the polyline from ``p``'s projection on leg ``i`` (from ``points[i-1]``)."""
    a, b = points[i - 1], points[i]
    seg = b - a
    L = math.hypot(seg[0], seg[1])
    s = min(max(((p[0] - a[0]) * seg[0] + (p[1] - a[1]) * seg[1]) / L, 0.0), L)
    rest = ahead
    while True:
        if L - s >= rest:
            return a + seg * ((s + rest) / L)
        rest -= L - s
        i += 1
        if i >= len(points):
            return points[-1].copy()
        a, b = points[i - 1], points[i]
        seg = b - a
        L = math.hypot(seg[0], seg[1])
        s = 0.0
        if L == 0:
            L = 1e-9


def circle_points(center, radius: float, start: float, sweep: float, step: float = math.radians(10.0)) -> np.ndarray:
    """(N, 2) points on a circle from angle ``start`` (rad, from the x axis) over ``sweep`` rad (< 0 clockwise)."""
    n = max(1, int(math.ceil(abs(sweep) / step)))
    ang = start + sweep * np.arange(1, n + 1) / n
    c = np.asarray(center, dtype=float)
    return c + radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)


def loiter_entry(prev, center, radius: float, ccw: bool) -> float:
    """The angle (rad) on the circle where a vehicle coming straight from ``prev`` joins it tangentially."""
    d = np.asarray(prev, dtype=float) - np.asarray(center, dtype=float)
    dist = math.hypot(d[0], d[1])
    base = math.atan2(d[1], d[0])
    if dist <= radius:
        return base
    off = math.acos(radius / dist)
    # at angle a on the circle a vehicle circling counter-clockwise moves along a + 90 deg: coming from prev
    # it joins at base + off (clockwise at base - off)
    return base + off if ccw else base - off


def _loiter_tail(points: np.ndarray, radius: float, turns: float = 50.0) -> np.ndarray:
    """The end-of-mission loiter: ``turns`` turns counter-clockwise around the last waypoint."""
    c = points[-1]
    prev = points[-2] if len(points) > 1 else c + np.array([-1.0, 0.0])
    a0 = loiter_entry(prev, c, radius, True) if math.hypot(*(prev - c)) > radius else math.atan2(*(prev - c)[::-1])
    return circle_points(c, radius, a0, 2 * math.pi * turns)


class _Pid:
    """An integrator with a clamp (anti-windup)."""

    def __init__(self, limit: float) -> None:
        self.acc = 0.0
        self.limit = limit

    def add(self, e: float, dt: float) -> float:
        self.acc = min(max(self.acc + e * dt, -self.limit), self.limit)
        return self.acc


#: the airspeeds (times the mission's speed) a ground-speed hold may command: it raises the airspeed into a
#: headwind and never lowers it below the mission's (as ArduPlane's MIN_GNDSPD does); lowered downwind to 0.9,
#: the J3Cub at the park's 3,000 m ran out of elevator with the throttle closed and sank to the ground
GROUND_SPEED_AIRSPEED = (1.0, 1.25)
#: a flight whose altitude strays this far (m) from the mission's is refused: the autopilot lost the aircraft
MAX_ALTITUDE_ERROR = 300.0
#: mixture settings tried at the start (a piston engine run full rich high up loses its power: the c172x's
#: system leans itself, the J3Cub at 3,000 m trims only leaned)
MIXTURES = (1.0, 0.9, 0.8, 0.7)


def _start_fdm(jsbsim, aircraft: str, lon: float, lat: float, alt: float, speed: float, course: float,
               settings: FlightSettings, scratch: str):
    """JSBSim trimmed in level flight at the start, the mixture leaned for best power (of :data:`MIXTURES`, the one
    that trims with the least throttle); ``scratch`` a folder for the output files some models open."""
    best, errors = None, []
    for mix in MIXTURES:
        fdm = _trimmed(jsbsim, aircraft, lon, lat, alt, speed, course, settings, scratch, mix, errors)
        if fdm is not None and (best is None or fdm["fcs/throttle-cmd-norm"] < best["fcs/throttle-cmd-norm"]):
            best = fdm
    if best is None:
        raise ValueError(f"aircraft {aircraft!r} does not trim at {speed:g} m/s and {alt:g} m (mixtures "
                         f"{', '.join(f'{m:g}' for m in MIXTURES)}): {errors[-1]}")
    if settings.wind is not None:
        spd, frm = settings.wind
        # the air moves toward frm + 180 deg
        best["atmosphere/wind-north-fps"] = -spd * math.cos(math.radians(frm)) / FT
        best["atmosphere/wind-east-fps"] = -spd * math.sin(math.radians(frm)) / FT
    return best


def _trimmed(jsbsim, aircraft, lon, lat, alt, speed, course, settings, scratch, mixture, errors):
    """One JSBSim trimmed with ``mixture``, or None (the reason appended to ``errors``)."""
    fdm = jsbsim.FGFDMExec(None)
    fdm.set_debug_level(0)
    fdm.set_output_path(scratch)
    if not fdm.load_model(aircraft):
        raise ValueError(f"aircraft {aircraft!r} is not a JSBSim model shipped in {jsbsim.get_default_root_dir()}")
    fdm.disable_output()  # some models (c172x) write a CSV of every step into the working folder
    fdm.set_dt(1.0 / settings.sim_hz)
    for k, v in (("ic/h-sl-ft", alt / FT), ("ic/lat-geod-deg", lat), ("ic/long-gc-deg", lon),
                 ("ic/vt-kts", speed / KT), ("ic/psi-true-deg", course), ("ic/gamma-deg", 0.0),
                 ("propulsion/set-running", -1), ("fcs/mixture-cmd-norm", mixture)):
        fdm[k] = v
    fdm.run_ic()
    fdm["fcs/mixture-cmd-norm"] = mixture
    try:
        fdm["simulation/do_simple_trim"] = 1
    except Exception as exc:  # JSBSim raises its own TrimFailureException
        errors.append(str(exc))
        return None
    return fdm


class _Loops:
    """The autopilot's inner loops: bank, pitch and speed to JSBSim's control channels."""

    def __init__(self, fdm, ap: Autopilot, alt: float, speed: float) -> None:
        self.fdm, self.ap, self.alt, self.speed = fdm, ap, alt, speed
        self.theta0 = fdm["attitude/theta-rad"]
        self.thr0 = fdm["fcs/throttle-cmd-norm"]
        self.bank_i = _Pid(0.5)
        self.rate_i = _Pid(math.radians(3.0) / max(ap.rate_ki, 1e-9))
        self.pitch_i = _Pid(0.5)
        self.speed_i = _Pid(50.0)

    def step(self, rate_cmd: float, dt: float, airspeed: float) -> None:
        """One control step toward the turn rate ``rate_cmd`` (rad/s, counter-clockwise positive) and
        ``airspeed`` (m/s)."""
        f, ap = self.fdm, self.ap
        # JSBSim's heading is clockwise: a right bank (positive) turns clockwise
        er = -rate_cmd - f["velocities/psidot-rad_sec"]
        bank_cmd = (math.atan(self.speed * -rate_cmd / G0) + ap.rate_kp * er
                    + ap.rate_ki * self.rate_i.add(er, dt))
        phi, p = f["attitude/phi-rad"], f["velocities/p-rad_sec"]
        e = bank_cmd - phi
        f["fcs/aileron-cmd-norm"] = _clip(ap.bank_kp * e + ap.bank_ki * self.bank_i.add(e, dt) - ap.bank_kd * p)
        f["fcs/rudder-cmd-norm"] = _clip(-ap.yaw_k * f["aero/beta-rad"])
        h, hdot = f["position/h-sl-meters"], f["velocities/h-dot-fps"] * FT
        theta_cmd = self.theta0 + min(max(ap.alt_kp * (self.alt - h) - ap.alt_kd * hdot, -ap.max_pitch),
                                      ap.max_pitch)
        e = theta_cmd - f["attitude/theta-rad"]
        # JSBSim: a positive elevator command pitches the nose down
        f["fcs/elevator-cmd-norm"] = _clip(-(ap.pitch_kp * e + ap.pitch_ki * self.pitch_i.add(e, dt)
                                             - ap.pitch_kd * f["velocities/q-rad_sec"]))
        ev = airspeed - f["velocities/vt-fps"] * FT
        f["fcs/throttle-cmd-norm"] = _clip(self.thr0 + ap.speed_kp * ev + ap.speed_ki * self.speed_i.add(ev, dt),
                                           0.0, 1.0)


def _clip(x: float, lo: float = -1.0, hi: float = 1.0) -> float:
    return lo if x < lo else hi if x > hi else x


def fly_waypoints(points, world, *, speed: float, max_turn_rate: float, altitude: float, acceptance,
                  duration: float, overrun: float = 0.0, settings: FlightSettings | None = None) -> Flight:
    """Fly the route ``points`` (N, 2) local metres of ``world`` in JSBSim (module docstring).

    Starts at ``points[0]``, trimmed in level flight at ``altitude`` m and
    ``speed`` m/s (true airspeed), heading along the first leg; flies
    ``duration`` s, and on for up to ``overrun`` s more until the last
    waypoint is reached. max_turn_rate : rad/s (limits the turn rate);
    acceptance : m, one radius or one per point (the first is not used).
    """
    s = settings or FlightSettings()
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.all(np.isfinite(pts)):
        raise ValueError(f"points must be (N >= 2, 2) finite metres, got shape {pts.shape}")
    acc = np.broadcast_to(np.asarray(acceptance, dtype=float), (len(pts),))
    if not np.all(np.isfinite(acc) & (acc >= 0)):
        raise ValueError(f"acceptance must be radii >= 0 m, one or one per point, got {acceptance!r}")
    for name, v in (("speed", speed), ("max_turn_rate", max_turn_rate), ("duration", duration)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")
    if not (math.isfinite(overrun) and overrun >= 0):
        raise ValueError(f"overrun must be a number of seconds >= 0, got {overrun!r}")
    jsbsim = _need_jsbsim()
    geo = LocalFrame(world)
    aircraft = s.aircraft or aircraft_for(speed)
    lon0, lat0 = geo.lonlat(pts[0])
    t0 = time.perf_counter()
    tail = _loiter_tail(pts, 1.5 * speed / max_turn_rate)
    route = np.concatenate([pts, tail])
    acc = np.concatenate([acc, np.zeros(len(tail))])
    with tempfile.TemporaryDirectory(prefix="trajopt_sat_jsbsim_") as scratch:
        fdm = _start_fdm(jsbsim, aircraft, lon0, lat0, altitude, speed, geo.azimuth(pts[0], pts[1]), s, scratch)
        rec = _run(fdm, geo, route, len(pts), s, speed=speed, wmax=max_turn_rate, alt=altitude, acceptance=acc,
                   duration=duration, overrun=overrun)
        del fdm
    arr = {k: np.asarray(v, dtype=float) for k, v in rec.items() if k not in ("done", "steps")}
    return Flight(arr["t"], arr["xy"].reshape(-1, 2), arr["h"], arr["vt"], arr["phi"], arr["ll"].reshape(-1, 2),
                  rec["done"], aircraft, rec["steps"], time.perf_counter() - t0)


def _run(fdm, geo: LocalFrame, route: np.ndarray, n_real: int, s: FlightSettings, *, speed, wmax, alt, acceptance,
         duration, overrun) -> dict:
    """The simulation loop: JSBSim steps, the autopilot every control period, the track every record period."""
    ap = s.autopilot
    per_ctrl = int(round(s.sim_hz / s.control_hz))
    per_rec = int(round(s.control_hz / s.record_hz))
    dtc = 1.0 / s.control_hz
    l1 = ap.l1_damping * ap.l1_period * speed / math.pi
    wmax = wmax * ap.turn_rate_factor
    loops = _Loops(fdm, ap, alt, speed)
    rec = {k: [] for k in ("t", "xy", "h", "vt", "phi", "ll")}
    i, k, done, steps = 1, 0, None, 0
    n_ctrl = int(math.floor(duration * s.control_hz + 1e-9))
    n_max = int(math.floor((duration + overrun) * s.control_hz + 1e-9))
    while k <= n_max:
        t = k * dtc
        lon, lat = fdm["position/long-gc-deg"], fdm["position/lat-geod-deg"]
        p, v = geo.state(lon, lat, fdm["velocities/v-north-fps"] * FT, fdm["velocities/v-east-fps"] * FT)
        i = _advance(route, i, p, acceptance)
        if done is None and i >= n_real:
            done = t
        if k % per_rec == 0 or (k > n_ctrl and done is not None):
            _record(rec, fdm, t, p, lon, lat)
        if k >= n_ctrl and done is not None:
            break
        va = _ground_speed_airspeed(fdm, speed) if s.ground_speed else speed
        loops.step(_rate_command(route, min(i, len(route) - 1), p, v, l1, wmax), dtc, va)
        for _ in range(per_ctrl):
            fdm.run()
        steps += per_ctrl
        k += 1
        h = fdm["position/h-sl-meters"]
        if not math.isfinite(h) or abs(h - alt) > MAX_ALTITUDE_ERROR:
            raise ValueError(f"the aircraft left its altitude {alt:g} m (at {h:.6g} m) at t = {t:g} s: the autopilot "
                             f"lost it")
    rec["done"], rec["steps"] = done, steps
    return rec


def _ground_speed_airspeed(fdm, speed: float) -> float:
    """The airspeed that flies ``speed`` m/s over the ground along the current course, in JSBSim's wind."""
    wn, we = fdm["atmosphere/total-wind-north-fps"] * FT, fdm["atmosphere/total-wind-east-fps"] * FT
    vn, ve = fdm["velocities/v-north-fps"] * FT, fdm["velocities/v-east-fps"] * FT
    g = math.hypot(vn, ve)
    if g < 1e-6:
        return speed
    need = math.hypot(speed * vn / g - wn, speed * ve / g - we)
    return min(max(need, GROUND_SPEED_AIRSPEED[0] * speed), GROUND_SPEED_AIRSPEED[1] * speed)


def _record(rec: dict, fdm, t: float, p, lon: float, lat: float) -> None:
    rec["t"].append(t)
    rec["xy"].extend(p)
    rec["h"].append(fdm["position/h-sl-meters"])
    rec["vt"].append(fdm["velocities/vt-fps"] * FT)
    rec["phi"].append(fdm["attitude/phi-rad"])
    rec["ll"].extend((lon, lat))


def _rate_command(route: np.ndarray, i: int, p: np.ndarray, v: np.ndarray, l1: float, wmax: float) -> float:
    """L1 guidance: the turn rate (rad/s, counter-clockwise positive, within ``wmax``) toward the point ``l1`` m
    ahead on the route (from the aircraft's projection on its leg, or on the leg before when it is not yet
    abreast of its leg's start: a leg switched early, within a large acceptance radius)."""
    if i >= 2:
        a, b = route[i - 1], route[i]
        if (p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1]) < 0:
            i -= 1
    c = _carrot(route, i, p, l1)
    d = c - p
    dist = math.hypot(d[0], d[1])
    vg = math.hypot(v[0], v[1])
    if dist < 1e-6 or vg < 1e-6:
        return 0.0
    eta = math.atan2(v[0] * d[1] - v[1] * d[0], v[0] * d[0] + v[1] * d[1])  # counter-clockwise positive
    if abs(eta) > math.pi / 2:
        eta = math.copysign(math.pi / 2, eta)
    w = 2 * vg * math.sin(eta) / max(dist, l1)
    return min(max(w, -wmax), wmax)


__all__ = ["Autopilot", "FlightSettings", "Flight", "LocalFrame", "aircraft_for", "fly_waypoints", "circle_points",
           "loiter_entry"]
