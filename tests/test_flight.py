"""The flight check: JSBSim flies exported missions; the track is compared with the plan and scored."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("jsbsim", reason="the flight check needs the flight extra (pip install 'trajopt_sat[flight]')")
pytest.importorskip("pymavlink", reason="the flight check reads WPL with pymavlink (the flight extra)")
pytest.importorskip("pyproj", reason="the flight check needs the geo extra")

from trajopt_sat import cli  # noqa: E402
from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE  # noqa: E402
from trajopt_sat.export import export_plan  # noqa: E402
from trajopt_sat.flight import Autopilot, FlightSettings, aircraft_for, fly_waypoints  # noqa: E402
from trajopt_sat.flightcheck import (MissionFileError, check_flights, flown_plan, mission_route,  # noqa: E402
                                     read_mission, time_lags, track_metrics, value_retained)
from trajopt_sat.geo import georeference  # noqa: E402
from trajopt_sat.paths import Path, Plan, check_plan  # noqa: E402
from trajopt_sat.planfile import save_plan  # noqa: E402
from trajopt_sat.scenario import get_scenario  # noqa: E402

CRS, ORIGIN = "EPSG:32633", (400000.0, 5000000.0)


def _placed(name: str, duration: float):
    sc = get_scenario(name)
    return sc.replace(world=georeference(sc.world, CRS, ORIGIN), duration=duration)


def _u_turn(v, dt: float, straight_s: float) -> Path:
    """Straight east for ``straight_s``, a 180 deg left turn at the turn limit, straight back west."""
    n_turn = int(round(math.pi / (v.max_turn_rate * dt)))
    n_s = int(round(straight_s / dt))
    h = np.concatenate([np.zeros(n_s + 1), np.linspace(0, math.pi, n_turn + 1)[1:], np.full(n_s, math.pi)])
    return Path.from_headings(replace(v, heading=0.0), h, dt, start=(20000.0, 20000.0))


# the stated distances for a straight leg and a 180 deg turn at the turn limit with a waypoint every 10 deg of
# the turn (chords 0.4 % of the turn radius, 6 m / 1 m from the arc): measured 12 m (c172x, 2 deg/s, R = 1,473 m)
# and 9 m (J3Cub, 6 deg/s, R = 213 m); a broken loop (a sign, a gain, the turn-rate limit) misses by hundreds
U_TURN_TOLERANCE = {"ch3": 30.0, "park": 20.0}


@pytest.mark.parametrize("name", ["ch3", "park"])
def test_straight_leg_and_u_turn_fly_within_the_stated_distance(name):
    sc = _placed(name, 3600.0)
    v = sc.vehicles[0]
    dt = math.radians(10.0) / v.max_turn_rate
    path = _u_turn(v, dt, 200.0)
    f = fly_waypoints(path.positions, sc.world, speed=v.speed, max_turn_rate=v.max_turn_rate, altitude=v.altitude,
                      acceptance=10.0, duration=float(path.times[-1]), overrun=60.0)
    assert f.aircraft == aircraft_for(v.speed) == ("c172x" if name == "ch3" else "J3Cub")
    m = track_metrics(f, path)
    assert m["cross_track_max_m"] <= U_TURN_TOLERANCE[name], m
    assert m["done_s"] is not None and abs(m["done_s"] - m["planned_s"]) <= 10.0, m  # on time within 10 s
    assert abs(m["lag_final_s"]) <= 10.0, m
    assert m["altitude_error_max_m"] <= 10.0, m
    # the turn-rate limit holds the bank near the coordinated-turn bank of the vehicle's limit
    assert m["bank_max_deg"] <= math.degrees(math.atan(v.speed * v.max_turn_rate / 9.80665)) + 6.0, m


def test_a_crosswind_is_held_on_a_straight_leg():
    sc = _placed("park", 3600.0)
    v = sc.vehicles[0]
    pts = np.array([[20000.0, 20000.0], [30000.0, 20000.0]])
    f = fly_waypoints(pts, sc.world, speed=v.speed, max_turn_rate=v.max_turn_rate, altitude=v.altitude,
                      acceptance=10.0, duration=400.0, overrun=200.0, settings=FlightSettings(wind=(5.0, 0.0)))
    assert f.done_time is not None
    # a 5 m/s wind from the north on a leg east: held within 5 m of the line after the first 60 s (and before
    # the last 30 s, where L1 anticipates the end-of-mission loiter)
    late = (f.times >= 60.0) & (f.times <= f.done_time - 30.0)
    assert np.abs(f.positions[late, 1] - 20000.0).max() <= 5.0
    # airspeed is held, so the ground speed east is sqrt(v^2 - 5^2): the leg takes longer than in still air
    assert f.done_time == pytest.approx(10000.0 / math.sqrt(v.speed ** 2 - 25.0), rel=0.03)


def test_ground_speed_hold_keeps_time_in_a_headwind():
    sc = _placed("park", 3600.0)
    v = sc.vehicles[0]
    pts = np.array([[20000.0, 20000.0], [26000.0, 20000.0]])
    kw = dict(speed=v.speed, max_turn_rate=v.max_turn_rate, altitude=v.altitude, acceptance=10.0, duration=200.0,
              overrun=300.0)
    air = fly_waypoints(pts, sc.world, settings=FlightSettings(wind=(5.0, 90.0)), **kw)  # from the east: a headwind
    ground = fly_waypoints(pts, sc.world, settings=FlightSettings(wind=(5.0, 90.0), ground_speed=True), **kw)
    assert air.done_time == pytest.approx(6000.0 / (v.speed - 5.0), rel=0.03)
    assert ground.done_time == pytest.approx(6000.0 / v.speed, rel=0.03)
    assert ground.airspeed[30:].mean() == pytest.approx(v.speed + 5.0, abs=0.5)
    # downwind the airspeed is not lowered below the speed (the J3Cub ran out of elevator there at 3,000 m)
    down = fly_waypoints(pts, sc.world, settings=FlightSettings(wind=(5.0, 270.0), ground_speed=True), **kw)
    assert down.airspeed[30:].min() >= v.speed - 0.5
    assert np.abs(down.altitude - v.altitude).max() <= 10.0
    assert down.done_time == pytest.approx(6000.0 / (v.speed + 5.0), rel=0.03)


def test_a_broken_autopilot_fails_the_distance():
    sc = _placed("park", 3600.0)
    v = sc.vehicles[0]
    path = _u_turn(v, math.radians(10.0) / v.max_turn_rate, 100.0)
    slow = Autopilot(turn_rate_factor=0.5)  # half the turn rate: the u-turn is flown twice as wide
    f = fly_waypoints(path.positions, sc.world, speed=v.speed, max_turn_rate=v.max_turn_rate, altitude=v.altitude,
                      acceptance=10.0, duration=float(path.times[-1]),
                      settings=FlightSettings(autopilot=slow))
    assert track_metrics(f, path)["cross_track_max_m"] > 3 * U_TURN_TOLERANCE["park"]


def _small_plan(name: str):
    """A 20-minute team plan: north for a third, a turn at the limit toward the map's middle, then straight."""
    sc = _placed(name, 1200.0)
    k = int(round(sc.duration / sc.dt))
    mid = 0.5 * (sc.bounds[0] + sc.bounds[1])
    paths = []
    for veh in sc.vehicles:
        turn = -math.pi / 2 if veh.start[0] < mid else math.pi / 2
        ramp = np.clip((np.arange(k + 1) - k // 3) * veh.max_turn_rate * sc.dt, 0.0, math.pi / 2)
        paths.append(Path.from_headings(veh, veh.heading + math.copysign(1.0, turn) * ramp, sc.dt))
    plan = Plan(tuple(paths), tuple(x.name for x in sc.vehicles))
    assert check_plan(plan, sc.vehicles, sc.bounds).ok
    return sc, plan


def test_value_retained_is_the_evaluator_ratio_and_one_for_the_plan_itself():
    sc, plan = _small_plan("park")
    targets = sc.sample_runs(2, 300, 7)
    same = value_retained(plan, plan, sc, targets, objective=CDP_OBJECTIVE, seed=3, runs=2)
    assert same["retained"] == 1.0 and same["planned"] == same["flown"] > 0
    # the plan's own positions as a "flown" track (not on exact arcs, scored as positions): still exactly 1
    own = Plan(tuple(Path(p.times, p.positions.copy(), np.zeros(len(p))) for p in plan.paths), plan.names)
    assert value_retained(plan, own, sc, targets, objective=CDP_OBJECTIVE, seed=3, runs=2)["retained"] == 1.0
    # shifted 8 km (beyond the 2-mile sensor) the flown track sees other hikers: a different, evaluator ratio
    off = Plan(tuple(Path(p.times, p.positions + [8000.0, 8000.0], p.headings) for p in plan.paths), plan.names)
    r = value_retained(plan, off, sc, targets, objective=CDP_OBJECTIVE, seed=3, runs=2)
    from trajopt_sat.evaluation import evaluate

    e = evaluate(off, sc, targets, objective=CDP_OBJECTIVE, seed=3, runs=2, check=False)
    assert r["flown"] == e.cdp and r["retained"] == e.cdp / r["planned"] != 1.0


def test_time_lag_of_a_delayed_copy_is_the_delay():
    sc, plan = _small_plan("park")
    p = plan.paths[0]
    from trajopt_sat.flight import Flight

    t = np.arange(0.0, 1300.0, 1.0)
    xy = np.stack([np.interp(t - 30.0, p.times, p.positions[:, c]) for c in (0, 1)], axis=1)
    f = Flight(t, xy, np.full(t.size, 1000.0), np.full(t.size, 22.0), np.zeros(t.size), np.zeros((t.size, 2)),
               1230.0, "test", 0, 0.0)
    lag = time_lags(f, p)
    assert np.all(np.abs(lag[1:] - 30.0) <= 1.0)  # the first sample is held at the start for the first 30 s
    g = flown_plan([f], p.times, ["x"])
    assert np.allclose(g.paths[0].positions[3:], p.positions[:-3], atol=1e-6)  # 30 s = 3 steps of 10 s


def test_exported_qgc_and_wpl_read_back_to_the_same_route(tmp_path):
    sc, plan = _small_plan("ch3")
    q = export_plan(plan, sc.world, sc.vehicles, "qgc", tmp_path / "m.plan")
    w = export_plan(plan, sc.world, sc.vehicles, "wpl", tmp_path / "m.waypoints")
    for fq, fw, p, v in zip(q, w, plan.paths, sc.vehicles):
        rq = mission_route(read_mission(fq), sc.world, speed=1.0, turn_radius=v.turn_radius)
        rw = mission_route(read_mission(fw), sc.world, speed=1.0, turn_radius=v.turn_radius)
        assert np.abs(rq.points - rw.points).max() < 1e-3  # WPL holds 12 decimals of a degree
        # WPL writes the speed with 6 significant digits
        assert rq.speed == pytest.approx(v.speed) and rw.speed == pytest.approx(v.speed, rel=1e-5)
        assert rq.altitude == rw.altitude == v.altitude
        # every waypoint is one of the plan's samples (lat/lon back through the CRS and origin)
        d = np.hypot(*(rq.points[:, None, :] - p.positions[None]).transpose(2, 0, 1)).min(axis=1)
        assert d.max() < 1e-3


def _qgc_file(path, world, items):
    from trajopt_sat.geo import to_lonlat

    out = []
    for cmd, xy, p1, p2, p3 in items:
        lon, lat = (float(c) for c in to_lonlat(world, np.asarray(xy, dtype=float)))
        out.append({"type": "SimpleItem", "command": cmd, "frame": 0, "autoContinue": True,
                    "params": [p1, p2, p3, None, lat, lon, 1000.0]})
    path.write_text(json.dumps({"fileType": "Plan", "version": 1, "mission": {"items": out, "cruiseSpeed": 22.352}}))
    return path


def test_loiter_items_are_flown_as_circles(tmp_path):
    sc = _placed("park", 3600.0)
    v = sc.vehicles[0]
    c = np.array([25000.0, 20000.0])
    f = _qgc_file(tmp_path / "loiter.plan", sc.world, [
        (16, (20000.0, 20000.0), 0, 10.0, 0), (18, c, 2, 0, -400.0), (16, (30000.0, 21000.0), 0, 10.0, 0)])
    r = mission_route(read_mission(f), sc.world, speed=v.speed, turn_radius=v.turn_radius)
    ring = r.points[1:-1]
    assert np.allclose(np.hypot(*(ring - c).T), 400.0, atol=0.01)
    ang = np.unwrap(np.arctan2(*(ring - c).T[::-1]))
    assert ang[-1] - ang[0] == pytest.approx(4 * math.pi, abs=1e-6)  # two turns counter-clockwise (radius < 0)
    flight = fly_waypoints(r.points, sc.world, speed=r.speed, max_turn_rate=v.max_turn_rate, altitude=r.altitude,
                           acceptance=r.acceptance, duration=900.0)
    assert flight.done_time is not None
    sel = flight.times <= flight.done_time
    from trajopt_sat.flightcheck import _cross_track

    assert _cross_track(flight.positions[sel], r.points).max() <= 40.0
    # LOITER_TIME: 120 s at 22.352 m/s on a 400 m circle, clockwise (radius > 0)
    g = _qgc_file(tmp_path / "time.plan", sc.world, [(16, (20000.0, 20000.0), 0, 10.0, 0), (19, c, 120.0, 0, 400.0)])
    rt = mission_route(read_mission(g), sc.world, speed=v.speed, turn_radius=v.turn_radius)
    a = np.unwrap(np.arctan2(*(rt.points[1:] - c).T[::-1]))
    assert a[-1] - a[0] == pytest.approx(-120.0 * 22.352 / 400.0, abs=1e-6)


def test_mission_file_errors_name_the_item(tmp_path):
    sc = _placed("park", 3600.0)
    f = _qgc_file(tmp_path / "bad.plan", sc.world, [(16, (20000.0, 20000.0), 0, 10, 0), (21, (20000, 21000), 0, 0, 0)])
    with pytest.raises(MissionFileError, match="item 1 has navigation command 21"):
        mission_route(read_mission(f), sc.world, speed=20.0, turn_radius=200.0)
    (tmp_path / "x.plan").write_text("{}")
    with pytest.raises(MissionFileError, match="not a QGroundControl plan"):
        read_mission(tmp_path / "x.plan")


def test_fly_command_writes_track_figure_and_summary(tmp_path, capsys):
    sc, plan = _small_plan("park")
    pf = save_plan(plan, tmp_path / "plan.json")
    out = tmp_path / "fly"
    rc = cli.main(["fly", str(pf), "--scenario", "park", "--crs", CRS, "--origin", *map(str, ORIGIN),
                   "--targets", "200", "--runs", "2", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert {"track.csv", "track.geojson", "flight.png", "summary.json", "export"} <= {p.name for p in out.iterdir()}
    assert s["value"]["metric"] == "cdp" and s["retained"] == s["value"]["flown"] / s["value"]["planned"]
    assert s["cross_track_max_m"] <= 60.0 and s["retained"] >= 0.95
    # the same plan's exported missions, given back with --plan
    files = sorted(str(p) for p in (out / "export").iterdir())
    rc = cli.main(["fly", *files, "--plan", str(pf), "--scenario", "park", "--crs", CRS, "--origin",
                   *map(str, ORIGIN), "--targets", "200", "--runs", "2", "--out", str(tmp_path / "fly2")])
    assert rc == 0
    s2 = json.loads((tmp_path / "fly2" / "summary.json").read_text())
    assert s2["retained"] == s["retained"]  # deterministic: the same files, the same flight


def test_fly_command_errors(tmp_path, capsys):
    sc, plan = _small_plan("park")
    pf = save_plan(plan, tmp_path / "plan.json")
    assert cli.main(["fly", str(pf), "--scenario", "park", "--out", str(tmp_path / "o")]) == 2
    assert "has no CRS" in capsys.readouterr().err
    files = export_plan(plan, sc.world, sc.vehicles, "qgc", tmp_path / "m.plan")
    assert cli.main(["fly", *map(str, files), "--scenario", "park", "--out", str(tmp_path / "o")]) == 2
    assert "need --plan PLAN" in capsys.readouterr().err
    assert cli.main(["fly", str(files[0]), "--plan", str(pf), "--scenario", "park", "--crs", CRS, "--origin",
                     *map(str, ORIGIN), "--out", str(tmp_path / "o")]) == 2
    assert "one per vehicle" in capsys.readouterr().err
