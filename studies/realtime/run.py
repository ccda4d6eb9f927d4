r"""Real-time missions: what a replan budget buys once planning takes time while the team flies on.

Usage::

    python -m studies.realtime [--quick] [--out DIR] [--seeds N] [--budgets 2 10 30]
        [--planners mpso mpso-nlp ...] [--latencies none budget] [--horizons poisson fixed-30min none]
        [--missions ch3_popup park] [--workers W]

Each cell flies a mission of ``studies/horizon_policies/missions`` (the
Chapter 3 map with pop-up threats, the park) with one planner, one
per-replan budget (``[planner] budget``), one latency rule (``none``:
planning is free; ``budget``: each replan costs its budget in mission time,
the team flying the current plan meanwhile) and one horizon (``poisson``,
``fixed-30min``, ``none`` = one plan flown to the end), for N seeds. A seed
fixes the true targets, the detection draws and the noise, so the cells are
paired (the same truth; the same events where the plans allow).

Planners: ``mpso`` with the mission file's options (what the missions fly
today); any other registered planner with its defaults and only the budget
(``mpso-nlp``: the toolkit's anytime pipeline; ``cma-es`` when the peers
extra is installed). Results per cell: G (and CDP on the park) with 95 %
t-intervals over seeds, the real-time factor (mission time / wall time of
the whole mission, planning included), and paired differences: latency
``budget`` − ``none``, horizon ``poisson`` − ``none``, and each planner −
``mpso`` at the same budget, latency and horizon. Every run is stored under
``DIR/runs/`` as it finishes and skipped on a re-run.

``--quick``: 15-minute missions, 2 seeds, budgets of 1 s, small planners: a
smoke test, not a result.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from trajopt_sat.executor import Task, json_clean
from trajopt_sat.files import output_folder
from trajopt_sat.mission import load_mission, run_mission

from ..horizon_policies.run import HERE as MISSION_HOME
from ..horizon_policies.run import interval
from ..rows import run_cells

DEFAULT_OUT = Path("out/realtime")
HORIZONS: dict[str, dict] = {
    "poisson": {"policy": "poisson"},
    "fixed-30min": {"policy": "fixed", "tau": 1800.0},
    "none": {"policy": "none"},
}
QUICK = {"duration": 900.0, "targets": 60, "mpso": {"particles": 6, "iterations": 1, "waypoint_every": 4}}


def _spec(mission: str, planner: str, budget: float, latency: str, horizon: str, seed: int, quick: bool):
    spec = load_mission(MISSION_HOME / "missions" / f"{mission}.toml", seed=seed)
    pl = {"budget": float(budget)}
    if planner != "mpso":
        pl.update({"name": planner, "options": {}})
    elif quick:
        pl["options"] = dict(QUICK["mpso"])
    changes = {"planner": pl, "horizon": dict(HORIZONS[horizon]), "mission": {"latency": latency}}
    if quick:
        changes["mission"]["duration"] = QUICK["duration"]
        changes["planner"]["targets"] = QUICK["targets"]
        changes["threats"] = tuple(t for t in spec.threats if t.appears_at < QUICK["duration"])
    return spec.replace(**changes)


def run_one(mission: str, planner: str, budget: float, latency: str, horizon: str, seed: int, quick: bool) -> dict:
    """One mission in one cell; its metrics and its wall times."""
    spec = _spec(mission, planner, budget, latency, horizon, seed, quick)
    t0 = time.perf_counter()
    res = run_mission(spec)
    wall = time.perf_counter() - t0
    m = res.metrics
    reps = [e for e in res.log if e["type"] == "replan"]
    return json_clean({
        "G": m["G"], "G_s": m["G_s"], "cdp": m["cdp"], "detections": m["detections"], "replans": m["replans"],
        "uavs_lost": m["uavs_lost"], "wall": wall, "planning_wall": m["planning_time"],
        "real_time_factor": spec.mission.duration / wall if wall > 0 else None,
        "latency_charged": float(sum(e.get("latency", 0.0) for e in reps)),
        "kept_current": int(sum(e.get("kept") == "current" for e in reps)),
    })


def cell_key(mission, planner, budget, latency, horizon) -> str:
    return f"{mission}/{planner}/b{budget:g}/{latency}/{horizon}"


def _values(results, key, seeds, metric):
    return np.array([results[f"{key}/{s}"][metric] for s in seeds], dtype=float)


def summarise(results: dict, cells: list[tuple], seeds: list[int]) -> dict:
    """Per cell: intervals of G, CDP and the real-time factor, and the paired differences (module docstring)."""
    out = {}
    have = {cell_key(*c) for c in cells}
    for c in cells:
        mission, planner, budget, latency, horizon = c
        key = cell_key(*c)
        row = {m: interval(_values(results, key, seeds, m)) for m in ("G", "G_s", "cdp", "replans",
                                                                      "real_time_factor", "latency_charged")}
        pairs = {"latency_cost": cell_key(mission, planner, budget, "none", horizon),
                 "poisson_vs_one_plan": cell_key(mission, planner, budget, latency, "none"),
                 "vs_mpso": cell_key(mission, "mpso", budget, latency, horizon)}
        for name, other in pairs.items():
            if other in have and other != key:
                if name == "poisson_vs_one_plan" and horizon != "poisson":
                    continue
                for metric, tag in (("G", "dG"), ("cdp", "dCDP")):
                    d = _values(results, key, seeds, metric) - _values(results, other, seeds, metric)
                    row[f"{tag}_{name}"] = interval(d)
        out[key] = row
    return out


def table(summary: dict) -> str:
    lines = [f"{'cell':<44} {'G (1e6)':>24} {'CDP':>7} {'RTF':>7} {'ΔG latency':>22} {'ΔG vs mpso':>22} "
             f"{'ΔCDP vs mpso (pt)':>22} {'ΔG poisson-none':>22}"]

    def iv(r, scale=1e6):
        if r is None:
            return f"{'':>22}"
        return f"{r['mean'] / scale:7.2f} [{r['lo'] / scale:6.2f},{r['hi'] / scale:6.2f}]"

    for key, r in summary.items():
        lines.append(f"{key:<44} {iv(r['G']):>24} {100 * r['cdp']['mean']:6.1f}% {r['real_time_factor']['mean']:6.0f}x "
                     f"{iv(r.get('dG_latency_cost')):>22} {iv(r.get('dG_vs_mpso')):>22} "
                     f"{iv(r.get('dCDP_vs_mpso'), 0.01):>22} {iv(r.get('dG_poisson_vs_one_plan')):>22}")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m studies.realtime", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="15-minute missions, 2 seeds, 1 s budgets (smoke test)")
    ap.add_argument("--out", type=output_folder, default=None, help=f"output folder (default {DEFAULT_OUT}[_quick])")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per cell (default 30; 2 with --quick)")
    ap.add_argument("--budgets", type=float, nargs="+", default=None, help="seconds per replan (default 2 10 30)")
    ap.add_argument("--planners", nargs="+", default=None, help="default: mpso mpso-nlp, and cma-es if registered")
    ap.add_argument("--latencies", nargs="+", default=["none", "budget"], choices=["none", "budget"])
    ap.add_argument("--horizons", nargs="+", default=list(HORIZONS), choices=list(HORIZONS))
    ap.add_argument("--missions", nargs="+", default=["ch3_popup", "park"], choices=["ch3_popup", "park"])
    ap.add_argument("--workers", type=int, default=1,
                    help="processes (default 1: cells charge wall time, and parallel runs would slow each other)")
    ap.add_argument("--recompute", action="store_true", help="recompute results other code computed")
    return ap


def _default_planners() -> list[str]:
    from trajopt_sat.planning import available_planners

    return ["mpso", "mpso-nlp"] + (["cma-es"] if "cma-es" in available_planners() else [])


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    out = Path(args.out) if args.out else Path(str(DEFAULT_OUT) + ("_quick" if args.quick else ""))
    n = args.seeds if args.seeds is not None else (2 if args.quick else 30)
    if n < 2:
        _parser().error("--seeds must be at least 2 (intervals need two)")
    seeds = list(range(1, n + 1))
    budgets = args.budgets or ([1.0] if args.quick else [2.0, 10.0, 30.0])
    planners = args.planners or (["mpso"] if args.quick else _default_planners())
    cells = [(m, p, b, lat, h) for m in args.missions for p in planners for b in budgets for lat in args.latencies
             for h in args.horizons]
    tasks = [Task(f"{cell_key(*c)}/{s}", run_one, {"mission": c[0], "planner": c[1], "budget": c[2], "latency": c[3],
                                                   "horizon": c[4], "seed": s, "quick": bool(args.quick)})
             for c in cells for s in seeds]
    t0 = time.perf_counter()
    results = run_cells(tasks, out, workers=args.workers, recompute=args.recompute)
    if results is None:
        return 2
    summary = summarise(results, cells, seeds)
    doc = {"cells": [cell_key(*c) for c in cells], "seeds": seeds, "quick": bool(args.quick), "summary": summary,
           "runs": results}
    (out / "results.json").write_text(json.dumps(json_clean(doc), indent=1))
    text = table(summary)
    (out / "table.txt").write_text(text + "\n")
    print(text)
    print(f"wrote {out / 'results.json'} ({len(tasks)} runs, {time.perf_counter() - t0:.0f} s)")
    return 0
