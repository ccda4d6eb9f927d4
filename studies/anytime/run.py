"""Anytime planning: the evaluator's score against wall time for the toolkit's planners and the peers.

Every planner (``mpso``, ``mpso-nlp`` and the peer baselines of
:mod:`solvers.peers`) is given ``Budget(seconds=T)`` for each budget T and
otherwise its default options, on the lost-hiker park (CDP) and the
Chapter 3 scenario (G1, reported as a ratio to the informed ladder's G1 on
the same evaluation targets), for several planning seeds. The protocol is the
solver comparison's (:mod:`studies.solver_comparison.run`, whose code is
reused): plans on the 120 samples/h grid with three guide and three score
sets of 500 targets, upsampled exactly x3 to 360 samples/h and scored by
the evaluator on 20,000 evaluation targets of each seed, never used in
planning. The wall time each planner actually took is recorded per row.

Outputs in ``--out DIR``: ``runs/`` (one record per row, resumable through
:mod:`trajopt_sat.executor`; a rerun skips finished rows), ``plans/`` (every
plan), ``results.json`` and ``results.csv`` (all rows), ``table.txt`` (mean
and standard error over seeds per scenario x budget x planner, the paired
difference against ``mpso-nlp`` on the same evaluation targets and its
standard error, the mean wall time) and ``score_vs_time.png`` (mean score
against mean wall time with standard-error bands).
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from studies.solver_comparison.run import Config as ComparisonConfig
from studies.solver_comparison.run import evaluation_targets, objective_of, planning_problem
from trajopt_sat.evaluation import evaluate
from trajopt_sat.files import output_folder
from trajopt_sat.paths import resample_plan
from trajopt_sat.planfile import save_plan
from trajopt_sat.planning import Budget, available_planners, get_planner
from trajopt_sat.scenario import get_scenario

#: the planner every other is paired against
REFERENCE = "mpso-nlp"
PLANNERS = ("mpso", "mpso-nlp", "cma-es", "ngopt", "pyswarms", "de")
_print = functools.partial(print, flush=True)


@dataclass(frozen=True)
class Config:
    """Study settings: budgets (s), planning seeds, planners, scenarios, and the solver comparison's sizes."""

    budgets: tuple[float, ...] = (10.0, 30.0, 100.0, 300.0, 1000.0)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    planners: tuple[str, ...] = PLANNERS
    scenarios: tuple[str, ...] = ("park", "ch3")
    n_targets: int = 500
    n_eval: int = 20_000
    plan_rate: float = 120.0
    eval_rate: float = 360.0

    def __post_init__(self) -> None:
        for b in self.budgets:
            if not (isinstance(b, (int, float)) and math.isfinite(b) and b > 0):
                raise ValueError(f"budgets: each must be a positive number of seconds, got {b!r}")
        for name in ("budgets", "seeds", "planners", "scenarios"):
            if not getattr(self, name):
                raise ValueError(f"{name}: give at least one")


def quick_config() -> Config:
    """Tiny: two budgets of a few seconds, one seed, small target sets."""
    return Config(budgets=(2.0, 4.0), seeds=(0,), n_targets=100, n_eval=2000)


def _label(seconds: float) -> str:
    return f"{seconds:g}s"


def _key(scenario: str, planner: str, seconds: float | None, seed: int) -> str:
    return f"{scenario}__{planner}__{'ref' if seconds is None else _label(seconds)}__s{seed}"


def row_task(scenario: str, planner: str, seconds: float | None, seed: int, n_targets: int, n_eval: int,
             plan_rate: float, eval_rate: float, out_dir: str) -> dict:
    """Plan ``scenario`` with ``planner`` in ``Budget(seconds=...)`` (None: the informed ladder, the ratio's
    reference), save the plan, score it on the evaluation targets; return the row."""
    cfg = ComparisonConfig(scenarios=(scenario,), seeds=(seed,), n_targets=n_targets, n_eval=n_eval,
                           plan_rate=plan_rate, eval_rate=eval_rate)
    sc = get_scenario(scenario).with_rate(plan_rate)
    sc_eval = get_scenario(scenario).with_rate(eval_rate)
    pr = planning_problem(sc, cfg, seed)
    budget = None if seconds is None else Budget(seconds=float(seconds))
    t0 = time.perf_counter()
    res = get_planner("ladder" if seconds is None else planner).plan(pr, rng=seed, budget=budget)
    wall = time.perf_counter() - t0
    factor = int(round(eval_rate / plan_rate))
    plan_eval = resample_plan(res.plan, sc.vehicles, factor) if factor > 1 else res.plan
    key = _key(scenario, planner, seconds, seed)
    (Path(out_dir) / "plans").mkdir(parents=True, exist_ok=True)
    save_plan(res.plan, Path(out_dir) / "plans" / f"{key}.json", sc.length_unit)
    obj = objective_of(scenario)
    ev = evaluate(plan_eval, sc_eval, evaluation_targets(sc_eval, cfg, seed), objective=obj, seed=seed, runs=10)
    return {"key": key, "scenario": scenario, "planner": planner, "budget": seconds, "seed": seed,
            "metric": obj.metric if obj.metric == "CDP" else "G1", "score": float(ev.score), "cdp": float(ev.cdp),
            "G1": float(ev.G1), "planner_score": float(res.score), "wall_time": wall, "status": res.status.value,
            "iterations": int(res.stats.iterations), "evaluations": int(res.stats.evaluations),
            "extra": {k: v for k, v in res.stats.extra.items() if isinstance(v, (int, float, str, bool))}}


def tasks_of(cfg: Config, out: Path) -> list:
    """The rows as executor tasks: the references first, then budget by budget (short ones first)."""
    from trajopt_sat.executor import Task

    common = dict(n_targets=cfg.n_targets, n_eval=cfg.n_eval, plan_rate=cfg.plan_rate, eval_rate=cfg.eval_rate,
                  out_dir=str(out))
    tasks = []
    for name in cfg.scenarios:
        if objective_of(name).metric != "CDP":
            tasks += [Task(key=_key(name, "ladder", None, s), fn=row_task, kwargs=dict(
                scenario=name, planner="ladder", seconds=None, seed=int(s), **common)) for s in cfg.seeds]
    for b in sorted(cfg.budgets):
        for name in cfg.scenarios:
            for p in cfg.planners:
                tasks += [Task(key=_key(name, p, b, s), fn=row_task, kwargs=dict(
                    scenario=name, planner=p, seconds=float(b), seed=int(s), **common)) for s in cfg.seeds]
    return tasks


def value_of(row: dict, refs: dict) -> float:
    """A row's reported value: CDP in % on the park, G1 over the informed ladder's G1 elsewhere."""
    if row["metric"] == "CDP":
        return 100.0 * row["score"]
    return row["score"] / refs[(row["scenario"], row["seed"])]


def summary(rows: list[dict]) -> list[dict]:
    """Per scenario x budget x planner: mean and s.e. over seeds, the paired difference to mpso-nlp and its s.e."""
    refs = {(r["scenario"], r["seed"]): r["score"] for r in rows if r["budget"] is None}
    cells: dict[tuple, dict[int, dict]] = {}
    for r in rows:
        if r["budget"] is not None:
            cells.setdefault((r["scenario"], r["budget"], r["planner"]), {})[r["seed"]] = r
    out = []
    for (scen, b, p), by_seed in sorted(cells.items()):
        v = {s: value_of(r, refs) for s, r in by_seed.items()}
        ref = {s: value_of(r, refs) for s, r in cells.get((scen, b, REFERENCE), {}).items()}
        d = np.array([v[s] - ref[s] for s in sorted(v) if s in ref])
        x = np.array(list(v.values()))
        out.append({"scenario": scen, "budget": b, "planner": p, "n": len(x), "mean": float(x.mean()),
                    "se": _se(x), "diff": float(d.mean()) if d.size else math.nan, "diff_se": _se(d),
                    "paired_n": int(d.size), "wall_mean": float(np.mean([r["wall_time"] for r in by_seed.values()])),
                    "wall_max": float(np.max([r["wall_time"] for r in by_seed.values()])),
                    "status": ",".join(sorted({r["status"] for r in by_seed.values()}))})
    return out


def _se(x: np.ndarray) -> float:
    return float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan


def table(cells: list[dict]) -> str:
    """The summary as text: park in CDP %, Chapter 3 in G1 / the informed ladder's G1."""
    head = (f"{'scenario':8} {'budget':>7} {'planner':9} {'n':>2} {'mean':>8} {'s.e.':>7} "
            f"{'- ' + REFERENCE:>10} {'s.e.':>7} {'wall s':>7} {'max s':>7}  status")
    lines = [head, "-" * len(head)]
    for c in cells:
        f = ".2f" if c["scenario"] == "park" else ".4f"
        lines.append(f"{c['scenario']:8} {c['budget']:>7g} {c['planner']:9} {c['n']:>2} {c['mean']:>8{f}} "
                     f"{c['se']:>7{f}} {c['diff']:>+10{f}} {c['diff_se']:>7{f}} {c['wall_mean']:>7.1f} "
                     f"{c['wall_max']:>7.1f}  {c['status']}")
    return "\n".join(lines)


def markdown(cells: list[dict]) -> str:
    """The summary as a Markdown table (mean ± s.e.; paired difference to mpso-nlp ± s.e.; wall time)."""
    lines = ["| scenario | budget s | planner | mean ± s.e. | − `mpso-nlp` ± s.e. | wall s (mean / max) |",
             "| --- | ---: | --- | ---: | ---: | ---: |"]
    for c in cells:
        f = ".2f" if c["scenario"] == "park" else ".3f"
        diff = "—" if c["planner"] == REFERENCE else f"{c['diff']:+{f}} ± {c['diff_se']:{f}}"
        lines.append(f"| {c['scenario']} | {c['budget']:g} | `{c['planner']}` | {c['mean']:{f}} ± {c['se']:{f}} | "
                     f"{diff} | {c['wall_mean']:.1f} / {c['wall_max']:.1f} |")
    return "\n".join(lines)


def plot(cells: list[dict], path: Path) -> None:
    """score_vs_time.png: per scenario, each planner's mean against its mean wall time, ± s.e. bands."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    scens = sorted({c["scenario"] for c in cells})
    fig, axes = plt.subplots(1, len(scens), figsize=(6 * len(scens), 4.5), squeeze=False)
    for ax, scen in zip(axes[0], scens):
        for p in sorted({c["planner"] for c in cells if c["scenario"] == scen}):
            cs = sorted((c for c in cells if c["scenario"] == scen and c["planner"] == p), key=lambda c: c["budget"])
            t = np.array([c["wall_mean"] for c in cs])
            m = np.array([c["mean"] for c in cs])
            se = np.nan_to_num(np.array([c["se"] for c in cs]))
            (line,) = ax.plot(t, m, marker="o", label=p)
            ax.fill_between(t, m - se, m + se, color=line.get_color(), alpha=0.2)
        ax.set_xscale("log")
        ax.set_xlabel("wall time used, s")
        ax.set_ylabel("CDP, % (evaluation targets)" if scen == "park" else "G1 / informed ladder's G1")
        ax.set_title(f"{scen}: score against wall time (mean ± s.e. over seeds)")
        ax.legend(fontsize=8)
    save_figure(fig, path, dpi=110)


def write_outputs(rows: list[dict], out: Path, log=_print) -> list[dict]:
    """results.json, results.csv, table.txt, table.md and the figure from the rows; returns the summary."""
    cells = summary(rows)
    (out / "results.json").write_text(json.dumps({"rows": rows, "summary": cells}, indent=1))
    cols = ["key", "scenario", "planner", "budget", "seed", "metric", "score", "cdp", "G1", "planner_score",
            "wall_time", "status", "iterations", "evaluations"]
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    t = table(cells)
    (out / "table.txt").write_text(t + "\n")
    (out / "table.md").write_text(markdown(cells) + "\n")
    log(t)
    if cells:
        plot(cells, out / "score_vs_time.png")
    return cells


def run(cfg: Config, out: Path, *, executor=None, log=_print, on_code_change: str = "error") -> list[dict]:
    """Run every missing row (resumable), then write the outputs; returns the rows."""
    from trajopt_sat.executor import LocalExecutor, RunStore, run_tasks

    missing = sorted(set(cfg.planners) - set(available_planners()))
    if missing:
        raise ValueError(f"planners: {missing} not registered (available: {available_planners()}); the peers "
                         "need the optional extra: pip install 'trajopt_sat[peers]'")
    for name in cfg.scenarios:
        get_scenario(name)  # an unknown scenario fails here, naming it
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out)

    def progress(done: int, total: int, key: str, wall: float) -> None:
        r = store.get(key)
        log(f"[{done}/{total}] {key}: score {r['score']:.5g} wall {r['wall_time']:.1f} s {r['status']}")

    ex = executor if executor is not None else LocalExecutor(1)
    try:
        results = run_tasks(tasks_of(cfg, out), store, ex, progress=progress, on_code_change=on_code_change)
    finally:
        if executor is None:
            ex.close()
    rows = [results[k] for k in sorted(results)]
    write_outputs(rows, out, log)
    return rows


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated seconds, got {text!r}") from None


def _ints(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.anytime", description=__doc__.splitlines()[0])
    ap.add_argument("--budgets", type=_floats, default=None, help="seconds, comma-separated (default 10,30,100,300,1000)")
    ap.add_argument("--seeds", type=_ints, default=None, help="planning seeds, comma-separated (default 0,1,2,3,4)")
    ap.add_argument("--planners", type=_names, default=None, help=f"comma-separated (default {','.join(PLANNERS)})")
    ap.add_argument("--scenarios", type=_names, default=None, help="comma-separated (default park,ch3)")
    ap.add_argument("--quick", action="store_true", help="tiny: budgets 2,4 s, seed 0, small target sets")
    ap.add_argument("--out", type=output_folder, default="results/anytime", help="output folder (resumable)")
    ap.add_argument("--workers", type=int, default=1, help="rows planned at once (default 1: wall budgets are "
                    "measured on a machine the rows do not share with each other)")
    ap.add_argument("--recompute", action="store_true", help="recompute rows that other code computed")
    a = ap.parse_args(argv)
    base = quick_config() if a.quick else Config()
    given = {k: v for k, v in (("budgets", a.budgets), ("seeds", a.seeds), ("planners", a.planners),
                               ("scenarios", a.scenarios)) if v is not None}
    from trajopt_sat.executor import LocalExecutor, StaleResultsError

    try:
        cfg = Config(**{**base.__dict__, **given})
        if a.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {a.workers}")
        with LocalExecutor(a.workers) as ex:
            run(cfg, Path(a.out), executor=ex, on_code_change="recompute" if a.recompute else "error")
    except (ValueError, StaleResultsError) as exc:
        print(f"python -m studies.anytime: error: {exc}", file=sys.stderr)
        return 2
    return 0
