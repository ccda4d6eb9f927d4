"""The ``trajopt-sat`` command line.

Commands::

    trajopt-sat run [--scenario ch3] [--out DIR] [--planner NAME] [--quick] [--budget SECONDS]
    trajopt-sat evaluate PLAN_FILE [--scenario ch3] [--targets N] [--runs R] [--seed S] [--memory MIB]
                         [--workers W | --scheduler ADDRESS] [--store DIR] [--progress]
    trajopt-sat plan --planner NAME [--scenario ch3] --out PLAN_FILE [--iterations I] [--particles P]
                     [--seed S] [--option key=value ...] [--budget SECONDS]
    trajopt-sat planners [-v]
    trajopt-sat repair PLAN_FILE [--scenario ch3] --out PLAN_FILE [--max-move D]
    trajopt-sat mission run FILE --out DIR [--seed S]  |  trajopt-sat mission check FILE
    trajopt-sat scenario check FILE  |  trajopt-sat scenario show FILE
    trajopt-sat export PLAN_FILE|RUN_DIR --format geojson|qgc|wpl|kml|html --out FILE
                       [--scenario NAME | --map FILE | --mission FILE] [--tolerance M] [--acceptance M]
                       [--loiter turns|time|none]
                       [--crs EPSG:xxxx --origin X Y] [--altitude M]
    trajopt-sat fly PLAN_FILE | MISSION_FILE ... --plan PLAN_FILE [--scenario ch3] --out DIR
                    [--crs EPSG:xxxx --origin X Y] [--wind SPEED FROM_DEG] [--ground-speed] [--aircraft NAME]

Every ``--scenario`` takes a scenario name or a scenario file (``.toml``).
Bad input (a bad file, an unknown planner or option, a value out of range)
prints one line ``trajopt-sat: error: ...`` and exits with code 2. ``mission
run`` exits with code 3 when the run finished with errors (a planner raised
in a window; see ``trajopt-sat mission run --help``).
Planners are found by name through the registry of
:mod:`trajopt_sat.planning` (the ``trajopt_sat.planners`` entry points),
loaded only when a command needs them.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from pathlib import Path

import numpy as np



class CliError(Exception):
    pass


def _int_arg(lo: int, hi: int | None = None):
    """An argparse type: an integer in [lo, hi] (argparse names the option in its message)."""
    span = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"

    def conv(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {text!r}") from None
        if v < lo or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"must be an integer {span}, got {v}")
        return v

    return conv


def _positive_arg(what: str):
    """An argparse type: a positive, finite number; ``what`` names it in the error ("number of seconds")."""

    def conv(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a positive {what}, got {text!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"must be a positive {what}, got {text!r}")
        return v

    return conv


_mib_arg = _positive_arg("number of MiB")
#: a planning budget in seconds
_seconds_arg = _positive_arg("number of seconds")
#: a distance in the scenario's length unit
_distance_arg = _positive_arg("distance")


def _rate_arg(text: str) -> float:
    """Samples per hour: a number in (0, 3600] (at most one sample a second)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of samples per hour in (0, 3600], got {text!r}") from None
    if not (0 < v <= 3600):
        raise argparse.ArgumentTypeError(f"must be a number of samples per hour in (0, 3600], got {text}")
    return v


def _progress(label: str, total: int | None):
    """A plain-text progress bar on stderr (a callable ``cb(i, best)``).

    With ``total`` None (a planner without an iteration count) it shows the
    number of steps reported so far instead of a bar.
    """
    start = time.perf_counter()
    tty = sys.stderr.isatty()

    def cb(i: int, best: float) -> None:
        el = time.perf_counter() - start
        if total and i > total:  # steps after the iterations (e.g. a final refinement)
            msg = f"{label} [{'#' * 30}] {total}/{total} +{i - total} best={best:.5g} {el:.1f}s"
            last = False
            due = True
        elif total:
            frac = min(1.0, i / total)
            msg = f"{label} [{'#' * int(30 * frac):<30}] {i}/{total} best={best:.5g} {el:.1f}s"
            last = i >= total
            due = last or i % max(1, total // 10) == 0
        else:
            msg = f"{label} step {i} best={best:.5g} {el:.1f}s"
            last = False
            due = i % 10 == 0
        if tty:
            sys.stderr.write("\r" + msg + ("\n" if last or (total and i > total) else ""))
        elif due:
            sys.stderr.write(msg + "\n")
        sys.stderr.flush()

    return cb


def _options(pairs) -> dict:
    from .planning import option_value

    out = {}
    for p in pairs or ():
        if "=" not in p:
            raise CliError(f"--option expects key=value, got {p!r}")
        k, v = p.split("=", 1)
        out[k.strip()] = option_value(v.strip())
    return out


def _scenario(name: str, rate: float | None = None):
    """A scenario by name or scenario file (``.toml``), :func:`trajopt_sat.scenario.get_scenario`."""
    from .scenario import get_scenario

    kw = {} if rate is None else {"samples_per_hour": rate}
    return get_scenario(name, **kw)


def _plan_on_scenario(plan, scenario):
    """``(plan, scenario)`` ready to score: the plan on the scenario's look grid, checked against its team.

    The scenario's samples are its sensor's looks (``scenario.dt``). A plan
    sampled every ``m`` look periods is upsampled exactly along its arcs; one
    sampled ``m`` times per look period is scored at every ``m``-th sample
    (its own positions at the look times); any other step is refused -- a
    plan is never scored sample by sample at a rate the sensor does not
    look at. The plan must start at the scenario's start states at time 0;
    the scenario is cut to the plan's duration.
    """
    from dataclasses import replace as _replace

    from . import units
    from .paths import Path as _Path
    from .paths import Plan as _Plan
    from .paths import check_plan, resample_plan

    team = scenario.vehicles
    if len(plan.paths) != len(team):
        raise CliError(f"plan has {len(plan.paths)} UAVs, scenario {scenario.name!r} has {len(team)}")
    if abs(float(plan.times[0])) > 1e-6:
        raise CliError(f"plan starts at t = {float(plan.times[0]):g} s; the scenario's clock starts at 0 s "
                       "(shift the plan's times to start at 0)")
    f = units.length_factor(scenario.length_unit)
    for name, p, v in zip(plan.names, plan.paths, team):
        d = float(np.hypot(*(p.positions[0] - np.asarray(v.start))))
        if d > 1.0:
            raise CliError(f"plan's {name} starts {d / f:.3g} {scenario.length_unit} from vehicle {v.name!r}'s "
                           f"start in scenario {scenario.name!r}; plan on this scenario, or pick the scenario the "
                           "plan was made for (--scenario)")
    vs = tuple(_replace(v, heading=float(p.headings[0])) for p, v in zip(plan.paths, team))
    feas = check_plan(plan, vs, scenario.bounds)
    if not feas.ok:
        raise CliError(f"plan is not flyable for scenario {scenario.name!r}'s team: {feas.summary(2)}")
    look, step = scenario.dt, plan.dt
    up, down = step / look, look / step
    if abs(up - round(up)) < 1e-9 and round(up) >= 1:
        m = int(round(up))
        if m > 1:
            plan = resample_plan(plan, vs, m)
    elif abs(down - round(down)) < 1e-9:
        m = int(round(down))
        n = len(plan.times) - 1
        if n % m:
            raise CliError(f"plan has {n} steps of {step:g} s; scored at the sensor's looks every {look:g} s it "
                           f"needs a whole number of looks (a multiple of {m} steps)")
        plan = _Plan(tuple(_Path(p.times[::m], p.positions[::m], p.headings[::m]) for p in plan.paths), plan.names)
    else:
        raise CliError(f"plan samples every {step:g} s and scenario {scenario.name!r} looks every {look:g} s: the "
                       "plan's step must be a whole multiple or a whole fraction of the look period")
    dur = plan.dt * (len(plan.times) - 1)
    return plan, scenario.replace(vehicles=vs, duration=dur)


def _chunk_progress(done: int, total: int) -> None:
    sys.stderr.write(f"evaluate: chunk {done}/{total}\n")


#: an evaluation estimated to take longer than this (s) prints the estimate and its progress (unless --quiet)
PROGRESS_AFTER_S = 5.0
#: targets of the measured sample the estimate extrapolates from (evaluations of fewer targets run unmeasured)
ESTIMATE_TARGETS = 4096


def _duration(seconds: float) -> str:
    """``42 s``, ``12 min``, ``2.1 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def _evaluate_estimate(plan, sc, args, memory: float) -> tuple[float, float] | None:
    """(estimated seconds, measured targets per second) of ``evaluate``'s work, or None when it is small.

    Measured, not assumed: after a tiny evaluation that compiles the kernels,
    :data:`ESTIMATE_TARGETS` targets (in as many runs as the same share of
    the work has) are timed here and the rate extrapolated to every target.
    """
    from .evaluation import G1_OBJECTIVE
    from .streaming import evaluate_stream

    total = args.targets * args.runs
    n = ESTIMATE_TARGETS
    if total <= 4 * n or args.scheduler:  # small work (or a cluster's, whose speed this process does not show)
        return None
    runs = min(n, max(1, round(args.runs * n / total)))
    kw = dict(seed=args.seed, objective=G1_OBJECTIVE, memory=memory, check=False)
    evaluate_stream(plan, sc, 64, runs=1, **kw)
    t0 = time.perf_counter()
    evaluate_stream(plan, sc, n, runs=runs, **kw)
    rate = n / max(time.perf_counter() - t0, 1e-9)
    return total / rate / max(1, args.workers or 1), rate


def _stream_progress(estimate: float | None):
    """A chunk-progress callback for ``evaluate``: done/total, elapsed and time left, on stderr.

    A line at most every 5 s (every 0.5 s redrawn in place on a terminal), and at the last chunk.
    """
    t0 = time.perf_counter()
    tty = sys.stderr.isatty()
    last = [-math.inf]

    def cb(done: int, total: int) -> None:
        now = time.perf_counter()
        if done < total and now - last[0] < (0.5 if tty else 5.0):
            return
        last[0] = now
        el = now - t0
        left = el / done * (total - done) if done else (estimate or math.nan)
        msg = f"evaluate: chunk {done}/{total} ({100 * done / total:.0f} %), {el:.0f} s, about {left:.0f} s left"
        sys.stderr.write(("\r" + msg + ("\n" if done >= total else "")) if tty else msg + "\n")
        sys.stderr.flush()

    return cb


def cmd_evaluate(args) -> int:
    from .evaluation import G1_OBJECTIVE, metrics_table
    from .executor import make_executor
    from .files import check_memory, check_output
    from .planfile import read_plan
    from .streaming import evaluate_stream

    if args.json:
        check_output(args.json, option="--json", inputs=[args.plan])
    if args.store:
        check_output(args.store, option="--store", folder=True, inputs=[args.plan])
    memory = args.memory * 2 ** 20
    workers = 1 if args.workers is None and not args.scheduler else args.workers
    if not args.scheduler:
        try:
            check_memory(memory * workers, f"--memory {args.memory:g} MiB for each of {workers} worker(s)")
        except ValueError as exc:
            raise CliError(f"{exc}; or give a smaller --memory or fewer --workers") from None
    base = _scenario(args.scenario)
    plan = read_plan(args.plan, start_headings=[v.heading for v in base.vehicles])
    plan, sc = _plan_on_scenario(plan, base)
    total = args.targets * args.runs
    progress = _chunk_progress if args.progress and not args.quiet else None
    if not args.quiet:
        est = _evaluate_estimate(plan, sc, args, memory)
        if est is not None and est[0] > PROGRESS_AFTER_S:
            print(f"evaluate: {total:,} targets ({args.runs:,} runs x {args.targets:,}): about {_duration(est[0])} "
                  f"at the {est[1]:,.0f} targets/s measured on {ESTIMATE_TARGETS:,} of them; --quiet silences this",
                  file=sys.stderr, flush=True)
            progress = _stream_progress(est[0])
    t0 = time.perf_counter()
    info: list = []
    from .executor import StaleResultsError, TaskError

    try:
        with make_executor(args.scheduler, workers) as ex:
            e = evaluate_stream(plan, sc, total, runs=args.runs, seed=args.seed, objective=G1_OBJECTIVE,
                                memory=memory, executor=ex, store=args.store, recompute=args.recompute,
                                check=False, info=info, progress=progress)
    except (ValueError, StaleResultsError) as exc:
        raise CliError(str(exc)) from None
    except TaskError as exc:
        raise CliError(f"{exc} (chunks finished before it are kept in --store, if given)") from None
    except OSError as exc:  # a scheduler that does not answer
        raise CliError(f"--scheduler {args.scheduler}: {exc}" if args.scheduler else str(exc)) from None
    print(metrics_table([(Path(args.plan).name, e)]))
    i = info[-1]
    print(f"({args.runs} runs x {args.targets} targets, seed {args.seed}: {i.blocks} blocks of {i.block} in "
          f"{i.chunks} chunks of up to {i.chunk_blocks} blocks, {i.stored} read from the store; "
          f"{time.perf_counter() - t0:.2f} s)")
    if args.json:
        from .files import atomic_write_text

        atomic_write_text(args.json, json.dumps(e.row(), indent=2))
    return 0


def _plan_with(planner_name: str, scenario_name: str, *, rate: float, seed: int, options: dict,
               n_targets: int = 500, quiet: bool = False, budget=None):
    """Plan ``scenario_name`` at ``rate`` samples/h with ``planner_name`` (``budget``: a
    :class:`~trajopt_sat.planning.Budget`, or None); returns the result, the plan on the scenario's grid and
    that scenario."""
    from .planning import PlanningProblem, get_planner

    from .evaluation import G1_OBJECTIVE
    from .paths import resample_plan

    full = _scenario(scenario_name)
    coarse = full.with_rate(rate) if rate else full
    obj = G1_OBJECTIVE
    if scenario_name == "park" or full.name == "park":
        from .evaluation import CDP_OBJECTIVE

        obj = CDP_OBJECTIVE
    problem = PlanningProblem.sample(coarse, n_targets=n_targets, objective=obj, seed=seed)
    planner = get_planner(planner_name, **options)
    total = options.get("iterations", getattr(planner.options, "iterations", None))
    cb = None if quiet else _progress(planner_name, total)
    res = planner.plan(problem, rng=seed, progress=cb, budget=budget)
    plan = res.plan
    ratio = coarse.dt / full.dt
    if abs(ratio - round(ratio)) < 1e-9 and round(ratio) > 1:
        plan = resample_plan(plan, full.vehicles, int(round(ratio)))
    return res, plan, full


def cmd_plan(args) -> int:
    opts = _options(args.option)
    if args.iterations is not None:
        opts["iterations"] = args.iterations
    if args.particles is not None:
        opts["particles"] = args.particles
    from .files import check_output
    from .planfile import save_plan

    out = check_output(args.out, option="--out")
    budget = None
    if args.budget is not None:
        from .planning import Budget

        budget = Budget(seconds=args.budget)
    res, plan, full = _plan_with(args.planner, args.scenario, rate=args.rate, seed=args.seed, options=opts,
                                 budget=budget)
    save_plan(plan, out)
    print(f"{args.planner}: status {res.status.value}, score {res.score:.6g} (evaluator, planning targets), "
          f"{res.stats.wall_time:.2f} s, {res.stats.evaluations} evaluations -> {out}")
    return 0


def cmd_planners(args) -> int:
    from .planning import available_planners, planner_class

    if not getattr(args, "verbose", False):
        for n in available_planners():
            print(n)
        return 0
    flags = ("uses_guide_sets", "takes_warm_start", "takes_initial_swarm", "anytime", "is_pattern")
    for n in available_planners():
        cls = planner_class(n)
        ab = cls.abilities()
        said = [k for k in flags if ab[k]]
        unit = f"; Budget.iterations counts: {cls.iterations_text()}" if ab["iteration_unit"] else ""
        print(f"{n:16s} {cls.__module__}.{cls.__qualname__}: {', '.join(said) or '-'}{unit}")
    return 0


def _pattern_plan(name: str, scenario):
    """The plan of a pattern planner (it needs no targets: the problem's one small score set only scores it)."""
    from .planning import PlanningProblem, get_planner

    planner = get_planner(name)
    if not planner.is_pattern:
        raise CliError(f"planner {name!r} is not a pattern planner")
    problem = PlanningProblem.sample(scenario, n_targets=10, n_guide=0, n_score=1)
    return planner.plan(problem).plan


#: the main job's polish budget: candidates scored per run, on a sample of this many fresh targets, runs per
#: round, rounds, and the candidates of the last run with the loop move alone
MAIN_JOB_POLISH = {"polish_evaluations": 2000, "polish_targets": 20_000, "polish_runs": 2, "polish_rounds": 3,
                   "polish_finish": 300}
#: the main job's polish moves, one selection per run: the bump and waypoint moves, then those and the loop move
MAIN_JOB_MOVES = (("shift", "swing", "turn", "waypoint"), ("shift", "swing", "turn", "waypoint", "loop"))


def _main_job_options(planner_name: str, scenario, *, rate: float) -> dict:
    """The main job's options for a planner that polishes (``polish_upsample`` among its options).

    It plans on a grid of ``rate`` samples per hour and is scored on the
    scenario's own, finer grid: the polish scores its candidates on that grid
    (``polish_upsample`` = looks per planning step) and also moves waypoints
    (``polish_moves`` with ``"waypoint"``). Chapter 3, seeds 0 and 1, on
    100,000 tuning targets (never the job's evaluation targets): the polish
    gained +1.8 % and +2.0 % G1 this way against +0.7 % and +1.4 % on the
    planning grid with the default moves. It scores 2,000 candidates on
    20,000 targets (``MAIN_JOB_POLISH``): +0.8 % and +1.0 % G1 against 1,000
    on 10,000; more of either gained nothing more. It runs twice, the second
    run also with the loop move (``MAIN_JOB_MOVES``), keeps the best of the
    two runs' plans and the refined one on 100,000 fresh selection targets,
    runs two more rounds of the two runs from the plan kept so far (each
    on polish samples of its own, its best kept if it wins on the selection
    sample: one polish sample stalls, fresh ones go on gaining), and ends
    with 300 candidates of the loop move alone, kept if they also win there
    (``studies.main_ratio``).
    """
    from dataclasses import fields

    from .planning import planner_class

    known = {f.name for f in fields(planner_class(planner_name).Options)}
    m = scenario.with_rate(rate).dt / scenario.dt
    if "polish_upsample" not in known or abs(m - round(m)) > 1e-9 or round(m) < 1:
        return {}
    import os

    runs = MAIN_JOB_POLISH["polish_runs"]
    # the runs in parallel where there are cores for them: the plan is the same either way
    return {"polish_upsample": int(round(m)), "polish_moves": MAIN_JOB_MOVES, **MAIN_JOB_POLISH,
            "polish_workers": max(1, min(runs, os.cpu_count() or 1))}


#: the main job's budget for a planner that divides one over its stages (``budget_split`` among its options):
#: evaluator calls, so the plan is the same to the bit on any machine
MAIN_JOB_EVALUATIONS = 9_000


def _main_job_plan(planner_name: str, scenario, *, quick: bool, seconds: float | None) -> tuple[dict, object]:
    """The main job's planner options and budget.

    A planner that divides a budget over its stages (``budget_split`` among
    its options, e.g. ``mpso-nlp``) gets its defaults and the budget alone:
    ``Budget(seconds=seconds)``, or ``MAIN_JOB_EVALUATIONS`` evaluator calls
    without ``seconds``. Any other gets ``seconds`` as its budget and
    :func:`_main_job_options`. ``quick``: small budgets, for a smoke test.
    """
    from dataclasses import fields

    from .planning import Budget, planner_class

    known = {f.name for f in fields(planner_class(planner_name).Options)}
    budget = None if seconds is None else Budget(seconds=seconds)
    if quick:  # small budgets, for the options this planner has
        return {k: v for k, v in {"iterations": 3, "particles": 32}.items() if k in known}, budget
    if "budget_split" in known:
        return {}, budget if budget is not None else Budget(evaluations=MAIN_JOB_EVALUATIONS)
    return _main_job_options(planner_name, scenario, rate=120), budget


def cmd_run(args) -> int:
    """The main job: plan the built-in scenario, compare with the ladders, print the table, draw the map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .evaluation import evaluate, metrics_table
    from .files import atomic_write_text, check_output
    from .planfile import save_plan
    from .planning import available_planners
    from .plotting import plot_world, save_figure

    out = check_output(args.out, option="--out", folder=True)
    out.mkdir(parents=True, exist_ok=True)
    sc = _scenario(args.scenario)
    plans = []
    if args.planner:
        if args.planner not in available_planners():
            raise CliError(f"unknown planner {args.planner!r}; available: {available_planners()}")
        opts, budget = _main_job_plan(args.planner, sc, quick=args.quick, seconds=args.budget)
        res, plan, _ = _plan_with(args.planner, args.scenario, rate=120, seed=args.seed, options=opts, budget=budget)
        if budget is not None:
            print(f"{args.planner}: status {res.status.value}, planned in {res.stats.wall_time:.1f} s "
                  f"({res.stats.evaluations} evaluations)")
        plans.append((args.planner, plan))
    plans.append(("ladder with prior", _pattern_plan("ladder", sc)))
    plans.append(("ladder without prior", _pattern_plan("ladder-noprior", sc)))
    runs, n = (10, 1000) if args.quick else (100, 1000)
    t0 = time.perf_counter()
    # evaluation targets: a different seed stream from anything used in planning
    ts = sc.sample_targets(runs * n, np.random.default_rng([args.seed, 1]))
    rows = []
    for name, plan in plans:
        rows.append((name, evaluate(plan, sc, ts, runs=runs, seed=args.seed + 1)))
        save_plan(plan, out / (name.replace(" ", "_") + ".json"))
    table = metrics_table(rows)
    print(f"scenario {sc.name}: {runs} runs x {n} targets, evaluated in {time.perf_counter() - t0:.1f} s")
    print(table)
    atomic_write_text(out / "table.txt", table + "\n")
    atomic_write_text(out / "results.json", json.dumps({name: e.row() for name, e in rows}, indent=2))
    fig, ax = plt.subplots(figsize=(7, 7))
    plot_world(sc.world, ax=ax, paths=[p.positions for _, plan in plans[:1] for p in plan.paths],
               threats=np.array([t.position for t in sc.threats]) if sc.threats else None)
    ax.set_title(f"{sc.name}: {plans[0][0]}")
    save_figure(fig, out / "map.png", dpi=110, tight_bbox=True)
    fig, axs = plt.subplots(1, len(plans), figsize=(6 * len(plans), 6))
    for ax, (name, plan) in zip(np.atleast_1d(axs), plans):
        plot_world(sc.world, ax=ax, paths=[p.positions for p in plan.paths])
        ax.set_title(name)
    save_figure(fig, out / "paths.png", dpi=90, tight_bbox=True)
    print(f"wrote {out / 'table.txt'}, {out / 'results.json'}, {out / 'map.png'}, {out / 'paths.png'}")
    return 0


MISSION_EXIT_CODES = """exit status:
  0  the mission ran and its outputs are written
  2  bad input (the mission file, --out, --seed): nothing is run
  3  the run finished with errors: a planner raised in a window (logged as planner_error in
     events.jsonl; the team flew its current plan, the ladder or a loiter instead) or the run
     stopped (events.jsonl holds the events so far and the error)"""


def _mission_error(exc: Exception) -> int:
    print(f"trajopt-sat: error: {exc}", file=sys.stderr)
    return 2


def _mission_check(file: str) -> int:
    """``trajopt-sat mission check FILE``: 0 when valid, 2 (and ``FILE:LINE: field: message``) otherwise."""
    from .mission import MissionFileError, load_mission

    try:
        spec = load_mission(file)
    except MissionFileError as exc:
        return _mission_error(exc)
    ms, tg = spec.mission, spec.targets
    n = f"{tg.count} targets" if tg.count is not None else f"Poisson(mean {tg.mean:g}) targets"
    ok = (f"{file}: ok: mission {ms.name!r}, scenario {spec.scenario.name}, {ms.duration / 60:g} min at dt = "
          f"{ms.dt:g} s, planner {spec.planner.name}, horizon {spec.horizon.policy}, {n}, {len(spec.threats)} "
          f"threats ({sum(t.appears_at > 0 for t in spec.threats)} pop-up), seed {ms.seed}")
    return _planning_time_check(file, spec, ok)


def _planning_time_check(file: str, spec, ok: str) -> int:
    """Print the expected planning time per replan; refuse (2) one above ``mission.max_planning`` without a budget."""
    from .mission.estimate import mission_planning_estimate

    est = mission_planning_estimate(spec)
    s, cap = est["seconds"], spec.mission.max_planning
    how = {"budget": "the planner's budget", "timed": "timed on the first window",
           "extrapolated": f"extrapolated from 1 and {est.get('probe_iterations')} of its {est['iterations']} iterations "
                           f"on the first window"}
    if est["source"] != "budget" and s > cap:
        print(f"trajopt-sat: error: {file}: planner: one replan with {spec.planner.name!r} "
              f"{spec.planner.options} is estimated at {s:,.0f} s ({how[est['source']]}), above mission.max_planning "
              f"= {cap:g} s: set [planner] budget = SECONDS, ask for fewer iterations, or raise max_planning",
              file=sys.stderr)
        return 2
    print(ok)
    print(f"{file}: planning per replan: about {s:.3g} s ({how[est['source']]}); latency {spec.mission.latency}")
    return 0


def _mission_run(file: str, out: str, seed: int | None = None) -> int:
    """``trajopt-sat mission run FILE --out DIR [--seed S]``: run, write the outputs, print a summary."""
    from .mission import MissionFileError, load_mission, run_mission
    from .mission.output import write_outputs

    from .files import check_output

    try:
        spec = load_mission(file, seed=seed)
    except MissionFileError as exc:
        return _mission_error(exc)
    check_output(out, option="--out", folder=True, inputs=[file])

    def progress(frac: float, msg: str) -> None:
        print(f"[{100 * frac:5.1f}%] {msg}", file=sys.stderr, flush=True)

    from .mission.loop import MissionLimitError

    try:
        result = run_mission(spec, progress=progress)
    except MissionLimitError as exc:
        return _mission_error(exc)
    except Exception as exc:  # noqa: BLE001 - the run stopped: write what there is, exit 3
        return _mission_stopped(exc, Path(out))
    paths = write_outputs(result, Path(out))
    m = result.metrics
    ev = m["evaluator"] or {}
    print(f"mission {spec.mission.name!r} ({spec.horizon.policy}, {spec.planner.name}, seed {spec.mission.seed}): "
          f"G = {m['G']:.6g}, "
          f"G_s = {m['G_s']:.6g}, {m['detections']} of {m['true_targets']} targets detected, "
          f"{m['observations']} observations, {m['uavs_lost']} UAVs lost, {m['replans']} replans")
    if ev:
        print(f"evaluator on the flown paths vs the true targets: G = {ev['G']:.6g}, G_s = {ev['G_s']:.6g}, "
              f"detections = {ev['detections']:.0f}")
    print(f"wrote {', '.join(str(p) for p in paths.values())}")
    print(f"simulated {spec.mission.duration / 60:g} min in {m['wall_time']:.1f} s "
          f"(planning {m['planning_time']:.1f} s): real-time factor {m['real_time_factor']:.0f}x")
    if m.get("errors"):
        first = next(e for e in result.log if e["type"] == "planner_error")
        print(f"trajopt-sat: the mission finished with {m['errors']} planner error(s), the first at t = "
              f"{first['t']:g} s: {first['error']}: {first['message']} (see events.jsonl)", file=sys.stderr)
        return 3
    return 0


def _mission_stopped(exc: Exception, out: Path) -> int:
    """A mission run that stopped on an error: ``events.jsonl`` (the log so far and the error) in ``out``, exit 3."""
    from .files import atomic_write_text

    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    log = list(getattr(exc, "mission_log", []))
    last = log[-1] if log else {"t": 0.0, "step": 0}
    log.append({"t": last.get("t", 0.0), "step": last.get("step", 0), "type": "error",
                "error": type(exc).__name__, "message": msg})
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "events.jsonl", "".join(json.dumps(e, sort_keys=True) + "\n" for e in log))
    print(f"trajopt-sat: error: the mission stopped: {type(exc).__name__}: {msg} (events so far in "
          f"{out / 'events.jsonl'})", file=sys.stderr)
    return 3


def cmd_mission(args) -> int:
    if args.mission_cmd == "check":
        return _mission_check(args.file)
    return _mission_run(args.file, args.out, seed=args.seed)


def _scenario_file_check(file: str) -> int:
    """``trajopt-sat scenario check FILE``: one line and 0 when the file is valid; the error and 2 otherwise."""
    from .scenario import Scenario

    sc = Scenario.from_toml(Path(file))
    w = sc.world
    print(f"{file}: OK: scenario {sc.name!r}, map {w.shape[1]} x {w.shape[0]} cells ({w.width:g} x {w.height:g} m, "
          f"CRS {w.crs or 'none'}), {len(sc.vehicles)} vehicles, {sc.sensor.kind} sensor, "
          f"{'stationary' if not sc.motion.speeds else 'moving'} targets, {sc.duration:g} s at dt = {sc.dt:g} s, "
          f"{len(sc.threats)} threats")
    return 0


def cmd_scenario(args) -> int:
    """``trajopt-sat scenario check|show FILE``."""
    if args.scenario_cmd == "check":
        return _scenario_file_check(args.file)
    from .scenario import Scenario
    from .scenario_file import describe

    print(describe(Scenario.from_toml(Path(args.file))))
    return 0


def _export_source(args):
    """``(world, scenario or None)`` of ``export``: from ``--mission``, ``--map`` or ``--scenario`` (default ch3)."""
    given = [o for o, v in (("--scenario", args.scenario), ("--map", args.map), ("--mission", args.mission))
             if v is not None]
    if len(given) > 1:
        raise CliError(f"give one of --scenario, --map and --mission, not {' and '.join(given)}")
    if args.mission is not None:
        from .mission import MissionFileError, load_mission
        from .mission.setup import mission_scenario

        try:
            sc = mission_scenario(load_mission(args.mission))
        except MissionFileError as exc:
            raise CliError(str(exc)) from None
        return sc.world, sc
    if args.map is not None:
        from .world import load_map

        return load_map(args.map), None  # the grid, CRS and origin are what an export needs
    from .scenario import get_scenario

    sc = get_scenario(args.scenario or "ch3")
    return sc.world, sc


def cmd_export(args) -> int:
    """Write a plan file (or a mission run's flown plan) as a ground-station mission, a GIS file or a web map.

    PLAN is a plan file or a mission run folder (``mission run --out DIR``:
    its ``flown_plan.json``; for ``html`` also its detections and tracks).
    """
    from dataclasses import replace

    from .export import export_plan, vehicles_from_plan
    from .files import check_output
    from .planfile import read_plan
    from .webmap import MapLayers, is_run_folder, read_run

    run = is_run_folder(args.plan)
    if Path(args.plan).is_dir() and not run:
        raise CliError(f"PLAN {args.plan!r} is a folder without flown_plan.json: give a plan file or a mission "
                       f"run folder (the --out of 'trajopt-sat mission run')")
    inputs = [args.plan, args.mission, args.map]
    if run:
        inputs += [Path(args.plan) / n for n in ("flown_plan.json", "events.jsonl", "tracks.json")]
    check_output(args.out, option="--out", inputs=inputs)
    if run:
        plan, layers = read_run(args.plan)
    else:
        plan, layers = read_plan(args.plan), MapLayers(title=Path(args.plan).stem)
    world, sc = _export_source(args)
    if sc is None:
        if args.altitude is None:
            raise CliError("--map needs --altitude (the vehicles' altitude, m above sea level); or give --scenario")
        vehicles = vehicles_from_plan(plan, args.altitude)
    else:
        if len(plan.paths) != len(sc.vehicles):
            raise CliError(f"plan has {len(plan.paths)} UAVs, scenario {sc.name!r} has {len(sc.vehicles)}")
        # the scenario's vehicles (speed, turn rate, altitude) from the plan's own start states
        vehicles = tuple(replace(v, start=tuple(float(c) for c in p.positions[0]), heading=float(p.headings[0]))
                         for p, v in zip(plan.paths, sc.vehicles))
        if args.altitude is not None:
            vehicles = tuple(replace(v, altitude=float(args.altitude)) for v in vehicles)
        if args.format == "html":
            layers = replace(layers, prior=sc.density(), threats=tuple(sc.threats))
    if (args.crs is None) != (args.origin is None) and world.crs is None:
        raise CliError(f"map {world.name!r} has no CRS: give both --crs EPSG:xxxx and --origin X Y (its lower-left "
                       f"corner in that CRS, metres)")
    if world.crs is None and args.crs is None:
        raise CliError(f"map {world.name!r} has no CRS (a synthetic map is not placed on Earth): give --crs "
                       f"EPSG:xxxx and --origin X Y, or a map with a CRS (--map FILE.tif)")
    files = export_plan(plan, world, vehicles, args.format, args.out, tolerance=args.tolerance, crs=args.crs,
                        origin=None if args.origin is None else tuple(args.origin), layers=layers,
                        acceptance=args.acceptance, loiter=args.loiter)
    what = (f", {len(layers.detections)} detections, {len(layers.tracks)} tracks"
            if run and args.format == "html" else "")
    print(f"{Path(args.plan).name}: {len(plan.paths)} vehicle(s){what}, {args.format}, tolerance "
          f"{args.tolerance:g} m -> {', '.join(str(f) for f in files)}")
    return 0


def _fly_inputs(args, base):
    """``(plan, mission files or None)`` of ``fly``: a plan file (exported later) or mission files with --plan."""
    from .flightcheck import is_mission_file
    from .planfile import read_plan

    heads = [v.heading for v in base.vehicles]
    missions = [is_mission_file(f) for f in args.input]
    if not any(missions):
        if len(args.input) != 1 or args.plan is not None:
            raise CliError("give one plan file (it is exported and flown), or mission files with --plan PLAN")
        return read_plan(args.input[0], start_headings=heads), None
    if not all(missions):
        bad = [f for f, m in zip(args.input, missions) if not m][0]
        raise CliError(f"input {bad!r} is not a QGroundControl .plan or QGC WPL mission; give mission files only "
                       f"(one per vehicle) with --plan PLAN")
    if args.plan is None:
        raise CliError("mission files need --plan PLAN: the plan they were exported from (compared and scored)")
    if len(args.input) != len(base.vehicles):
        raise CliError(f"{len(args.input)} mission file(s) for scenario {base.name!r}'s {len(base.vehicles)} "
                       f"vehicles: give one per vehicle, in the team's order")
    return read_plan(args.plan, start_headings=heads), list(args.input)


def cmd_fly(args) -> int:
    """Fly a plan's exported missions in JSBSim; write the track, a figure and the summary (value retained)."""
    from .evaluation import CDP_OBJECTIVE, G1_OBJECTIVE
    from .export import export_plan
    from .files import check_output
    from .flight import FlightSettings
    from .flightcheck import check_flights, write_flight
    from .geo import georeference
    from .scenario import get_scenario

    out = check_output(args.out, option="--out", folder=True, inputs=list(args.input) + [args.plan])
    base = get_scenario(args.scenario)
    plan, files = _fly_inputs(args, base)
    plan, sc = _plan_on_scenario(plan, base)
    if sc.world.crs is None and (args.crs is None or args.origin is None):
        raise CliError(f"map {sc.world.name!r} has no CRS (a synthetic map is not placed on Earth): give --crs "
                       f"EPSG:xxxx and --origin X Y")
    world = georeference(sc.world, args.crs, None if args.origin is None else tuple(args.origin))
    sc = sc.replace(world=world)
    wind = None if args.wind is None else (float(args.wind[0]), float(args.wind[1]))
    settings = FlightSettings(aircraft=args.aircraft, wind=wind, ground_speed=True if args.ground_speed else None)
    if files is None:
        files = export_plan(plan, world, sc.vehicles, "qgc", out / "export" / "mission.plan")
    metric = args.metric or ("CDP" if sc.name == "park" else "G")
    targets = sc.sample_runs(args.runs, args.targets, args.seed)
    summary, flights = check_flights(plan, sc, files, targets=targets, runs=args.runs, seed=args.seed,
                                     objective=CDP_OBJECTIVE if metric == "CDP" else G1_OBJECTIVE, settings=settings)
    summary["targets"] = {"per_run": args.targets, "runs": args.runs, "seed": args.seed}
    written = write_flight(out, summary, flights, plan)
    v = summary["value"]
    print(f"{len(files)} mission(s) flown ({', '.join(sorted({f.aircraft for f in flights}))}): cross-track max "
          f"{summary['cross_track_max_m']:.1f} m, p95 {summary['cross_track_p95_m']:.1f} m, lag max "
          f"{summary['lag_max_s']:.1f} s; {v['metric']} planned {v['planned']:.6g}, flown {v['flown']:.6g}, "
          f"retained {v['retained']:.4f} -> {', '.join(str(f) for f in written)}")
    return 0


def cmd_repair(args) -> int:
    """``trajopt-sat repair PLAN --scenario S --out FIXED``: the flyable plan nearest to a hand-written one.

    Prints the largest move per vehicle (the scenario's length unit and
    metres); a plan the repair cannot make flyable near its samples is an
    error naming the vehicle, the sample and why (exit 2).
    """
    from .files import check_output
    from .paths import check_plan
    from .planfile import repair_plan_file, save_plan
    from .repair import move_lines
    from .scenario import get_scenario

    out = check_output(args.out, option="--out", inputs=[args.plan])
    sc = get_scenario(args.scenario)
    f = sc.length_factor()
    max_move = None if args.max_move is None else args.max_move * f
    res = repair_plan_file(args.plan, sc, max_move=max_move)
    feas = check_plan(res.plan, sc.replace(duration=float(res.plan.times[-1])))
    save_plan(res.plan, out, length_unit=res.length_unit)
    for line in move_lines(res, sc):
        print(line)
    print(f"{Path(args.plan).name}: repaired on scenario {sc.name!r} in {res.seconds:.2f} s, "
          f"{len(res.plan.times)} samples every {res.plan.dt:g} s; {feas.summary()} -> {out}")
    return 0


class _DefaultsFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help that states each option's default (not for flags, nor for options whose default is None)."""

    def add_argument(self, action):
        if action.help is None and _shows_default(action):
            action = copy.copy(action)
            action.help = "default: %(default)s"
        super().add_argument(action)

    def _get_help_string(self, action):
        text = action.help or ""
        return text if not _shows_default(action) or "default" in text else super()._get_help_string(action)


def _shows_default(action: argparse.Action) -> bool:
    default = action.default
    return bool(action.option_strings) and not (default is None or default is False or default is argparse.SUPPRESS)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose help shows defaults; its sub-parsers (any depth) are of this class too."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _DefaultsFormatter)
        super().__init__(*args, **kwargs)


class _ExitCodesFormatter(_DefaultsFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown, the epilog (a table of exit codes) kept as written."""


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="trajopt-sat", description="UAV search-and-track route planning.")
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="plan the built-in scenario, compare with ladders, print the table, draw the map")
    r.add_argument("--scenario", default="ch3")
    r.add_argument("--out", default="out/run")
    r.add_argument("--planner", default=None, help="planner to compare with the ladders (default: the best available)")
    r.add_argument("--no-planner", action="store_true", help="evaluate the ladders only")
    r.add_argument("--seed", type=_int_arg(0), default=0)
    r.add_argument("--quick", action="store_true", help="small budgets (for a smoke test)")
    r.add_argument("--budget", type=_seconds_arg, default=None, metavar="SECONDS",
                   help="wall-time budget of the planning, s (default: the main job's fixed budget of evaluations, "
                        "reproducible to the bit); the evaluation comes on top")
    r.set_defaults(func=cmd_run)

    e = sub.add_parser("evaluate", help="print the metrics table of a plan file")
    e.add_argument("plan")
    e.add_argument("--scenario", default="ch3")
    e.add_argument("--targets", type=_int_arg(1), default=1000, help="targets per run")
    e.add_argument("--runs", type=_int_arg(1), default=100)
    e.add_argument("--seed", type=_int_arg(0), default=0)
    e.add_argument("--json", default=None, help="also write the metrics as JSON here")
    e.add_argument("--memory", type=_mib_arg, default=1024.0,
                   help="MiB one chunk of targets may use (per worker); sets the chunk size, never the result")
    e.add_argument("--workers", type=_int_arg(1), default=None, help="local worker processes (default 1: this one)")
    e.add_argument("--scheduler", default=None, help="dask.distributed scheduler address, e.g. tcp://HOST:8786")
    e.add_argument("--store", default=None, help="keep each finished chunk here; run again with it to resume")
    e.add_argument("--recompute", action="store_true", help="with --store: recompute chunks stored by other code")
    e.add_argument("--progress", action="store_true", help="print progress per chunk")
    e.add_argument("--quiet", action="store_true",
                   help="print no estimate and no progress (by default both go to stderr when the work is "
                        f"estimated to take more than {PROGRESS_AFTER_S:g} s)")
    e.set_defaults(func=cmd_evaluate)

    pl = sub.add_parser("plan", help="plan with a named planner and write a plan file")
    pl.add_argument("--planner", required=True)
    pl.add_argument("--scenario", default="ch3")
    pl.add_argument("--out", required=True)
    pl.add_argument("--iterations", type=_int_arg(0), default=None)
    pl.add_argument("--particles", type=_int_arg(1), default=None)
    pl.add_argument("--seed", type=_int_arg(0), default=0)
    pl.add_argument("--rate", type=_rate_arg, default=120.0, help="samples/h while planning (the plan is written at the scenario's rate)")
    pl.add_argument("--option", action="append", help="planner option key=value (repeatable)")
    pl.add_argument("--budget", type=_seconds_arg, default=None, metavar="SECONDS",
                    help="wall-time budget of the planning, s (Budget(seconds=...)); an anytime planner returns its "
                         "best plan when it is spent")
    pl.set_defaults(func=cmd_plan)

    ls = sub.add_parser("planners", help="list the planners")
    ls.add_argument("-v", "--verbose", action="store_true", help="also each planner's class and declared abilities")
    ls.set_defaults(func=cmd_planners)

    m = sub.add_parser("mission", help="receding-horizon missions")
    msub = m.add_subparsers(dest="mission_cmd", required=True)
    mr = msub.add_parser("run", help="run a mission file and write its outputs into --out",
                         formatter_class=_ExitCodesFormatter, epilog=MISSION_EXIT_CODES)
    mr.add_argument("file")
    mr.add_argument("--out", required=True)
    mr.add_argument("--seed", type=_int_arg(0), default=None)
    mc = msub.add_parser("check")
    mc.add_argument("file")
    m.set_defaults(func=cmd_mission)

    sc = sub.add_parser("scenario", help="scenario files: check one, or show what it describes")
    scsub = sc.add_subparsers(dest="scenario_cmd", required=True)
    for name, text in (("check", "check a scenario file (exit 0 and one line OK, or the error and exit 2)"),
                       ("show", "the map, team, prior shares as sampled, motion, sensor, clock and threats")):
        scsub.add_parser(name, help=text).add_argument("file", help="a scenario file (.toml)")
    sc.set_defaults(func=cmd_scenario)

    rp = sub.add_parser("repair", help="make a hand-written plan (a track or waypoints on the scenario's grid) "
                                       "flyable with the smallest move, and write it")
    rp.add_argument("plan", help="a plan file (.json or .csv), headings optional")
    rp.add_argument("--scenario", default="ch3", help="scenario name or scenario file (default: %(default)s)")
    rp.add_argument("--out", required=True, help="the repaired plan file (.json or .csv)")
    rp.add_argument("--max-move", type=_distance_arg, default=None,
                    help="largest move of a sample, in the scenario's length unit (default: half a step's flight)")
    rp.set_defaults(func=cmd_repair)

    from .export import DEFAULT_TOLERANCE, FORMATS

    x = sub.add_parser("export", help="write a plan file as a QGroundControl / MAVLink mission, GeoJSON, KML or "
                                      "a self-contained HTML map")
    x.add_argument("plan", help="a plan file, or a mission run folder (the --out of 'mission run')")
    x.add_argument("--format", required=True, choices=FORMATS)
    x.add_argument("--out", required=True, help="output file; qgc and wpl write STEM_VEHICLE.SUFFIX per vehicle "
                                                "when the plan has several")
    x.add_argument("--scenario", default=None, help="the plan's scenario (default ch3)")
    x.add_argument("--map", default=None, help="the plan's map file (.npz, or the GeoTIFF elevation it was read from) instead of a scenario")
    x.add_argument("--mission", default=None, help="the mission file a run folder was run from (its map, prior, "
                                                   "team and threats) instead of a scenario")
    x.add_argument("--altitude", type=float, default=None, help="vehicles' altitude, m above sea level")
    x.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE,
                   help="how far (m) the thinned route flown may stray from the plan; 0 keeps every sample")
    x.add_argument("--acceptance", type=float, default=None, metavar="M",
                   help="waypoint acceptance radius, m (default min(turn radius, L1 distance 4.06 s x speed), "
                        "ArduPlane's rule)")
    x.add_argument("--loiter", choices=("turns", "time", "none"), default="turns",
                   help="where the plan circles a point: LOITER_TURNS items (turns), LOITER_TIME items (time, for PX4), "
                        "or waypoints only (none)")
    x.add_argument("--crs", default=None, help="place a map without a CRS: its projected CRS, e.g. EPSG:32633")
    x.add_argument("--origin", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="with --crs: the map's lower-left corner in that CRS, m")
    x.set_defaults(func=cmd_export)

    fl = sub.add_parser("fly", help="fly a plan's exported missions in JSBSim and score the flown tracks "
                                    "(the flight check; needs the flight extra)")
    fl.add_argument("input", nargs="+", help="a plan file (exported to QGroundControl first), or the mission files "
                                             "(.plan / QGC WPL), one per vehicle, with --plan")
    fl.add_argument("--plan", default=None, help="with mission files: the plan they were exported from")
    fl.add_argument("--scenario", default="ch3", help="the plan's scenario (a name or a .toml file)")
    fl.add_argument("--crs", default=None, help="place a map without a CRS: its projected CRS, e.g. EPSG:32633")
    fl.add_argument("--origin", type=float, nargs=2, default=None, metavar=("X", "Y"),
                    help="with --crs: the map's lower-left corner in that CRS, m")
    fl.add_argument("--wind", type=float, nargs=2, default=None, metavar=("SPEED", "DIR"),
                    help="steady wind: speed m/s and the direction it blows from, deg clockwise from north")
    fl.add_argument("--ground-speed", action="store_true",
                    help="hold the ground speed (default: the speed type of the mission's speed item, airspeed)")
    fl.add_argument("--aircraft", default=None, help="JSBSim model (default c172x above 30 m/s, J3Cub below)")
    fl.add_argument("--metric", default=None, choices=("G", "CDP"), help="value scored (default CDP on park, "
                                                                        "else G)")
    fl.add_argument("--targets", type=_int_arg(1), default=2000, help="targets per run")
    fl.add_argument("--runs", type=_int_arg(1), default=5)
    fl.add_argument("--seed", type=_int_arg(0), default=0)
    fl.add_argument("--out", required=True, help="output folder")
    fl.set_defaults(func=cmd_fly)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "cmd", None) == "run" and args.planner is None and not args.no_planner:
        from .planning import available_planners

        avail = available_planners()
        for pref in ("mpso-nlp", "mpso"):
            if pref in avail:
                args.planner = pref
                break
    try:
        return int(args.func(args) or 0)
    except (CliError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else exc.__class__.__name__
        print(f"trajopt-sat: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
