"""How cost grows: evaluation against targets, planners against vehicles and mission hours.

Usage::

    python -m studies.scaling [--quick] [--out DIR] [--only targets|vehicles|hours] [--recompute]

Three sweeps on the Chapter 3 map, each point run in a fresh Python process
(so its peak resident memory is its own) and kept in ``DIR/runs/`` as it
finishes (a stopped study resumes where it stopped):

* **targets**: ``trajopt-sat evaluate``'s streamed evaluation
  (:func:`trajopt_sat.streaming.evaluate_stream`, sampling included) of the
  informed ladder, 2 UAVs, 2 h at 360 samples/h, for 10^4 .. 10^7 targets
  (10 runs, 1 GiB chunks): wall time and peak RSS;
* **vehicles**: ``pso``, ``mpso``, ``nlp-refine`` and ``mpso-nlp`` at a fixed
  budget (:data:`BUDGETS`) planning 2 h for 2, 4, 8 and 16 UAVs;
* **hours**: the same planners and budgets, 2 UAVs, for 2, 4 and 8 h.

A team of ``U`` is ``U`` copies of Chapter 3's UAV spread evenly along the
southern start line (:func:`fleet_scenario`). Planning runs at 120 samples/h
with 500 guide targets; each plan is checked flyable. The log-log slope of
each sweep (least squares of log time on log size) is in
``DIR/results.json`` and ``DIR/scaling.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from trajopt_sat.files import atomic_write_text, output_folder

DEFAULT_OUT = Path("out/scaling")
PLANNERS = ("pso", "mpso", "nlp-refine", "mpso-nlp")
#: the fixed budget of each planner in the vehicle and hour sweeps
BUDGETS: dict[str, dict] = {
    "pso": dict(particles=64, iterations=5),
    "mpso": dict(particles=64, iterations=5),
    "nlp-refine": dict(max_iter=20, rounds=1),
    "mpso-nlp": dict(particles=32, iterations=2, max_iter=20, refine_starts=1, polish_evaluations=100),
}
TARGETS = (10_000, 100_000, 1_000_000, 10_000_000)
QUICK_TARGETS = (10_000, 40_000)
VEHICLES = (2, 4, 8, 16)
QUICK_VEHICLES = (2, 4)
HOURS = (2.0, 4.0, 8.0)
QUICK_HOURS = (1.0, 2.0)


def fleet_scenario(vehicles: int, hours: float, *, samples_per_hour: float | None = None):
    """Chapter 3 with ``vehicles`` copies of its UAV evenly along the southern start line, for ``hours``."""
    from trajopt_sat.scenario import builtin_scenario

    if isinstance(vehicles, bool) or not isinstance(vehicles, int) or vehicles < 1:
        raise ValueError(f"vehicles must be a positive integer, got {vehicles!r}")
    if not (isinstance(hours, (int, float)) and math.isfinite(hours) and hours > 0):
        raise ValueError(f"hours must be a positive number, got {hours!r}")
    base = builtin_scenario("ch3")
    v0 = base.vehicles[0]
    w = base.world.width
    xs = [w / 2] if vehicles == 1 else [w * (0.02 + 0.96 * i / (vehicles - 1)) for i in range(vehicles)]
    team = tuple(replace(v0, name=f"uav{i + 1}", start=(x, v0.start[1]), heading=math.pi / 2) for i, x in enumerate(xs))
    sc = base.replace(vehicles=team, duration=float(hours) * 3600.0)
    return sc.with_rate(samples_per_hour) if samples_per_hour else sc


# ---------------------------------------------------------------------------
# one point, in a child process


def _child(kind: str, args: dict) -> dict:
    """Run one point in a new interpreter; return its JSON line (with its own peak RSS)."""
    code = ("import json, sys; from studies.scaling.run import _point; "
            "print('@@' + json.dumps(_point(sys.argv[1], json.loads(sys.argv[2]))))")
    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code, kind, json.dumps(args)], capture_output=True, text=True,
                         env=env, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"scaling point {kind} {args} failed (exit {out.returncode}): {out.stderr[-2000:]}")
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("@@")][-1]
    return json.loads(line[2:])


def _point(kind: str, a: dict) -> dict:
    """The measurement itself (runs in the child)."""
    import resource
    import time

    if kind == "targets":
        from solvers.patterns import ladder_plan
        from trajopt_sat.streaming import evaluate_stream

        from trajopt_sat.scenario import builtin_scenario

        sc = builtin_scenario("ch3")
        plan = ladder_plan(sc, use_prior=True)
        evaluate_stream(plan, sc, 100, seed=a["seed"])  # load the compiled kernels before the clock starts
        t0 = time.perf_counter()
        e = evaluate_stream(plan, sc, a["n"], runs=10, seed=a["seed"], memory=a["memory"])
        wall = time.perf_counter() - t0
        res = {"n": a["n"], "seconds": wall, "G1": e.G1, "G2": e.G2, "cdp": e.cdp,
               "detections": e.detections, "observations": e.observations}
    else:
        from trajopt_sat.evaluation import G1_OBJECTIVE
        from trajopt_sat.paths import check_plan
        from trajopt_sat.planning import PlanningProblem, get_planner

        sc = fleet_scenario(a["vehicles"], a["hours"], samples_per_hour=120.0)
        problem = PlanningProblem.sample(sc, n_targets=500, objective=G1_OBJECTIVE, seed=a["seed"])
        planner = get_planner(a["planner"], **BUDGETS[a["planner"]])
        starts = np.array([v.start for v in sc.vehicles], dtype=float)
        problem.score_positions(np.repeat(starts[None, :, None, :], sc.n_steps, axis=2))  # load the kernels first
        t0 = time.perf_counter()
        r = planner.plan(problem, rng=a["seed"])
        wall = time.perf_counter() - t0
        feas = check_plan(r.plan, sc.vehicles, sc.bounds)
        if not feas.ok:
            raise RuntimeError(f"{a['planner']} returned a plan that is not flyable: {feas.summary()}")
        res = {"planner": a["planner"], "vehicles": a["vehicles"], "hours": a["hours"], "seconds": wall,
               "status": r.status.value, "evaluations": r.stats.evaluations, "score": r.score,
               "steps": int(sc.n_steps)}
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return res


def point_task(kind: str, args: dict) -> dict:
    """An executor task: one point in its own process."""
    return _child(kind, args)


# ---------------------------------------------------------------------------
# the study


def slope(x, y) -> float:
    """Least-squares slope of log y on log x."""
    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    return float(np.polyfit(lx, ly, 1)[0])


def tasks_for(quick: bool, seed: int, only: str | None = None):
    from trajopt_sat.executor import Task

    tasks = []
    if only in (None, "targets"):
        for n in (QUICK_TARGETS if quick else TARGETS):
            tasks.append(Task(f"targets/{n:010d}", point_task,
                              {"kind": "targets", "args": {"n": n, "seed": seed, "memory": 2 ** 30}}))
    if only in (None, "vehicles"):
        for p in PLANNERS:
            for u in (QUICK_VEHICLES if quick else VEHICLES):
                tasks.append(Task(f"vehicles/{p}/{u:02d}", point_task,
                                  {"kind": "plan", "args": {"planner": p, "vehicles": u, "hours": 2.0 if not quick else 1.0,
                                                            "seed": seed}}))
    if only in (None, "hours"):
        for p in PLANNERS:
            for h in (QUICK_HOURS if quick else HOURS):
                tasks.append(Task(f"hours/{p}/{h:g}", point_task,
                                  {"kind": "plan", "args": {"planner": p, "vehicles": 2, "hours": h, "seed": seed}}))
    return tasks


def summarise(results: dict) -> dict:
    out: dict = {"targets": [], "vehicles": {}, "hours": {}, "slopes": {}}
    for key, r in sorted(results.items()):
        sweep = key.split("/")[0]
        if sweep == "targets":
            out["targets"].append(r)
        else:
            out[sweep].setdefault(r["planner"], []).append(r)
    if len(out["targets"]) >= 2:
        t = out["targets"]
        out["slopes"]["evaluation time vs targets"] = slope([r["n"] for r in t], [r["seconds"] for r in t])
        out["slopes"]["evaluation peak RSS vs targets"] = slope([r["n"] for r in t], [r["peak_rss_mb"] for r in t])
    for sweep, var in (("vehicles", "vehicles"), ("hours", "hours")):
        for p, rows in out[sweep].items():
            if len(rows) >= 2:
                rows.sort(key=lambda r: r[var])
                out["slopes"][f"{p} time vs {var}"] = slope([r[var] for r in rows], [r["seconds"] for r in rows])
    return out


def figure(summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    fig, axs = plt.subplots(1, 3, figsize=(16, 4.6))
    t = summary["targets"]
    if t:
        ax = axs[0]
        n = [r["n"] for r in t]
        ax.loglog(n, [r["seconds"] for r in t], "o-", label="wall time, s")
        ax.loglog(n, [r["peak_rss_mb"] / 1024 for r in t], "s--", label="peak RSS, GB")
        ax.set_xlabel("targets")
        ax.set_title("streamed evaluation (sampling included)")
        ax.legend()
    for ax, sweep, label in ((axs[1], "vehicles", "UAVs (2 h)"), (axs[2], "hours", "mission hours (2 UAVs)")):
        for p, rows in summary[sweep].items():
            ax.loglog([r[sweep] for r in rows], [r["seconds"] for r in rows], "o-", label=p)
        ax.set_xlabel(label)
        ax.set_ylabel("planning wall time, s")
        ax.set_title(f"planners at a fixed budget vs {sweep}")
        ax.legend(fontsize=8)
    for ax in axs:
        ax.grid(True, which="both", alpha=0.3)
    save_figure(fig, path, dpi=100, tight_bbox=True)


def main(argv=None) -> int:
    from trajopt_sat.executor import LocalExecutor, RunStore, run_tasks

    p = argparse.ArgumentParser(prog="python -m studies.scaling")
    p.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    p.add_argument("--out", type=output_folder, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", choices=("targets", "vehicles", "hours"), default=None)
    p.add_argument("--recompute", action="store_true", help="recompute results stored by other code")
    p.add_argument("--no-figures", action="store_true")
    args = p.parse_args(argv)
    out = args.out or (DEFAULT_OUT if not args.quick else Path("out/scaling_quick"))
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out)
    tasks = tasks_for(args.quick, args.seed, args.only)

    def progress(done, total, key, wall):
        print(f"[{done}/{total}] {key} {wall:.1f} s", flush=True)

    # one point at a time: each point's wall time is measured alone
    results = run_tasks(tasks, store, LocalExecutor(workers=1), progress=progress,
                        on_code_change="recompute" if args.recompute else "error")
    summary = summarise(results)  # this run's tasks only (an --out may hold other sweeps' records)
    atomic_write_text(out / "results.json", json.dumps(summary, indent=2))
    if not args.no_figures:
        figure(summary, out / "scaling.png")
    for k, v in summary["slopes"].items():
        print(f"slope of {k}: {v:.2f}")
    print(f"wrote {out / 'results.json'}" + ("" if args.no_figures else f", {out / 'scaling.png'}"))
    return 0
