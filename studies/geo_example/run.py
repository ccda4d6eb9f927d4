"""Bring your own area, end to end, on real geodata formats made here (nothing is downloaded).

1. Write a GeoTIFF elevation of 300 x 200 cells of 30 m in UTM zone 33N
   (EPSG:32633), a land-cover GeoTIFF (ESA WorldCover values, 15 m cells, a
   slightly larger extent) and GeoJSON (WGS84) roads and trails
   (:func:`trajopt_sat.geo.write_demo_area`); read them back with rasterio.
2. ``World.from_geotiff`` and ``Scenario.build`` on it; plan with ``mpso`` and
   refine with ``nlp-refine`` (small budgets); every plan checked flyable.
3. Export the refined plan in every format (GeoJSON, QGroundControl
   ``.plan``, ``QGC WPL 110``, KML) and read each back (json, shapely,
   xml, pyproj): every exported waypoint, transformed back to the map's CRS,
   is the plan's sample at its time; the thinned route, flown, is within
   the tolerance.
4. ``trajopt-sat mission run`` on a mission file naming the GeoTIFF.

``--quick`` runs a 90 x 60 cell area, smaller budgets and a 10-minute
mission (what the test runs). Writes ``OUT/results.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

TOLERANCE = 25.0  # m
HERE = Path(__file__).resolve().parent


def _read_back(files: dict, plan, vehicles, world, routes_tol: float) -> dict:
    """Read every exported file back and compare its waypoints with the samples of the plan's track they were
    thinned from (the plan resampled on its arcs as the export does, :func:`trajopt_sat.export.chord_factor`;
    metres)."""
    import pyproj
    import shapely

    from trajopt_sat.export import chord_factor
    from trajopt_sat.paths import resample_path

    to_map = pyproj.Transformer.from_crs("EPSG:4326", world.crs, always_xy=True)
    samples = {n: resample_path(p, v, chord_factor(p, routes_tol)).positions
               for n, p, v in zip(plan.names, plan.paths, vehicles)}

    def err(name, lon, lat):
        X, Y = to_map.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        xy = np.stack([X - world.origin[0], Y - world.origin[1]], axis=1)
        d = np.hypot(*(xy[:, None, :] - samples[name][None, :, :]).transpose(2, 0, 1)).min(axis=1)
        return float(d.max()), len(xy)

    out: dict = {}
    gj = json.loads(files["geojson"][0].read_text())
    rows = []
    for f in gj["features"]:
        line = shapely.geometry.shape(f["geometry"])
        lon, lat = np.asarray(line.coords)[:, 0], np.asarray(line.coords)[:, 1]
        e, k = err(f["properties"]["vehicle"], lon, lat)
        assert len(f["properties"]["times_s"]) == k
        assert f["properties"]["max_deviation_m"] <= routes_tol
        rows.append({"vehicle": f["properties"]["vehicle"], "waypoints": k, "max_error_m": e,
                     "max_deviation_m": f["properties"]["max_deviation_m"]})
    out["geojson"] = rows
    rows = []
    for fpath, name in zip(files["qgc"], plan.names):
        doc = json.loads(fpath.read_text())
        assert doc["fileType"] == "Plan" and doc["version"] == 1
        wps = [it for it in doc["mission"]["items"] if it["command"] == 16]
        e, k = err(name, [it["params"][5] for it in wps], [it["params"][4] for it in wps])
        rows.append({"file": fpath.name, "waypoints": k, "max_error_m": e,
                     "cruise_speed": doc["mission"]["cruiseSpeed"]})
    out["qgc"] = rows
    rows = []
    for fpath, name in zip(files["wpl"], plan.names):
        lines = fpath.read_text().splitlines()
        assert lines[0] == "QGC WPL 110"
        fields = [ln.split("\t") for ln in lines[1:]]
        assert all(len(f) == 12 for f in fields)
        wps = [f for f in fields[1:] if f[3] == "16"]
        e, k = err(name, [float(f[9]) for f in wps], [float(f[8]) for f in wps])
        rows.append({"file": fpath.name, "waypoints": k, "max_error_m": e, "fields_per_line": 12})
    out["wpl"] = rows
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    root = ET.parse(files["kml"][0]).getroot()
    rows = []
    for pm in root.iter("{http://www.opengis.net/kml/2.2}Placemark"):
        name = pm.find("k:name", ns).text
        coords = [c.split(",") for c in pm.find(".//k:coordinates", ns).text.split()]
        e, k = err(name, [float(c[0]) for c in coords], [float(c[1]) for c in coords])
        rows.append({"vehicle": name, "waypoints": k, "max_error_m": e})
    out["kml"] = rows
    return out


def area_scenario(world, *, quick: bool = False):
    """The example's scenario on its area: two 25 m/s UAVs (6 deg/s, 1,500 m), 30 min (10 min ``quick``)."""
    from trajopt_sat.scenario import Scenario
    from trajopt_sat.vehicles import Vehicle

    W = world.width
    vehicles = [Vehicle("uav1", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0, start=(600.0, 600.0),
                        heading=0.0),
                Vehicle("uav2", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0,
                        start=(W - 600.0, 600.0), heading=math.pi)]
    return Scenario.build(world, vehicles=vehicles, prior={"forest": 0.4, "road": 0.4, "open": 0.2},
                          duration=600.0 if quick else 1800.0, dt=10.0, name="geo-example")


def run(out: Path, *, quick: bool = False, seed: int = 0) -> dict:
    import rasterio

    from trajopt_sat import cli
    from trajopt_sat.evaluation import CDP_OBJECTIVE
    from trajopt_sat.export import FORMATS, SUFFIXES, export_plan
    from trajopt_sat.geo import WORLDCOVER_CLASSES, write_demo_area
    from trajopt_sat.planning import PlanningProblem, get_planner
    from trajopt_sat.paths import check_plan, resample_plan
    from trajopt_sat.planfile import save_plan
    from trajopt_sat.world import TERRAIN_NAMES, World

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    shape = (60, 90) if quick else (200, 300)
    files = write_demo_area(out / "data", shape=shape, cell_size=30.0, crs="EPSG:32633", seed=seed)
    with rasterio.open(files["elevation"]) as src:
        raster = {"crs": src.crs.to_string(), "shape": [src.height, src.width], "cell_m": list(src.res)}
    world = World.from_geotiff(files["elevation"], landcover=files["landcover"], roads=files["roads"],
                               trails=files["trails"], classes=WORLDCOVER_CLASSES)
    W = world.width
    sc = area_scenario(world, quick=quick)
    duration = sc.duration
    # the quick area (2.7 x 1.8 km) is too small to turn back in at 30 s steps: it plans on the 10 s grid
    problem = PlanningProblem.sample(sc.with_rate(360 if quick else 120), n_targets=100 if quick else 300,
                                     objective=CDP_OBJECTIVE,
                                     seed=seed)
    mpso = get_planner("mpso", particles=8 if quick else 32, iterations=2 if quick else 6).plan(problem, rng=seed)
    refined = get_planner("nlp-refine", max_iter=10 if quick else 60).plan(problem, warm_start=mpso.plan)
    plans = {"mpso": mpso, "nlp-refine": refined}
    planned = {}
    for name, res in plans.items():
        f = check_plan(res.plan, problem.scenario.vehicles, problem.scenario.bounds)
        assert f.ok, f.summary()
        planned[name] = {"status": res.status.value, "score_cdp": res.score, "flyable": f.ok,
                         "wall_s": res.stats.wall_time}
    # the plan on the scenario's own grid (10 s; planned at 30 s): the exact arcs at the finer times
    plan = resample_plan(refined.plan, sc.vehicles, 3)
    assert check_plan(plan, sc.vehicles, sc.bounds).ok
    plan_file = save_plan(plan, out / "plan.json")
    written = {fmt: export_plan(plan, world, sc.vehicles, fmt, out / f"export/area{SUFFIXES[fmt]}",
                                tolerance=TOLERANCE) for fmt in FORMATS}
    back = _read_back(written, plan, sc.vehicles, world, TOLERANCE)
    # the same export from the command line
    rc_export = cli.main(["export", str(plan_file), "--map", str(files["elevation"]), "--altitude", "1500",
                          "--format", "qgc", "--out",
                          str(out / "export_cli/area.plan"), "--tolerance", str(TOLERANCE)])
    # a mission file naming the GeoTIFF
    text = (HERE / "mission.toml").read_text()
    if quick:
        text = text.replace("duration = 1800.0", f"duration = {duration}").replace(
            "start = [8400.0, 600.0]", f"start = [{W - 600.0}, 600.0]").replace(
            "options = { particles = 16, iterations = 3 }", "options = { particles = 8, iterations = 2 }").replace(
            "samples_per_hour = 120", "samples_per_hour = 360")
    mission_file = out / "mission.toml"
    mission_file.write_text(text)
    rc_mission = cli.main(["mission", "run", str(mission_file), "--out", str(out / "mission")])
    mission = json.loads((out / "mission" / "metrics.json").read_text()) if (out / "mission" / "metrics.json").exists() else None
    results = {
        "area": {"raster": raster, "world_shape": list(world.shape), "cell_size_m": world.cell_size,
                 "crs": world.crs, "origin": list(world.origin), "roads": len(world.roads),
                 "terrain_cells": {n: int((world.terrain == c).sum()) for n, c in TERRAIN_NAMES.items()}},
        "plans": planned,
        "export": {"tolerance_m": TOLERANCE, "files": {k: [str(p.relative_to(out)) for p in v] for k, v in written.items()},
                   "read_back": back, "cli_exit_code": rc_export},
        "mission": {"file": str(mission_file.relative_to(out)), "cli_exit_code": rc_mission, "metrics": mission},
        "quick": quick, "seed": seed, "wall_s": time.perf_counter() - t0,
    }
    (out / "results.json").write_text(json.dumps(results, indent=2, default=str))
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.geo_example", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="out/geo_example")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    r = run(Path(args.out), quick=args.quick, seed=args.seed)
    print(json.dumps({"plans": r["plans"], "read_back": r["export"]["read_back"],
                      "mission_exit": r["mission"]["cli_exit_code"], "wall_s": round(r["wall_s"], 1)}, indent=1))
    return 0 if r["mission"]["cli_exit_code"] == 0 and r["export"]["cli_exit_code"] == 0 else 1
