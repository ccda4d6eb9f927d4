"""The main job's ``mpso-nlp`` plan on Chapter 3 against the informed ladder, on tuning targets.

Rows: (variant, seed). Every row plans as ``trajopt-sat run --seed S`` does
(Chapter 3 at 120 samples/h, the main job's options -- the polish scored at
the evaluator's 10 s looks with the waypoint move -- and the variant's
changes), upsamples the plan exactly to the scenario's 360 samples/h and
scores it and the informed ladder with :func:`trajopt_sat.evaluation.evaluate`
(100 runs) on 100,000 *tuning* targets: their own seed stream and ids, used
neither in planning nor by the main job's evaluation, so defaults can be
chosen on them without touching the figure the main job reports.

Variants (``VARIANTS``): options of ``mpso-nlp`` on top of the main job's,
plus ``n_targets`` (the size of each of the problem's three guide and three
score sets, 500 in the main job) and ``rate`` (the planning grid, samples/h).

Outputs in ``--out DIR``: ``runs/<key>.json`` as each finishes (resumable,
:class:`trajopt_sat.executor.RunStore`), ``results.json`` and ``table.txt``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder

#: the main job's polish before three rounds (``trajopt_sat.cli.MAIN_JOB_POLISH``): one round of two runs and the
#: loop finish; the rows measured then carry it
ONE_ROUND = {"polish_rounds": 1, "polish_finish": 300, "polish_finish_moves": ["loop"]}
#: the main job's polish before two runs: the rows measured then carry it
SINGLE = {**ONE_ROUND, "polish_runs": 1, "polish_finish": 0, "polish_moves": ["shift", "swing", "turn", "waypoint"]}
#: the main job's polish budget before 2,000 candidates on 20,000 targets: the rows measured then carry it
BEFORE = {**SINGLE, "polish_targets": 10_000, "polish_evaluations": 1000}
_ALL_MOVES = ["shift", "swing", "turn", "waypoint", "loop"]
_CENTRAL = ["ladder", ["ladder", {"quantile": 0.1, "sweeps": 2.5}], ["ladder", {"quantile": 0.1}],
            ["ladder", {"quantile": 0.15}], "trail"]

VARIANTS: dict[str, dict] = {
    # the main job as ``trajopt-sat run`` plans now: the planner's defaults and a budget it divides itself
    # (``trajopt_sat.cli.MAIN_JOB_EVALUATIONS`` evaluator calls); ``budget_evaluations`` / ``budget_seconds``
    # give another budget
    "anytime": {"budget": "main job"},
    "anytime-6000": {"budget_evaluations": 6000},
    "anytime-12000": {"budget_evaluations": 12000},
    "anytime-150s": {"budget_seconds": 150.0},
    # the main job before it had a budget: three polish rounds of two runs of 2,000 candidates on 20,000 targets
    "defaults": {},
    "polish-2runs": {**ONE_ROUND, "polish_finish": 0},
    "g1info": {**ONE_ROUND, "objective": "g1info"},
    "finish-2000-all": {**ONE_ROUND, "polish_finish": 2000, "polish_finish_moves": _ALL_MOVES},
    "finish-4000-all": {**ONE_ROUND, "polish_finish": 4000, "polish_finish_moves": _ALL_MOVES},
    "rounds-2": {**ONE_ROUND, "polish_rounds": 2},
    "one-round": dict(ONE_ROUND),
    "rounds-3": {**ONE_ROUND, "polish_rounds": 3},
    "also-g1info": {**ONE_ROUND, "extra_objectives": ["g1info"]},
    # runs 0-3: (g1, bump moves), (g1info, bump moves), (g1, with the loop move), (g1info, with the loop move)
    "also-g1info-4runs": {**ONE_ROUND, "extra_objectives": ["g1info"], "polish_runs": 4,
                          "polish_moves": [["shift", "swing", "turn", "waypoint"]] * 2
                          + [["shift", "swing", "turn", "waypoint", "loop"]] * 2},
    "no-polish": {**SINGLE, "polish_evaluations": 0},
    "g1info-no-polish": {**SINGLE, "objective": "g1info", "polish_evaluations": 0},
    "smooth-1e-3-no-polish": {**SINGLE, "smoothing": 1e-3, "polish_evaluations": 0},
    "smooth-1e-2-no-polish": {**SINGLE, "smoothing": 1e-2, "polish_evaluations": 0},
    "smooth-1e-1-no-polish": {**SINGLE, "smoothing": 1e-1, "polish_evaluations": 0},
    "polish-4runs": {**ONE_ROUND, "polish_runs": 4, "polish_finish": 0},
    "polish-loop-1run": {**ONE_ROUND, "polish_runs": 1, "polish_finish": 0,
                         "polish_moves": ["shift", "swing", "turn", "waypoint", "loop"]},
    # measured with one polish run (SINGLE)
    "polish-1run": dict(SINGLE),
    "confirm-20k-now": {**SINGLE, "confirm_targets": 20_000},
    "polish-10k-1000": dict(BEFORE),
    "polish-40k-1000": {**SINGLE, "polish_targets": 40_000, "polish_evaluations": 1000},
    "polish-20k-4000": {**SINGLE, "polish_targets": 20_000, "polish_evaluations": 4000},
    "polish-40k-3000": {**SINGLE, "polish_targets": 40_000, "polish_evaluations": 3000},
    # measured with the polish of the time (BEFORE)
    "nlp-200": {**BEFORE, "max_iter": 200},
    "confirm-20k": {**BEFORE, "confirm_targets": 20_000},
    "swarm-256": {**BEFORE, "particles": 256},
    "swarm-5it": {**BEFORE, "iterations": 5},
    "sets-1000": {**BEFORE, "n_targets": 1000, "max_guide_targets": 3000},
    "plan-360": {**BEFORE, "rate": 360},
    "central-ladders": {**BEFORE, "patterns": _CENTRAL},
    "central-ladders-full": {**BEFORE, "screen_iter": 0, "patterns": _CENTRAL},
}
N_TUNING = 100_000
RUNS = 100


def _key(label: str, seed: int) -> str:
    return f"ch3__{label}__s{seed}"


def _budget(extra: dict, quick: bool):
    """The row's :class:`~trajopt_sat.planning.Budget` (popped from the variant's ``extra``), or None."""
    from trajopt_sat.cli import MAIN_JOB_EVALUATIONS
    from trajopt_sat.planning import Budget

    main_job = extra.pop("budget", None) == "main job"
    ev = extra.pop("budget_evaluations", MAIN_JOB_EVALUATIONS if main_job else None)
    sec = extra.pop("budget_seconds", None)
    if ev is None and sec is None:
        return None
    if quick:
        return Budget(evaluations=600)
    return Budget(evaluations=ev, seconds=sec)


def _patterns(p):
    return None if p is None else tuple(e if isinstance(e, str) else (e[0], dict(e[1])) for e in p)


def run_row(label: str, seed: int, *, quick: bool = False) -> dict:
    """One row: plan with the main job's options and the variant's, score it and the ladder on tuning targets."""
    from trajopt_sat.cli import _main_job_options, _pattern_plan, _plan_with, _scenario
    from trajopt_sat.evaluation import evaluate

    extra = dict(VARIANTS[label])
    n_targets = int(extra.pop("n_targets", 100 if quick else 500))
    rate = float(extra.pop("rate", 120))
    if "patterns" in extra:
        extra["patterns"] = _patterns(extra["patterns"])
    sc = _scenario("ch3")
    budget = _budget(extra, quick)
    opts = {} if budget is not None else _main_job_options("mpso-nlp", sc, rate=rate)
    opts.update(extra)
    if quick:  # tiny budgets, whatever the variant's
        opts.update(particles=4, iterations=1, max_iter=5, polish_evaluations=16, confirm_targets=500,
                    polish_targets=500, polish_select_targets=2000)
        if budget is None:
            opts["polish_finish"] = min(opts.get("polish_finish", 0), 8)
    t0 = time.perf_counter()
    res, plan, full = _plan_with("mpso-nlp", "ch3", rate=rate, seed=seed, options=opts, quiet=True,
                                 n_targets=n_targets, budget=budget)
    wall = time.perf_counter() - t0
    n = 2_000 if quick else N_TUNING
    runs = 10 if quick else RUNS
    ts = full.sample_targets(n, np.random.default_rng([seed, 0x7E57]), id_offset=90_000_000)
    e = evaluate(plan, full, ts, runs=runs, seed=seed + 1)
    lad = evaluate(_pattern_plan("ladder", full), full, ts, runs=runs, seed=seed + 1)
    d = e.per_run["G1"] / lad.per_run["G1"]
    return {"key": _key(label, seed), "variant": label, "seed": seed, "options": VARIANTS[label],
            "G1": e.G1, "ladder_G1": lad.G1, "ratio": e.G1 / lad.G1,
            "ratio_se": float(np.std(d, ddof=1) / np.sqrt(d.size)), "wall_time": wall,
            "refined_from": res.stats.extra.get("refined_from"), "status": res.status.value,
            "polish_picked": res.stats.extra.get("polish_picked"),
            "polish_select_scores": res.stats.extra.get("polish_select_scores"),
            "evaluations": res.stats.evaluations, "stage_times": res.stats.extra.get("stage_times"),
            **{k: res.stats.extra[k] for k in ("polish_round_scores", "polish_round_picked", "polish_finish_kept",
                                                "polish_finish_score", "polish_round_kept", "polish_round_times",
                                                "polish_stopped") if k in res.stats.extra}}


def _table(rows: list[dict]) -> str:
    out = [f"{'variant':22} {'seed':>4} {'G1':>11} {'ladder G1':>11} {'ratio':>7} {'+-':>6} {'wall s':>7}  refined from",
           "-" * 90]
    for r in rows:
        out.append(f"{r['variant']:22} {r['seed']:>4} {r['G1']:>11.4g} {r['ladder_G1']:>11.4g} {r['ratio']:>7.3f} "
                   f"{r['ratio_se']:>6.3f} {r['wall_time']:>7.1f}  {r['refined_from']}")
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.main_ratio", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny budgets and samples, one seed, two variants")
    ap.add_argument("--out", type=output_folder, default="results/main_ratio", help="output directory (resumable)")
    ap.add_argument("--seeds", type=int, default=2, help="planning seeds 0..N-1")
    ap.add_argument("--only", nargs="+", default=None, choices=sorted(VARIANTS), help="variants to run")
    ap.add_argument("--recompute", action="store_true",
                    help="recompute stored rows that other code computed (default: refuse to mix them)")
    a = ap.parse_args(argv)
    if a.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {a.seeds}")
    from trajopt_sat.executor import Task

    from studies.rows import run_rows

    seeds = range(1 if a.quick else a.seeds)
    labels = a.only or (["anytime", "defaults", "nlp-200"] if a.quick else list(VARIANTS))
    tasks = [Task(_key(label, seed), run_row, {"label": label, "seed": seed, "quick": a.quick})
             for label in labels for seed in seeds]
    return run_rows(tasks, Path(a.out),
                    line=lambda row: f"G1 x{row['ratio']:.3f} the informed ladder ({row['wall_time']:.1f} s)",
                    table=_table, recompute=a.recompute)
