"""Fly the toolkit's plans in JSBSim: cross-track, time lag and value retained, in still air and in wind.

Plans (``PLANS``):

* ``ch3-mpso-nlp`` -- the main job's planner on Chapter 3 (``mpso-nlp``, 120
  samples/h, upsampled exactly to 360/h) with *smaller* options than the main
  job's (``SMALL``: 32 particles, 2 iterations, a short polish) so that the
  study runs in minutes; the plan's shape (2 h, two 100 kt UAVs at the 2 deg/s
  limit) is the main job's;
* ``park-mpso-nlp`` (the same small options, CDP) and ``park-trail`` (the
  trail-following pattern) on the lost-hiker park;
* ``geo-example`` -- the refined plan of ``studies.geo_example`` on its
  GeoTIFF area (UTM 33N), run as that study runs;
* ``ch3-popup`` -- the flown plan of the mission
  ``studies/horizon_policies/missions/ch3_popup.toml``.

Each plan is exported to QGroundControl ``.plan`` files with the default
export settings (:func:`trajopt_sat.export.export_plan`, tolerance 25 m),
the files are read back and flown in JSBSim (:mod:`trajopt_sat.flight`) in
still air and in a steady 5 m/s wind from the west (``WIND``) -- holding
the airspeed, as the exported speed item says, and holding the ground
speed (``CONDITIONS``) -- and the
flown tracks are scored by the evaluator on fresh targets (their own seed,
never the planner's): :func:`trajopt_sat.flightcheck.check_flights`. The
synthetic maps (Chapter 3, park) are placed in UTM 33N at ``ORIGIN``. A plan
that does not export is reported with the export's error.

Outputs in ``--out``: ``runs/`` (resumable, :class:`trajopt_sat.executor.RunStore`),
``flights/NAME_CONDITION/`` (track CSV and GeoJSON, figure, summary of each
flight), ``results.json`` and ``table.md``. ``--quick``: 15-minute plans,
tiny budgets, the geo example's quick area, no ``ch3-popup``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from trajopt_sat.files import output_folder

CRS = "EPSG:32633"
ORIGIN = (400000.0, 5000000.0)  # m, UTM 33N: the synthetic maps' lower-left corner (about 45.1 N, 13.7 E)
WIND = (5.0, 270.0)  # m/s, from deg
SMALL = {"particles": 32, "iterations": 2, "polish_evaluations": 200, "polish_targets": 2000,
         "polish_select_targets": 10_000, "confirm_targets": 2000, "refine_starts": 1, "max_iter": 40}
TINY = {"particles": 8, "iterations": 1, "polish_evaluations": 0, "confirm_targets": 500, "refine_starts": 1,
        "max_iter": 5}
PLANS = ("ch3-mpso-nlp", "park-mpso-nlp", "park-trail", "geo-example", "ch3-popup")
POPUP = Path(__file__).resolve().parents[1] / "horizon_policies" / "missions" / "ch3_popup.toml"


def _placed(sc):
    from trajopt_sat.geo import georeference

    return sc if sc.world.crs is not None else sc.replace(world=georeference(sc.world, CRS, ORIGIN))


def _scenario(name: str, out: str, quick: bool):
    """The scenario a plan is scored on, its map placed on Earth."""
    from trajopt_sat.scenario import get_scenario

    dur = {"duration_h": 0.25} if quick else {}
    if name.startswith("ch3-mpso"):
        return _placed(get_scenario("ch3", **dur))
    if name.startswith("park"):
        return _placed(get_scenario("park", **dur))
    if name == "geo-example":
        from trajopt_sat.geo import WORLDCOVER_CLASSES, write_demo_area
        from trajopt_sat.world import World

        from studies.geo_example.run import area_scenario

        f = write_demo_area(Path(out) / "geo_area", shape=(60, 90) if quick else (200, 300), cell_size=30.0,
                            crs="EPSG:32633", seed=0)
        world = World.from_geotiff(f["elevation"], landcover=f["landcover"], roads=f["roads"], trails=f["trails"],
                                   classes=WORLDCOVER_CLASSES)
        return area_scenario(world, quick=quick)
    from trajopt_sat.mission import load_mission
    from trajopt_sat.mission.setup import mission_scenario

    return _placed(mission_scenario(load_mission(POPUP)))


def _objective(name: str):
    from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE

    return CDP_OBJECTIVE if name.startswith(("park", "geo")) else G1_OBJECTIVE


def make_plan(name: str, out: str, quick: bool, seed: int) -> dict:
    """The plan ``name`` (module docstring) as a plan dict, with how it was made."""
    from trajopt_sat.paths import check_plan
    from trajopt_sat.planfile import plan_to_dict, read_plan

    t0 = time.perf_counter()
    if name == "geo-example":
        from studies.geo_example.run import run as geo_run

        geo_run(Path(out) / "geo_example", quick=quick, seed=seed)
        plan = read_plan(Path(out) / "geo_example" / "plan.json")
        how = "studies.geo_example (its nlp-refine plan on the 10 s grid)"
    elif name == "ch3-popup":
        from trajopt_sat import cli

        run_dir = Path(out) / "ch3_popup_run"
        rc = cli.main(["mission", "run", str(POPUP), "--out", str(run_dir)])
        if rc != 0:
            raise RuntimeError(f"mission run {POPUP} failed ({rc})")
        plan = read_plan(run_dir / "flown_plan.json")
        how = f"trajopt-sat mission run {POPUP.name}: its flown plan"
    else:
        plan, how = _planned(name, quick, seed)
    sc = _scenario(name, out, quick)
    feas = check_plan(plan, sc.vehicles, sc.bounds)
    return {"plan": plan_to_dict(plan), "how": how, "flyable": bool(feas.ok), "wall_s": time.perf_counter() - t0}


def _planned(name: str, quick: bool, seed: int):
    from trajopt_sat.paths import resample_plan
    from trajopt_sat.planning import PlanningProblem, get_planner

    sc = _scenario(name, "", quick)
    if name == "park-trail":
        problem = PlanningProblem.sample(sc, n_targets=10, n_guide=0, n_score=1)
        return get_planner("trail").plan(problem, rng=seed).plan, "trail (pattern)"
    opts = TINY if quick else SMALL
    coarse = sc.with_rate(120)
    problem = PlanningProblem.sample(coarse, n_targets=100 if quick else 500, objective=_objective(name), seed=seed)
    res = get_planner("mpso-nlp", **opts).plan(problem, rng=seed)
    return resample_plan(res.plan, sc.vehicles, 3), f"mpso-nlp {opts} at 120 samples/h, upsampled x3"


CONDITIONS = {"still": (None, None), "wind": (WIND, None), "wind-ground": (WIND, True)}


def fly_plan(name: str, plan: dict, condition: str, out: str, quick: bool, seed: int) -> dict:
    """Export ``plan`` (QGC, default settings), read the files back, fly them in JSBSim and score the tracks."""
    from trajopt_sat.executor import derive_seed, json_clean
    from trajopt_sat.export import export_plan
    from trajopt_sat.flight import FlightSettings
    from trajopt_sat.flightcheck import check_flights, write_flight
    from trajopt_sat.planfile import plan_from_dict

    wind, ground = CONDITIONS[condition]
    sc = _scenario(name, out, quick)
    p = plan_from_dict(plan)
    sc = sc.replace(duration=float(p.times[-1] - p.times[0]))
    try:
        files = export_plan(p, sc.world, sc.vehicles, "qgc", Path(out) / "export" / name / "mission.plan")
    except ValueError as exc:
        return {"exported": False, "error": str(exc)}
    runs, n = (2, 300) if quick else (5, 2000)
    tseed = derive_seed(seed, f"targets/{name}")
    targets = sc.sample_runs(runs, n, tseed)
    try:
        summary, flights = check_flights(p, sc, files, targets=targets, runs=runs, seed=tseed,
                                         objective=_objective(name),
                                         settings=FlightSettings(wind=wind, ground_speed=ground))
    except ValueError as exc:  # a flight the autopilot lost
        return {"exported": True, "flown": False, "error": str(exc)}
    summary["targets"] = {"runs": runs, "per_run": n, "seed": tseed}
    write_flight(Path(out) / "flights" / f"{name}_{condition}", summary, flights, p)
    waypoints = [sum(1 for it in json.loads(Path(f).read_text())["mission"]["items"] if it["command"] == 16)
                 for f in files]
    return json_clean({"exported": True, "waypoints": waypoints, **summary})


FORMATS = ("qgc", "wpl", "geojson", "kml")


def export_formats(name: str, plan: dict, out: str, quick: bool, seed: int) -> dict:
    """Export ``plan`` in every ground-station and GIS format (default settings) and measure, per format, how far
    the route written strays from the plan's track: QGC and WPL read back and flown as lines (the flight
    check's route, loiters as circles), GeoJSON's ``max_deviation_m`` (the export's own measure)."""
    from trajopt_sat.export import DEFAULT_TOLERANCE, export_plan, polyline_deviation
    from trajopt_sat.flightcheck import mission_route, read_mission
    from trajopt_sat.paths import resample_path
    from trajopt_sat.planfile import plan_from_dict

    sc = _scenario(name, out, quick)
    p = plan_from_dict(plan)
    track = [resample_path(q, v, 4) for q, v in zip(p.paths, sc.vehicles)]  # the plan's arcs, to 1-2 m
    rows = {}
    for fmt in FORMATS:
        target = Path(out) / "formats" / name / f"mission{'.plan' if fmt == 'qgc' else '.' + fmt}"
        try:
            files = export_plan(p, sc.world, sc.vehicles, fmt, target)
        except ValueError as exc:
            rows[fmt] = {"exported": False, "error": str(exc)}
            continue
        if fmt == "geojson":
            feats = json.loads(files[0].read_text())["features"]
            dev = [float(ft["properties"]["max_deviation_m"]) for ft in feats]
        elif fmt == "kml":
            dev = None
        else:
            dev = [polyline_deviation(mission_route(read_mission(f), sc.world, speed=v.speed,
                                                    turn_radius=v.turn_radius).points, t)
                   for f, v, t in zip(files, sc.vehicles, track)]
        rows[fmt] = {"exported": True, "files": len(files), "deviation_m": dev, "tolerance_m": DEFAULT_TOLERANCE}
    return rows


def _row(name: str, r: dict) -> str:
    still, windy, ground = r["still"], r["wind"], r["wind-ground"]
    if not still.get("exported"):
        return f"| {name} | does not export: {still['error'][:160]} |" + " |" * 9
    if "value" not in still:
        return f"| {name} | not flown: {still['error'][:160]} |" + " |" * 9
    v = still["value"]
    cells = [name, "/".join(map(str, still["waypoints"])), f"{v['metric']} {v['planned']:.4g}"]
    for x in (still, windy, ground):
        if "value" not in x:
            cells += [f"not flown: {x['error'][:100]}", "", ""]
            continue
        cells += [f"{x['cross_track_max_m']:.0f} / {x['cross_track_p95_m']:.0f}", f"{x['lag_max_s']:.0f}",
                  f"**{x['retained']:.4f}**" if x is still else f"{x['retained']:.4f}"]
    return "| " + " | ".join(cells) + " |"


def table(results: dict) -> str:
    """The Markdown table of the study (module docstring)."""
    w = f"wind {WIND[0]:g} m/s from {WIND[1]:g} deg"
    head = ("| plan | waypoints | planned | still air: cross-track max / p95, m | lag max, s | retained | "
            f"{w}, airspeed hold: cross-track, m | lag, s | retained | {w}, ground-speed hold: cross-track, m | "
            "lag, s | retained |\n" + "| --- " * 12 + "|")
    return "\n".join([head, *(_row(n, results[n]) for n in results)]) + "\n"


def formats_table(results: dict) -> str:
    """Per plan and format: exported, and the largest distance of the written route from the plan (m)."""
    lines = ["| plan | " + " | ".join(FORMATS) + " |", "| --- " * (len(FORMATS) + 1) + "|"]
    for n, r in results.items():
        cells = []
        for fmt in FORMATS:
            x = r["formats"][fmt]
            if not x["exported"]:
                cells.append(f"does not export: {x['error'][:80]}")
            elif x["deviation_m"] is None:
                cells.append(f"{x['files']} file(s)")
            else:
                cells.append(f"{max(x['deviation_m']):.1f} m")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.flight_check", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="15-minute plans, tiny budgets, no ch3-popup")
    ap.add_argument("--out", type=output_folder, default="results/flight_check", help="output folder (resumable)")
    ap.add_argument("--only", nargs="+", choices=PLANS, default=None, help="plans to fly")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--recompute", action="store_true", help="recompute results stored by other code")
    a = ap.parse_args(argv)
    from trajopt_sat.executor import LocalExecutor, RunStore, StaleResultsError, Task, run_tasks

    out = Path(a.out)
    names = a.only or [n for n in PLANS if not (a.quick and n == "ch3-popup")]
    store = RunStore(out)
    mode = "recompute" if a.recompute else "error"

    def progress(done, total, key, wall):
        print(f"[{done}/{total}] {key} ({wall:.1f} s)", flush=True)

    common = {"out": str(out), "quick": a.quick, "seed": a.seed}
    try:
        plans = run_tasks([Task(f"plan/{n}", make_plan, {"name": n, **common}) for n in names], store,
                          LocalExecutor(1), progress=progress, on_code_change=mode)
        flights = [Task(f"fly/{n}/{c}", fly_plan, {"name": n, "plan": plans[f"plan/{n}"]["plan"], "condition": c,
                                                    **common})
                   for n in names for c in CONDITIONS]
        flown = run_tasks(flights, store, LocalExecutor(1), progress=progress, on_code_change=mode)
        exports = run_tasks([Task(f"formats/{n}", export_formats, {"name": n, "plan": plans[f"plan/{n}"]["plan"],
                                                                    **common}) for n in names],
                            store, LocalExecutor(1), progress=progress, on_code_change=mode)
    except StaleResultsError as exc:
        print(f"flight_check: error: {exc}", file=__import__("sys").stderr)
        return 2
    results = {n: {"how": plans[f"plan/{n}"]["how"], "flyable": plans[f"plan/{n}"]["flyable"],
                   **{c: flown[f"fly/{n}/{c}"] for c in CONDITIONS}, "formats": exports[f"formats/{n}"]}
               for n in names}
    (out / "results.json").write_text(json.dumps({"wind": list(WIND), "crs": CRS, "origin": list(ORIGIN),
                                                  "quick": a.quick, "plans": results}, indent=2))
    text = table(results) + "\n" + formats_table(results)
    (out / "table.md").write_text(text)
    print(text)
    return 0
