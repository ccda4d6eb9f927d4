"""Plans out: thinning within the tolerance (flown at the vehicle's speed and turn rate), every format's fields,
and the export round trip through WGS84."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pyproj = pytest.importorskip("pyproj")
shapely = pytest.importorskip("shapely")

from solvers.patterns import ladder_plan  # noqa: E402
from mission_files import check_qgc_plan, check_wpl  # noqa: E402
from trajopt_sat import cli  # noqa: E402
from trajopt_sat.export import (chord_factor, export_plan, fly_route, polyline_deviation, route_deviation,  # noqa: E402
                                route_polyline, thin_path, thin_plan,
                                vehicles_from_plan)
from trajopt_sat.geo import WORLDCOVER_CLASSES, georeference, write_demo_area  # noqa: E402
from trajopt_sat.scenario import Scenario, builtin_scenario  # noqa: E402
from trajopt_sat.paths import Path, check_path, resample_path  # noqa: E402
from trajopt_sat.planfile import save_plan  # noqa: E402
from trajopt_sat.vehicles import Vehicle  # noqa: E402
from trajopt_sat.world import World  # noqa: E402


@pytest.fixture(scope="module")
def area_plan(tmp_path_factory):
    """A small UTM area and a flyable 2-UAV plan on it (random turns, seeded)."""
    folder = tmp_path_factory.mktemp("exp")
    files = write_demo_area(folder, shape=(100, 150), cell_size=30.0)
    world = World.from_geotiff(files["elevation"], landcover=files["landcover"], roads=files["roads"],
                               classes=WORLDCOVER_CLASSES)
    team = [Vehicle("uav1", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0, start=(1500.0, 1500.0),
                    heading=0.0),
            Vehicle("uav2", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0, start=(3000.0, 1500.0),
                    heading=math.pi / 2)]
    sc = Scenario.build(world, vehicles=team, duration=1200.0, dt=10.0)
    from trajopt_sat.planning import PlanningProblem, get_planner
    from trajopt_sat.evaluation import CDP_OBJECTIVE

    problem = PlanningProblem.sample(sc, n_targets=100, objective=CDP_OBJECTIVE, seed=0)
    plan = get_planner("mpso", particles=8, iterations=2).plan(problem, rng=1).plan
    return folder, world, sc, plan


def _random_path(v: Vehicle, n: int, seed: int, dt: float = 10.0) -> Path:
    rng = np.random.default_rng(seed)
    rate = np.cumsum(rng.normal(0, 0.3, n - 1)).clip(-1, 1) * v.max_turn_rate
    h = v.heading + np.concatenate([[0.0], np.cumsum(rate * dt)])
    return Path.from_headings(v, h, dt)


@pytest.mark.parametrize("tol", [25.0, 100.0])
def test_thinned_route_flown_stays_within_tolerance(tol):
    """Built-in ladders and random flyable paths: re-flown independently, within tol of the plan's track."""
    cases = []
    for name in ("ch3", "park"):
        sc = builtin_scenario(name)
        p = ladder_plan(sc)
        cases += list(zip(p.paths, sc.vehicles))
    v = Vehicle("r", speed=25.0, max_turn_rate=math.radians(6), altitude=1000.0, start=(0.0, 0.0))
    cases += [(_random_path(v, 181, s), v) for s in range(3)]
    for path, veh in cases:
        r = thin_path(path, veh, tol)
        assert r.factor == chord_factor(path, tol)
        path = resample_path(path, veh, r.factor) if r.factor > 1 else path  # the samples the route indexes
        assert chord_factor(path, tol) == 1  # one step of the resampled path holds half the tolerance
        assert r.indices[0] == 0 and r.indices[-1] == len(path) - 1
        assert len(r.indices) < (len(path) if veh is not v else len(path) + 1)  # random paths turn everywhere
        np.testing.assert_array_equal(r.waypoints, path.positions[r.indices])
        flown, done = fly_route(veh, r.waypoints, path.dt, start_heading=float(path.headings[0]),
                                acceptance=r.acceptance, max_steps=4 * len(path), loiters=r.loiters)
        assert done
        assert check_path(flown, veh, check_start=False).ok  # flyable at the vehicle's speed and turn rate
        d = route_deviation(flown, path)
        # the straight legs between the waypoints (what a line-following autopilot flies) too
        d_line = polyline_deviation(route_polyline(r), path, 0.5)
        # (the export measures on the track resampled finer, its arcs to 4 % of tol: at most that much more)
        assert max(d, d_line) <= r.deviation + 0.05 * tol and r.deviation <= tol + 1e-9
        # every plan sample lies within tol of the flown track
        assert shapely.distance(shapely.points(path.positions), shapely.LineString(flown.positions)).max() <= tol


def test_tolerance_zero_keeps_every_sample_and_bad_tolerance():
    sc = builtin_scenario("park")
    p = ladder_plan(sc).paths[0]
    assert len(thin_path(p, sc.vehicles[0], 0.0).indices) == len(p)
    with pytest.raises(ValueError, match=r"tolerance must be a number of metres >= 0, got -1"):
        thin_path(p, sc.vehicles[0], -1)


def _to_local(world, lon, lat):
    t = pyproj.Transformer.from_crs("EPSG:4326", world.crs, always_xy=True)
    X, Y = t.transform(np.asarray(lon, float), np.asarray(lat, float))
    return np.stack([X - world.origin[0], Y - world.origin[1]], axis=1)


def test_export_round_trip_every_format(area_plan, tmp_path):
    _, world, sc, plan = area_plan
    tol = 25.0
    routes = {r.name: r for r in thin_plan(plan, sc.vehicles, tol)}
    files = {fmt: export_plan(plan, world, sc.vehicles, fmt, tmp_path / f"area.{ext}", tolerance=tol)
             for fmt, ext in (("geojson", "geojson"), ("qgc", "plan"), ("wpl", "waypoints"), ("kml", "kml"))}
    assert [f.name for f in files["qgc"]] == ["area_uav1.plan", "area_uav2.plan"]
    samples = {n: p for n, p in zip(plan.names, plan.paths)}

    def check(name, lon, lat, times=None):
        xy = _to_local(world, lon, lat)
        r = routes[name]
        assert len(xy) == len(r.indices)
        # each exported waypoint, back in the map's CRS, is the plan's sample at its time (mm)
        np.testing.assert_allclose(xy, r.samples.positions[r.indices], atol=1e-3)
        if times is not None:
            np.testing.assert_allclose(times, r.samples.times[r.indices])
        # and the route through them, flown, is within the tolerance of every plan sample
        flown, done = fly_route(sc.vehicles[plan.names.index(name)], xy, r.samples.dt,
                                start_heading=float(samples[name].headings[0]), acceptance=r.acceptance,
                                max_steps=4 * len(r.samples), loiters=r.loiters)
        assert done and route_deviation(flown, r.samples) <= tol + 0.01

    gj = json.loads(files["geojson"][0].read_text())
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == 2
    for f in gj["features"]:
        line = shapely.geometry.shape(f["geometry"])
        assert line.geom_type == "LineString" and line.has_z
        c = np.asarray(line.coords)
        assert np.all(c[:, 2] == 1500.0)
        pr = f["properties"]
        assert pr["speed_m_s"] == 25.0 and pr["crs"] == "EPSG:32633" and pr["max_deviation_m"] <= tol
        check(pr["vehicle"], c[:, 0], c[:, 1], pr["times_s"])

    for fpath, name in zip(files["qgc"], plan.names):
        doc = json.loads(fpath.read_text())
        check_qgc_plan(doc, routes[name], world)  # the fields QGroundControl reads
        assert doc["fileType"] == "Plan" and doc["version"] == 1 and doc["groundStation"]
        m = doc["mission"]
        assert m["version"] == 2 and m["cruiseSpeed"] == 25.0 and m["vehicleType"] == 1
        assert len(m["plannedHomePosition"]) == 3 and "geoFence" in doc and "rallyPoints" in doc
        assert [it["doJumpId"] for it in m["items"]] == list(range(1, len(m["items"]) + 1))
        assert m["items"][0]["command"] == 178 and m["items"][0]["params"][1] == 25.0
        wps = [it for it in m["items"][1:] if it["command"] != 18]  # loiter items: tests/test_export_missions.py
        for it in wps:
            assert it["type"] == "SimpleItem" and it["command"] == 16 and it["frame"] == 0
            assert len(it["params"]) == 7 and it["params"][6] == 1500.0 and it["Altitude"] == 1500.0
            assert it["AltitudeMode"] == 2 and it["autoContinue"] is True
        check(name, [it["params"][5] for it in wps], [it["params"][4] for it in wps])

    for fpath, name in zip(files["wpl"], plan.names):
        check_wpl(fpath, routes[name], world)  # pymavlink's MAVWPLoader reads what was written
        lines = fpath.read_text().splitlines()
        assert lines[0] == "QGC WPL 110"
        rows = [ln.split("\t") for ln in lines[1:]]
        assert all(len(r) == 12 for r in rows)
        assert [int(r[0]) for r in rows] == list(range(len(rows)))
        assert rows[0][1] == "1" and all(r[1] == "0" for r in rows[1:])  # home is current
        assert rows[1][3] == "178" and float(rows[1][5]) == 25.0
        wps = [r for r in rows[2:] if r[3] != "18"]
        assert all(r[3] == "16" and r[2] == "0" and float(r[10]) == 1500.0 and r[11] == "1" for r in wps)
        check(name, [float(r[9]) for r in wps], [float(r[8]) for r in wps])

    root = ET.parse(files["kml"][0]).getroot()
    ns = "{http://www.opengis.net/kml/2.2}"
    pms = list(root.iter(f"{ns}Placemark"))
    assert len(pms) == 2
    for pm in pms:
        assert pm.find(f".//{ns}altitudeMode").text == "absolute"
        c = np.array([[float(v) for v in t.split(",")] for t in pm.find(f".//{ns}coordinates").text.split()])
        check(pm.find(f"{ns}name").text, c[:, 0], c[:, 1])


def test_export_needs_a_crs(tmp_path):
    sc = builtin_scenario("park")
    plan = ladder_plan(sc)
    with pytest.raises(ValueError, match=r"map 'park' has no CRS"):
        export_plan(plan, sc.world, sc.vehicles, "geojson", tmp_path / "p.geojson")
    (f,) = export_plan(plan, sc.world, sc.vehicles, "geojson", tmp_path / "p.geojson", crs="EPSG:32633",
                       origin=(450_000.0, 5_000_000.0))
    c = json.loads(f.read_text())["features"][0]["geometry"]["coordinates"][0]
    placed = georeference(sc.world, "EPSG:32633", (450_000.0, 5_000_000.0))
    np.testing.assert_allclose(_to_local(placed, [c[0]], [c[1]])[0], plan.paths[0].positions[0], atol=1e-3)
    with pytest.raises(ValueError, match=r"format must be one of geojson, qgc, wpl, kml, html, got 'gpx'"):
        export_plan(plan, sc.world, sc.vehicles, "gpx", tmp_path / "p.gpx", crs="EPSG:32633", origin=(0, 0))


def test_cli_export(tmp_path, capsys, area_plan):
    folder, world, sc, plan = area_plan
    pf = save_plan(plan, tmp_path / "plan.json")
    rc = cli.main(["export", str(pf), "--map", str(folder / "elevation.tif"), "--altitude", "1500", "--format",
                   "wpl", "--out", str(tmp_path / "m.waypoints")])
    assert rc == 0 and (tmp_path / "m_uav1.waypoints").exists()
    placed = world  # the GeoTIFF's own CRS
    for r, n in zip(thin_plan(plan, vehicles_from_plan(plan, 1500.0)), plan.names):
        check_wpl(tmp_path / f"m_{n}.waypoints", r, placed)
    inferred = vehicles_from_plan(plan, 1500.0)
    assert inferred[0].speed == pytest.approx(25.0) and inferred[0].max_turn_rate <= math.radians(6) * (1 + 1e-6)
    park = save_plan(ladder_plan(builtin_scenario("park")), tmp_path / "park.json")
    rc = cli.main(["export", str(park), "--scenario", "park", "--format", "kml", "--out", str(tmp_path / "p.kml")])
    err = capsys.readouterr().err
    assert rc == 2 and "no CRS" in err and "--crs" in err
    rc = cli.main(["export", str(park), "--scenario", "park", "--format", "kml", "--out", str(tmp_path / "p.kml"),
                   "--crs", "EPSG:32633", "--origin", "450000", "5000000", "--tolerance", "100"])
    assert rc == 0 and (tmp_path / "p.kml").exists()
    rc = cli.main(["export", str(park), "--scenario", "park", "--format", "kml", "--out", str(tmp_path / "p.kml"),
                   "--crs", "EPSG:4326", "--origin", "15", "46"])
    assert rc == 2 and "not a projected CRS" in capsys.readouterr().err
