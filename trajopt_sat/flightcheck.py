"""The flight check: exported missions read back, flown in JSBSim, compared with the plan and scored.

What is flown is the exported file, parsed back -- a QGroundControl
``.plan`` (JSON) or a ``QGC WPL 110`` text mission (read with pymavlink's
``mavwp.MAVWPLoader``) -- never the plan in memory. Mission items used:

==========================  ==================================================================
``MAV_CMD_NAV_WAYPOINT``     16: fly to (lat, lon); param 2 the acceptance radius (m)
``MAV_CMD_NAV_LOITER_TURNS`` 18: circle (lat, lon) param 1 turns at radius |param 3| m
                             (param 3 > 0 clockwise, < 0 counter-clockwise, MAVLink's rule)
``MAV_CMD_NAV_LOITER_TIME``  19: the same for param 1 seconds (turns = seconds * speed / (2 pi r))
``MAV_CMD_DO_CHANGE_SPEED``  178: param 2 the speed (m/s), param 1 its type (0 airspeed, 1 ground speed)
==========================  ==================================================================

Any other navigation command (16-99) is refused; other ``DO`` commands are
ignored. A WPL file's line 0 is the home position and is not flown. A loiter
is joined on the tangent from the previous point and left toward the next
one (:func:`trajopt_sat.flight.loiter_entry`); a radius of 0 means the
vehicle's turn radius.

Results (:func:`track_metrics`, :func:`score_flights`):

* **cross-track** distance of the flown track (every recorded sample up to
  the last waypoint) to the plan's track, a polyline through its samples
  (max, 95th percentile, mean);
* **time lag**: for each plan sample, the flown time when the aircraft is
  nearest to it (searched forward from the previous match, within
  ``LAG_WINDOW`` s of it: plan samples are seconds apart and the lag grows
  slowly, while a wider window jumps to a later pass over the same place),
  minus the plan's time (final, largest, median);
* **value retained**: the flown tracks resampled on the scenario's look grid
  (linear in time between the recorded samples) and scored by
  :func:`trajopt_sat.evaluation.evaluate` on the same targets and detection
  seed as the plan; G flown / G planned (or CDP). The evaluator scores the
  flown track as positions (``check=False``): a flown track is not on the
  toolkit's exact arcs, the plan is (it is checked flyable).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path as FsPath
from typing import Sequence

import numpy as np

from .flight import Flight, FlightSettings, LocalFrame, fly_waypoints
from .paths import Path, Plan

NAV_WAYPOINT = 16
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
DO_CHANGE_SPEED = 178
LAG_WINDOW = 60.0  # s


class MissionFileError(ValueError):
    """A mission file the flight check cannot read or fly (names the file and the item)."""


@dataclass(frozen=True)
class MissionItem:
    """One mission item: command, frame, params 1-4, latitude and longitude (deg), altitude (m)."""

    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float


@dataclass(frozen=True)
class Mission:
    """A mission read back from a file: its items (home excluded) and the cruise speed it states (m/s or None)."""

    source: str
    items: tuple[MissionItem, ...]
    speed: float | None


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def read_qgc(path) -> Mission:
    """A QGroundControl ``.plan`` file (``fileType`` ``"Plan"``): its mission's ``SimpleItem`` items."""
    src = str(path)
    try:
        doc = json.loads(FsPath(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise MissionFileError(f"{src}: not a readable QGroundControl plan: {exc}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan" or "mission" not in doc:
        raise MissionFileError(f"{src}: not a QGroundControl plan (fileType 'Plan' with a mission)")
    items = []
    for k, it in enumerate(doc["mission"].get("items", [])):
        if it.get("type") != "SimpleItem":
            raise MissionFileError(f"{src}: mission item {k} is a {it.get('type')!r}; only SimpleItem is flown")
        p = list(it.get("params", []))
        if len(p) != 7:
            raise MissionFileError(f"{src}: mission item {k} has {len(p)} params, not 7")
        items.append(MissionItem(int(it["command"]), int(it.get("frame", 0)), tuple(_num(v) for v in p[:4]),
                                 _num(p[4]), _num(p[5]), _num(p[6])))
    speed = doc["mission"].get("cruiseSpeed")
    return Mission(src, tuple(items), None if speed is None else float(speed))


def read_wpl(path) -> Mission:
    """A ``QGC WPL 110`` file through pymavlink's ``mavwp.MAVWPLoader`` (line 0, the home, dropped)."""
    try:
        from pymavlink import mavwp
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("reading WPL missions needs pymavlink: pip install 'trajopt_sat[flight]'") from exc
    loader = mavwp.MAVWPLoader()
    try:
        loader.load(str(path))
    except Exception as exc:  # mavwp raises MAVWPError and plain ones
        raise MissionFileError(f"{path}: not a readable QGC WPL 110 mission: {exc}") from None
    items = []
    for i in range(1, loader.count()):
        w = loader.wp(i)
        items.append(MissionItem(int(w.command), int(w.frame), (w.param1, w.param2, w.param3, w.param4),
                                 float(w.x), float(w.y), float(w.z)))
    return Mission(str(path), tuple(items), None)


def is_mission_file(path) -> bool:
    """Whether ``path`` is a QGC ``.plan`` or a WPL mission (by content), not a toolkit plan file."""
    try:
        head = FsPath(path).read_text()[:4096]
    except (OSError, UnicodeDecodeError):
        return False
    if head.startswith("QGC WPL"):
        return True
    return '"fileType"' in head and '"Plan"' in head


def read_mission(path) -> Mission:
    """A mission file by content: ``QGC WPL`` text or a QGroundControl ``.plan``."""
    try:
        first = FsPath(path).read_text().split("\n", 1)[0]
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"{path}: cannot read the mission file: {exc}") from None
    return read_wpl(path) if first.startswith("QGC WPL") else read_qgc(path)


@dataclass(frozen=True, eq=False)
class MissionRoute:
    """A mission as a route in local metres: points (N, 2), acceptance radii (N,), speed m/s, altitude m, and
    whether the speed is a ground speed."""

    points: np.ndarray
    acceptance: np.ndarray
    speed: float
    altitude: float
    ground_speed: bool = False


def mission_route(mission: Mission, world, *, speed: float, turn_radius: float) -> MissionRoute:
    """The route the autopilot flies: waypoints, and loiters as points every 10 deg of their circles.

    world : placed on Earth (its CRS and origin convert lat/lon back);
    speed : m/s, used when the mission sets none; turn_radius : m, the radius
    of a loiter of radius 0.
    """
    geo = LocalFrame(world)
    pts: list = []
    acc: list = []
    alts: list = []
    spd = mission.speed if mission.speed else speed
    ground = False
    for k, it in enumerate(mission.items):
        if it.command == DO_CHANGE_SPEED:
            spd = it.params[1] if it.params[1] > 0 else spd
            ground = _zero(it.params[0]) == 1
            continue
        if it.command not in (NAV_WAYPOINT, NAV_LOITER_TURNS, NAV_LOITER_TIME):
            if it.command < 100:
                raise MissionFileError(f"{mission.source}: item {k} has navigation command {it.command}; the "
                                       f"flight check flies 16, 18 and 19")
            continue
        if not all(math.isfinite(v) for v in (it.lat, it.lon, it.alt)):
            raise MissionFileError(f"{mission.source}: item {k} (command {it.command}) has no finite position")
        xy = geo.local(it.lon, it.lat)
        alts.append(it.alt)
        if it.command == NAV_WAYPOINT:
            pts.append(xy[None])
            acc.append([max(_zero(it.params[1]), 0.0)])
            continue
        if not pts:
            raise MissionFileError(f"{mission.source}: item {k} loiters before any waypoint")
        ring = _loiter_points(mission, k, it, xy, pts[-1][-1], spd, turn_radius)
        pts.append(ring)
        acc.append([0.0] * len(ring))
    if sum(len(p) for p in pts) < 2:
        raise MissionFileError(f"{mission.source}: fewer than two waypoints to fly")
    if max(alts) - min(alts) > 1.0:
        raise MissionFileError(f"{mission.source}: altitudes from {min(alts):g} to {max(alts):g} m; the flight "
                               f"check holds one altitude")
    return MissionRoute(np.concatenate(pts), np.concatenate([np.asarray(a, dtype=float) for a in acc]),
                        float(spd), float(alts[0]), ground)


def _zero(v: float) -> float:
    return 0.0 if not math.isfinite(v) else float(v)


def _loiter_points(mission, k, it, center, prev, speed, turn_radius) -> np.ndarray:
    """The points of a loiter item ``it`` (index ``k``) around ``center``, joined from ``prev``."""
    r = abs(_zero(it.params[2])) or turn_radius
    ccw = _zero(it.params[2]) < 0
    if it.command == NAV_LOITER_TURNS:
        turns = _zero(it.params[0])
    else:
        turns = _zero(it.params[0]) * speed / (2 * math.pi * r)
    if turns <= 0:
        raise MissionFileError(f"{mission.source}: item {k} (command {it.command}) loiters for "
                               f"{it.params[0]!r}; give a positive number of turns or seconds")
    from .export import Loiter, loiter_ring

    return loiter_ring(Loiter(after=0, center=(float(center[0]), float(center[1])), radius=r, clockwise=not ccw,
                              turns=turns), prev, speed)


def fly_missions(files: Sequence, world, vehicles, *, duration: float, settings: FlightSettings | None = None,
                 overrun: float | None = None) -> list[Flight]:
    """Read each vehicle's mission file back and fly it in JSBSim for ``duration`` s (plus up to ``overrun``).

    files : one per vehicle, in the order of ``vehicles`` (their turn rates
    limit the aircraft's; their speeds are used where a mission sets none);
    overrun : default a quarter of the duration plus 300 s.
    """
    if len(files) != len(vehicles):
        raise ValueError(f"{len(files)} mission files for {len(vehicles)} vehicles: give one per vehicle")
    from dataclasses import replace

    extra = 0.25 * duration + 300.0 if overrun is None else overrun
    s = settings or FlightSettings()
    out = []
    for f, v in zip(files, vehicles):
        r = mission_route(read_mission(f), world, speed=v.speed, turn_radius=v.turn_radius)
        sv = s if s.ground_speed is not None else replace(s, ground_speed=r.ground_speed)
        out.append(fly_waypoints(r.points, world, speed=r.speed, max_turn_rate=v.max_turn_rate,
                                 altitude=r.altitude, acceptance=r.acceptance, duration=duration, overrun=extra,
                                 settings=sv))
    return out


def _cross_track(positions: np.ndarray, track: np.ndarray) -> np.ndarray:
    import shapely

    return shapely.distance(shapely.points(positions), shapely.LineString(track))


def time_lags(flight: Flight, path: Path, window: float = LAG_WINDOW) -> np.ndarray:
    """(K,) s: for each plan sample, the flown time nearest to it (searched forward) minus the plan's time."""
    ft, fp = flight.times, flight.positions
    out = np.empty(len(path.times))
    j = 0
    for k, (t, p) in enumerate(zip(path.times, path.positions)):
        hi = np.searchsorted(ft, ft[j] + window, side="right")
        d = np.hypot(*(fp[j:hi] - p).T)
        j = j + int(np.argmin(d))
        out[k] = ft[j] - t
    return out


def track_metrics(flight: Flight, path: Path) -> dict:
    """Cross-track (m) and time lag (s) of one flight against its planned path (module docstring)."""
    end = flight.done_time if flight.done_time is not None else flight.times[-1]
    sel = flight.times <= end + 1e-9
    xt = _cross_track(flight.positions[sel], path.positions)
    lag = time_lags(flight, path)
    return {"cross_track_max_m": float(xt.max()), "cross_track_p95_m": float(np.percentile(xt, 95)),
            "cross_track_mean_m": float(xt.mean()), "lag_final_s": float(lag[-1]),
            "lag_max_s": float(np.abs(lag).max()), "lag_median_s": float(np.median(lag)),
            "done_s": None if flight.done_time is None else float(flight.done_time),
            "planned_s": float(path.times[-1] - path.times[0]),
            "altitude_error_max_m": float(np.abs(flight.altitude - flight.altitude[0]).max()),
            "airspeed_range_m_s": [float(flight.airspeed.min()), float(flight.airspeed.max())],
            "bank_max_deg": float(np.degrees(np.abs(flight.bank).max())), "aircraft": flight.aircraft,
            "jsbsim_steps": int(flight.steps), "wall_s": float(flight.wall_time)}


def flown_plan(flights: Sequence[Flight], times: np.ndarray, names: Sequence[str]) -> Plan:
    """The flown tracks on the plan's time grid ``times`` (a flight's time 0 is ``times[0]``; linear between
    recorded samples)."""
    times = np.asarray(times, dtype=float)
    rel = times - times[0]
    paths = []
    for f in flights:
        if rel[-1] > f.times[-1] + 1e-6:
            raise ValueError(f"the flight ends at {f.times[-1]:g} s, before the grid's last time {rel[-1]:g} s")
        xy = np.stack([np.interp(rel, f.times, f.positions[:, c]) for c in (0, 1)], axis=1)
        d = np.diff(xy, axis=0)
        h = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
        paths.append(Path(times, xy, np.concatenate([h, h[-1:]])))
    return Plan(tuple(paths), tuple(names))


def value_retained(plan: Plan, flown: Plan, scenario, targets, *, objective, seed: int = 0,
                   runs: int | None = None, check: bool = True) -> dict:
    """G (or CDP) of the flown tracks over the plan's, both by the evaluator on ``targets`` with ``seed``.

    plan : on the scenario's grid, flyable for its vehicles (checked with
    ``check``); flown : the same grid, scored as positions.
    """
    from .evaluation import evaluate

    ep = evaluate(plan, scenario, targets, objective=objective, seed=seed, runs=runs, check=check)
    ef = evaluate(flown, scenario, targets, objective=objective, seed=seed, runs=runs, check=False)
    key = "cdp" if objective.metric == "CDP" else "G"
    vp, vf = getattr(ep, key), getattr(ef, key)
    return {"metric": key, "planned": float(vp), "flown": float(vf),
            "retained": float(vf / vp) if vp else float("nan"),
            "planned_row": ep.row(), "flown_row": ef.row()}


def check_flights(plan: Plan, scenario, files: Sequence, *, targets, objective, seed: int = 0,
                  runs: int | None = None, settings: FlightSettings | None = None) -> tuple[dict, list[Flight]]:
    """Fly the team's mission files (one per vehicle of ``scenario``), compare with ``plan`` and score.

    scenario : its world placed on Earth; plan : flyable for its vehicles
    (checked), on its look grid or a whole number of times finer (compared
    at every sample, scored at the looks); targets : the evaluator's target
    set(s) on the look grid. Returns the summary (per vehicle
    :func:`track_metrics`, the :func:`value_retained` figures, the wind and
    the files flown) and the flights.
    """
    from .paths import check_plan

    feas = check_plan(plan, scenario.vehicles, scenario.bounds)
    if not feas.ok:
        raise ValueError(f"plan is not flyable for scenario {scenario.name!r}'s team: {feas.summary()}")
    m = scenario.dt / plan.dt
    if abs(m - round(m)) > 1e-9 or round(m) < 1:
        raise ValueError(f"plan samples every {plan.dt:g} s: the scenario's looks every {scenario.dt:g} s must be a "
                         f"whole number of its steps")
    m = int(round(m))
    if (len(plan.times) - 1) % m:
        raise ValueError(f"plan has {len(plan.times) - 1} steps of {plan.dt:g} s: scored at the looks every "
                         f"{scenario.dt:g} s it needs a multiple of {m} steps")
    looks = Plan(tuple(Path(p.times[::m], p.positions[::m], p.headings[::m]) for p in plan.paths), plan.names)
    s = settings or FlightSettings()
    flights = fly_missions(files, scenario.world, scenario.vehicles, duration=float(plan.times[-1] - plan.times[0]),
                           settings=s)
    per = {n: track_metrics(f, p) for n, f, p in zip(plan.names, flights, plan.paths)}
    flown = flown_plan(flights, looks.times, plan.names)
    value = value_retained(looks, flown, scenario, targets, objective=objective, seed=seed, runs=runs, check=False)
    summary = {"files": [str(f) for f in files], "scenario": scenario.name, "crs": scenario.world.crs,
               "origin": list(scenario.world.origin), "wind": None if s.wind is None else list(s.wind),
               "ground_speed": s.ground_speed,
               "sim_hz": s.sim_hz, "control_hz": s.control_hz, "vehicles": per, "value": value,
               "cross_track_max_m": max(v["cross_track_max_m"] for v in per.values()),
               "cross_track_p95_m": max(v["cross_track_p95_m"] for v in per.values()),
               "lag_max_s": max(v["lag_max_s"] for v in per.values()), "retained": value["retained"]}
    return summary, flights


def write_flight(out, summary: dict, flights: Sequence[Flight], plan: Plan) -> list[FsPath]:
    """Write ``track.csv``, ``track.geojson``, ``flight.png`` (plan and flown) and ``summary.json`` into ``out``."""
    from .files import atomic_write_text

    out = FsPath(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = ["vehicle,t_s,x_m,y_m,lon_deg,lat_deg,alt_m,airspeed_m_s,bank_deg"]
    feats = []
    for n, f in zip(plan.names, flights):
        for k in range(len(f.times)):
            rows.append(f"{n},{f.times[k]:.2f},{f.positions[k, 0]:.2f},{f.positions[k, 1]:.2f},"
                        f"{f.lonlat[k, 0]:.9f},{f.lonlat[k, 1]:.9f},{f.altitude[k]:.2f},{f.airspeed[k]:.3f},"
                        f"{math.degrees(f.bank[k]):.2f}")
        feats.append({"type": "Feature", "properties": {"vehicle": n, **summary["vehicles"][n]},
                      "geometry": {"type": "LineString", "coordinates": [
                          [round(float(a), 9), round(float(b), 9), round(float(c), 2)]
                          for (a, b), c in zip(f.lonlat, f.altitude)]}})
    files = [out / "track.csv", out / "track.geojson", out / "flight.png", out / "summary.json"]
    atomic_write_text(files[0], "\n".join(rows) + "\n")
    atomic_write_text(files[1], json.dumps({"type": "FeatureCollection", "features": feats}))
    _figure(files[2], flights, plan, summary)
    atomic_write_text(files[3], json.dumps(summary, indent=2))
    return files


def _figure(path, flights, plan, summary) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7))
    for n, f, p in zip(plan.names, flights, plan.paths):
        ax.plot(p.positions[:, 0] / 1e3, p.positions[:, 1] / 1e3, color="0.6", lw=3, label=f"{n} planned")
        ax.plot(f.positions[:, 0] / 1e3, f.positions[:, 1] / 1e3, lw=1, label=f"{n} flown ({f.aircraft})")
    v = summary["value"]
    w = summary["wind"]
    wind = "still air" if w is None else f"wind {w[0]:g} m/s from {w[1]:g} deg"
    ax.set_title(f"JSBSim flight, {wind}: {v['metric']} retained {v['retained']:.3f}, cross-track max "
                 f"{summary['cross_track_max_m']:.0f} m", fontsize=9)
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    ax.set_aspect("equal")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


__all__ = ["check_flights", "write_flight", "MissionFileError", "MissionItem", "Mission", "read_qgc", "read_wpl",
           "read_mission", "is_mission_file",
           "MissionRoute", "mission_route", "fly_missions", "time_lags", "track_metrics", "flown_plan",
           "value_retained", "NAV_WAYPOINT", "NAV_LOITER_TURNS", "NAV_LOITER_TIME", "DO_CHANGE_SPEED"]
