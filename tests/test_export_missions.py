"""Every plan exports: the ch3_popup mission's flown plan (S-turns at the full turn rate) in every format within
its tolerance, loiter items where a plan circles a point, the acceptance radius, the planners' turn margin; every
WPL file read back by pymavlink and every QGC plan checked against the fields QGroundControl reads."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path as FsPath

import numpy as np
import pytest

pyproj = pytest.importorskip("pyproj")
pytest.importorskip("shapely")
pytest.importorskip("pymavlink")

from mission_files import check_qgc_plan, check_wpl  # noqa: E402
from trajopt_sat import cli  # noqa: E402
from trajopt_sat.export import (chord_factor, default_acceptance, export_plan, find_orbits, fly_route,  # noqa: E402
                                polyline_deviation, route_deviation, route_polyline, thin_path, thin_plan)
from trajopt_sat.geo import georeference  # noqa: E402
from trajopt_sat.mission import load_mission  # noqa: E402
from trajopt_sat.mission.setup import mission_scenario  # noqa: E402
from trajopt_sat.paths import Path, Plan, check_path, check_plan  # noqa: E402
from trajopt_sat.planfile import read_plan  # noqa: E402
from trajopt_sat.steering import Loiter  # noqa: E402
from trajopt_sat.vehicles import Vehicle  # noqa: E402

ROOT = FsPath(__file__).resolve().parents[1]
MISSION = ROOT / "studies" / "horizon_policies" / "missions" / "ch3_popup.toml"
FLOWN = ROOT / "tests" / "data" / "ch3_popup_flown_plan.json"  # `mission run` of MISSION (its steering turns at the limit)
CRS, ORIGIN = "EPSG:32633", (450_000.0, 5_050_000.0)
SUFFIX = {"qgc": "plan", "wpl": "waypoints", "geojson": "geojson", "kml": "kml"}


@pytest.fixture(scope="module")
def ch3_popup():
    plan = read_plan(FLOWN)
    sc = mission_scenario(load_mission(MISSION))
    vehicles = tuple(replace(v, start=tuple(float(c) for c in p.positions[0]), heading=float(p.headings[0]))
                     for p, v in zip(plan.paths, sc.vehicles))
    return plan, georeference(sc.world, CRS, ORIGIN), vehicles


def _local(world, lon, lat):
    t = pyproj.Transformer.from_crs("EPSG:4326", world.crs, always_xy=True)
    X, Y = t.transform(np.asarray(lon, float), np.asarray(lat, float))
    return np.stack([X - world.origin[0], Y - world.origin[1]], axis=1)


def _route_from_items(world, items):
    """Waypoints and loiter items from ``(command, lat, lon, p1, p3)`` navigation items read back from a file."""
    wps, loiters = [], []
    for cmd, lat, lon, p1, p3 in items:
        xy = _local(world, [lon], [lat])[0]
        if cmd == 16:
            wps.append(xy)
        else:
            assert cmd in (18, 19)
            loiters.append(Loiter(after=len(wps) - 1, center=tuple(xy), radius=abs(p3), clockwise=p3 > 0,
                                  turns=int(p1) if cmd == 18 else 0, seconds=None if cmd == 18 else p1))
    return np.array(wps), loiters


def _fly_back(vehicle, route, items, world):
    """The deviation (m) from the plan's track of the mission read back from a file: flown by the exports'
    model, and as the straight lines (and loiter circles) a line-following autopilot flies."""
    wps, loiters = _route_from_items(world, items)
    path = route.samples
    flown, done = fly_route(vehicle, wps, path.dt, start_heading=float(path.headings[0]),
                            acceptance=route.acceptance, max_steps=4 * len(path) + 100, loiters=loiters)
    assert done and check_path(flown, vehicle, check_start=False).ok
    lines = route_polyline(replace(route, waypoints=wps, loiters=tuple(loiters)))
    return max(route_deviation(flown, path), polyline_deviation(lines, path, 1.0))


def test_ch3_popup_flown_plan_exports_in_every_format(ch3_popup, tmp_path):
    """The flown plan that could not be thinned (S-turns at 2 deg/s): all four formats, within 25 m, read back."""
    plan, world, vehicles = ch3_popup
    tol = 25.0
    assert check_plan(plan, vehicles, None, tol=1e-5, check_start=False).ok
    rates = np.abs(np.diff(plan.paths[0].headings)) / plan.dt / vehicles[0].max_turn_rate
    assert rates.max() > 0.999  # it does turn at the limit
    routes = {r.name: r for r in thin_plan(plan, vehicles, tol)}
    for name, p, v in zip(plan.names, plan.paths, vehicles):
        r = routes[name]
        assert r.deviation <= tol and r.acceptance == pytest.approx(default_acceptance(v, r.samples.dt))
        assert 2 < len(r.indices) < len(p)  # thinned, though S-turns at the limit need dense waypoints
    files = {f: export_plan(plan, world, vehicles, f, tmp_path / f"ch3.{s}", tolerance=tol) for f, s in SUFFIX.items()}
    paths = dict(zip(plan.names, plan.paths))
    vmap = dict(zip(plan.names, vehicles))
    for fpath, name in zip(files["wpl"], plan.names):
        nav = check_wpl(fpath, routes[name], world)
        items = [(it.command, it.x, it.y, it.param1, it.param3) for it in nav]
        assert _fly_back(vmap[name], routes[name], items, world) <= tol + 0.01
    for fpath, name in zip(files["qgc"], plan.names):
        nav = check_qgc_plan(json.loads(fpath.read_text()), routes[name], world)
        items = [(it["command"], it["params"][4], it["params"][5], it["params"][0], it["params"][2]) for it in nav]
        assert _fly_back(vmap[name], routes[name], items, world) <= tol + 0.01
    for f in json.loads(files["geojson"][0].read_text())["features"]:
        pr = f["properties"]
        c = np.asarray(f["geometry"]["coordinates"])
        np.testing.assert_allclose(_local(world, c[:, 0], c[:, 1]), routes[pr["vehicle"]].waypoints, atol=1e-3)
        assert pr["max_deviation_m"] <= tol and pr["acceptance_radius_m"] == routes[pr["vehicle"]].acceptance
        assert len(pr["loiters"]) == len(routes[pr["vehicle"]].loiters)
    ns = "{http://www.opengis.net/kml/2.2}"
    for pm in ET.parse(files["kml"][0]).getroot().iter(f"{ns}Placemark"):
        name = pm.find(f"{ns}name").text
        c = np.array([[float(x) for x in t.split(",")] for t in pm.find(f".//{ns}coordinates").text.split()])
        np.testing.assert_allclose(_local(world, c[:, 0], c[:, 1]), routes[name].waypoints, atol=1e-3)


def _orbit_path(v: Vehicle, rate: float, turns: int, dt: float = 10.0) -> Path:
    """Straight 20 steps, ``turns`` whole turns at ``rate`` (rad/s, sign = direction), straight 20 steps."""
    steps = round(turns * 2 * math.pi / (abs(rate) * dt))
    assert steps * abs(rate) * dt == pytest.approx(turns * 2 * math.pi)
    d = np.concatenate([np.zeros(20), np.full(steps, rate * dt), np.zeros(20)])
    return Path.from_headings(v, v.heading + np.concatenate([[0.0], np.cumsum(d)]), dt)


@pytest.mark.parametrize("sign", [+1, -1])
def test_a_plan_circling_a_point_becomes_a_loiter_item(sign, tmp_path):
    """Three turns at 0.9 of the limit: one LOITER_TURNS (or LOITER_TIME) item, radius signed by direction."""
    v = Vehicle("u", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0, start=(3000.0, 10000.0),
                heading=0.0)
    rate = sign * 0.9 * v.max_turn_rate
    path = _orbit_path(v, rate, 3)
    (orbit,) = find_orbits(path, v, 25.0)
    assert (orbit.start, orbit.end, orbit.turns, orbit.clockwise) == (20, 40, 3, sign < 0)
    assert orbit.radius == pytest.approx(v.speed / abs(rate), abs=0.01)
    r = thin_path(path, v, 25.0)
    assert r.factor == chord_factor(path, 25.0) > 1  # one step of 54 deg cuts the circle by 29 m: finer samples
    assert list(r.indices) == [0, 20 * r.factor, len(r.samples) - 1] and len(r.loiters) == 1
    lo = r.loiters[0]
    assert lo.after == 1 and lo.command == 18 and lo.signed_radius == pytest.approx(-sign * orbit.radius)
    assert r.deviation <= 5.0  # the circle from its tangent entry (the line's 10 deg points, the plan's 27 deg)
    plain = thin_path(path, v, 25.0, loiter="none")
    assert plain.loiters == () and len(plain.indices) > len(r.indices) + 3  # the orbit as waypoints
    timed = thin_path(path, v, 25.0, loiter="time")
    assert timed.loiters[0].command == 19
    assert timed.loiters[0].seconds == round(3 * 2 * math.pi * orbit.radius / v.speed)  # whole seconds
    world = georeference(_flat_world(), CRS, ORIGIN)
    plan = Plan((path,), ("u",))
    for mode, route in (("turns", r), ("time", timed)):
        (wf,) = export_plan(plan, world, [v], "wpl", tmp_path / f"{mode}.waypoints", loiter=mode)
        nav = check_wpl(wf, route, world)
        assert [it.command for it in nav] == [16, 16, lo.command if mode == "turns" else 19, 16]
        assert math.copysign(1, nav[2].param3) == -sign  # MAVLink: positive radius is clockwise
        items = [(it.command, it.x, it.y, it.param1, it.param3) for it in nav]
        assert _fly_back(v, route, items, world) <= 25.0
        (qf,) = export_plan(plan, world, [v], "qgc", tmp_path / f"{mode}.plan", loiter=mode)
        check_qgc_plan(json.loads(qf.read_text()), route, world)


def _flat_world():
    from trajopt_sat.world import World

    return World.from_arrays(np.zeros((80, 80), dtype=np.int8), np.full((80, 80), 100.0), cell_size=250.0,
                             name="flat")


def test_acceptance_radius_rule_and_option(ch3_popup, tmp_path, capsys):
    ch3 = ch3_popup[2][0]
    # ArduPlane: min(WP_RADIUS = turn radius, L1 distance = 0.75 * 17 s * speed / pi)
    assert default_acceptance(ch3) == pytest.approx(0.75 * 17 * ch3.speed / math.pi)
    assert default_acceptance(ch3) == pytest.approx(208.78, abs=0.01)
    assert default_acceptance(ch3, step=10.0) == default_acceptance(ch3)  # 514 m steps: no cap
    assert default_acceptance(ch3, step=3.0) == pytest.approx(0.5 * ch3.speed * 3.0)  # half a 3 s step
    tight = Vehicle("t", speed=20.0, max_turn_rate=math.radians(30), altitude=500.0, start=(0.0, 0.0))
    assert default_acceptance(tight) == pytest.approx(tight.turn_radius)
    v = Vehicle("u", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0, start=(3000.0, 10000.0),
                heading=0.0)
    path = _orbit_path(v, 0.5 * v.max_turn_rate, 1)
    world = georeference(_flat_world(), CRS, ORIGIN)
    r = thin_path(path, v, 25.0, acceptance=40.0)
    assert r.acceptance == 40.0
    (wf,) = export_plan(Plan((path,), ("u",)), world, [v], "wpl", tmp_path / "a.waypoints", acceptance=40.0)
    assert all(it.param2 == pytest.approx(40.0) for it in check_wpl(wf, r, world) if it.command == 16)
    with pytest.raises(ValueError, match=r"acceptance must be a positive number of metres, got -1"):
        thin_path(path, v, 25.0, acceptance=-1)
    with pytest.raises(ValueError, match=r"loiter must be one of turns, time, none, got 'spiral'"):
        export_plan(Plan((path,), ("u",)), world, [v], "wpl", tmp_path / "b.waypoints", loiter="spiral")
    plan_file = tmp_path / "plan.json"
    from trajopt_sat.planfile import save_plan

    save_plan(Plan((path,), ("u",)), plan_file)
    world.save(tmp_path / "flat.npz")
    args = ["export", str(plan_file), "--map", str(tmp_path / "flat.npz"), "--altitude", "1500", "--format",
            "wpl", "--out", str(tmp_path / "c.waypoints")]
    assert cli.main(args + ["--acceptance", "35"]) == 0
    rows = [ln.split("\t") for ln in (tmp_path / "c.waypoints").read_text().splitlines()[3:]]
    assert rows and all(float(row[5]) == 35.0 for row in rows if row[3] == "16")
    assert cli.main(args + ["--acceptance", "0"]) == 2
    assert "acceptance must be a positive number of metres, got 0" in capsys.readouterr().err
