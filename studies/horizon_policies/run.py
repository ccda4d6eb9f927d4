r"""Horizon policies compared over whole search-and-track missions.

Usage::

    python -m studies.horizon_policies [--quick] [--out DIR] [--seeds N] [--workers W]

The seed's Section 6.2 asks how the Poisson planning horizon (τ = ρ/λ,
Chapter 4) compares with other horizons "in maximizing G over an entire SAT
mission", with a few targets drawn from a Poisson distribution and the plan
updated when a target is detected. Each mission of ``missions/`` (the
Chapter 3 map with pop-up threats, and the park) is flown under every policy
of :data:`POLICIES` for ``N`` seeds (default 20). A seed fixes the true
targets (number and motion), the detection draws and the measurement noise,
so every policy meets the same truth and the comparison is paired.

Per mission and policy ``results.json`` holds the mean of G, G_s, detections,
observations, UAVs lost and replans with 95 % t-intervals over seeds, and the
paired difference of each policy from ``poisson`` (mean and 95 % interval of
the per-seed differences). Every (mission, policy, seed) run is stored under
``DIR/runs/`` as it finishes (:class:`trajopt_sat.executor.RunStore`) and
skipped on a re-run; runs go over processes
(:class:`trajopt_sat.executor.LocalExecutor`).

``--quick`` flies 20-minute missions (pop-ups later than that dropped), two
seeds and a tiny planner budget: a smoke test, not a result.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy import stats

from trajopt_sat.files import output_folder
from trajopt_sat.executor import Task, json_clean
from trajopt_sat.mission import load_mission, run_mission

from ..rows import run_cells

HERE = Path(__file__).resolve().parent
MISSIONS = ("ch3_popup", "park")
DEFAULT_OUT = Path("out/horizon_policies")
#: name -> changes of the missions' [horizon] table
POLICIES: dict[str, dict] = {
    "none": {"policy": "none"},
    "fixed-10min": {"policy": "fixed", "tau": 600.0},
    "fixed-30min": {"policy": "fixed", "tau": 1800.0},
    "fixed-60min": {"policy": "fixed", "tau": 3600.0},
    "greedy": {"policy": "greedy", "steps": 2},
    "poisson": {"policy": "poisson", "rho": 1.15},
}
METRICS = ("G", "G_s", "detections", "observations", "uavs_lost", "replans")
QUICK = {"mission": {"duration": 1200.0},
         "planner": {"options": {"particles": 8, "iterations": 2, "waypoint_every": 4}, "targets": 80}}


def run_one(mission: str, policy: str, seed: int, quick: bool) -> dict:
    """One mission under one policy and seed; returns its metrics (no wall times)."""
    spec = load_mission(HERE / "missions" / f"{mission}.toml", seed=seed)
    changes = {"horizon": dict(POLICIES[policy])}
    if quick:
        changes.update({k: v for k, v in QUICK.items()})
        changes["threats"] = tuple(t for t in spec.threats if t.appears_at < QUICK["mission"]["duration"])
    res = run_mission(spec.replace(**changes))
    m = res.metrics
    out = {k: m[k] for k in METRICS}
    out["true_targets"] = m["true_targets"]
    out["mean_window"] = float(np.mean(m["windows"])) if m["windows"] else 0.0
    out["evaluator_G"] = None if m["evaluator"] is None else m["evaluator"]["G"]
    return json_clean(out)


def interval(x) -> dict:
    """Mean and 95 % t-interval."""
    a = np.asarray(x, dtype=float)
    n = a.size
    mean = float(a.mean())
    if n < 2:
        return {"mean": mean, "lo": math.nan, "hi": math.nan, "n": n}
    half = float(stats.t.ppf(0.975, n - 1) * a.std(ddof=1) / math.sqrt(n))
    return {"mean": mean, "lo": mean - half, "hi": mean + half, "n": n}


def summarise(results: dict, seeds: list[int]) -> dict:
    out: dict = {}
    for mission in MISSIONS:
        rows = {}
        base = {k: np.array([results[f"{mission}/poisson/{s}"][k] for s in seeds], dtype=float) for k in METRICS}
        for policy in POLICIES:
            vals = {k: np.array([results[f"{mission}/{policy}/{s}"][k] for s in seeds], dtype=float) for k in METRICS}
            rows[policy] = {
                **{k: interval(v) for k, v in vals.items()},
                "minus_poisson": {k: interval(vals[k] - base[k]) for k in ("G", "G_s", "detections")},
                "mean_window_s": float(np.mean([results[f"{mission}/{policy}/{s}"]["mean_window"] for s in seeds])),
            }
        ranking = sorted(POLICIES, key=lambda p: -rows[p]["G"]["mean"])
        # rank = 1 + the number of policies with a strictly higher mean G (ties share a rank)
        rank = 1 + sum(rows[p]["G"]["mean"] > rows["poisson"]["G"]["mean"] for p in POLICIES)
        out[mission] = {"policies": rows, "rank_by_G": ranking, "poisson_rank": rank}
    return out


def table(summary: dict) -> str:
    lines = []
    for mission, s in summary.items():
        lines.append(f"{mission}  (G in 1e6; 95 % intervals; Δ = policy − poisson, paired by seed)")
        lines.append(f"  {'policy':<12} {'G':>26} {'ΔG':>26} {'detections':>20} {'lost':>6} {'replans':>8}")
        for p, r in s["policies"].items():
            g, d, dg = r["G"], r["detections"], r["minus_poisson"]["G"]
            lines.append(f"  {p:<12} {g['mean'] / 1e6:8.2f} [{g['lo'] / 1e6:7.2f}, {g['hi'] / 1e6:7.2f}]"
                         f" {dg['mean'] / 1e6:8.2f} [{dg['lo'] / 1e6:7.2f}, {dg['hi'] / 1e6:7.2f}]"
                         f" {d['mean']:6.2f} [{d['lo']:5.2f}, {d['hi']:5.2f}]"
                         f" {r['uavs_lost']['mean']:6.2f} {r['replans']['mean']:8.1f}")
        lines.append(f"  poisson ranks {s['poisson_rank']} of {len(s['policies'])} by mean G: {', '.join(s['rank_by_G'])}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.horizon_policies", description=__doc__.split("\n")[1])
    ap.add_argument("--quick", action="store_true", help="short missions, 2 seeds, tiny budget (smoke test)")
    ap.add_argument("--out", type=output_folder, default=None, help=f"output folder (default {DEFAULT_OUT}, or …_quick)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per policy (default 20; 2 with --quick)")
    ap.add_argument("--workers", type=int, default=None, help="processes (default: one per CPU)")
    ap.add_argument("--recompute", action="store_true", help="recompute stored results that other code computed (default: refuse to mix them)")
    args = ap.parse_args(argv)
    out = Path(args.out) if args.out else Path(str(DEFAULT_OUT) + ("_quick" if args.quick else ""))
    n_seeds = args.seeds if args.seeds is not None else (2 if args.quick else 20)
    if n_seeds < 2:
        ap.error("--seeds must be at least 2 (intervals need two)")
    seeds = list(range(1, n_seeds + 1))
    tasks = [Task(f"{m}/{p}/{s}", run_one, {"mission": m, "policy": p, "seed": s, "quick": bool(args.quick)})
             for m in MISSIONS for p in POLICIES for s in seeds]
    t0 = time.perf_counter()
    results = run_cells(tasks, out, workers=args.workers, recompute=args.recompute)
    if results is None:
        return 2
    summary = summarise(results, seeds)
    doc = {"missions": list(MISSIONS), "policies": POLICIES, "seeds": seeds, "quick": bool(args.quick),
           "summary": summary, "runs": results}
    (out / "results.json").write_text(json.dumps(json_clean(doc), indent=1))
    text = table(summary)
    (out / "table.txt").write_text(text + "\n")
    print(text)
    print(f"wrote {out / 'results.json'} ({len(tasks)} runs, {time.perf_counter() - t0:.0f} s)")
    return 0
