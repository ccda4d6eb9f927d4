"""Solver comparison on the lost-hiker park and the Chapter 3 scenario.

Planners ``ladder``, ``trail`` (the park's hand-made trail path, when
registered), ``pso``, ``mpso``, ``mpso-nlp`` and ``nlp-refine`` (from a
ladder) at several budgets and seeds. Every planner works on the 120
samples/h grid with the seed's scheme (three guide and three score sets of
500 targets, :meth:`PlanningProblem.sample`); every plan is then upsampled
exactly to 360 samples/h and scored by the evaluator
(:func:`trajopt_sat.evaluation.evaluate`) on a large evaluation sample drawn
with its own seed and never used in planning. The park's objective is CDP,
the Chapter 3 scenario's G (constant importance); CDP is reported for both,
with the fraction of the definite-range search bound
(:func:`solvers.bounds.cdp_upper_bound`) for the same flight length and of
the path-constrained bound (:func:`solvers.bounds.cdp_path_bound`, the
time-expanded flow of :mod:`solvers.flow`; its network and time per
scenario in ``Config.path_bound``; on Chapter 3 from its own target sample).
The ``flow`` planner (cell paths of that network, flown by the geometric
repair) has rows like the others, with its gap at stop in ``extra``.

``--planner NAME [--option KEY=VALUE ...]`` adds any registered planner
(the entry point group ``trajopt_sat.planners``, so a planner of another
installed package too) at those options beside the built-in ones: its rows
are computed in the worker processes like the others, resume like them, and
their fingerprint holds the planner's name, options, distribution, version
and a digest of its source. ``--scenario NAME|FILE`` runs on that one
scenario (:func:`trajopt_sat.scenario.get_scenario`: a registered name or a
``.toml`` scenario file).

Outputs in ``--out DIR``: ``rows/<key>.json`` (one per planner x budget x
seed, written as it finishes; a rerun skips finished rows), ``plans/<key>.json``
(every plan, :meth:`Plan.save`), ``results.json`` (all rows),
``bound.json`` (both bounds), ``surrogate.json`` (Spearman rank correlation of the NLP
surrogates with the evaluator over random flyable paths),
``surrogate_local.json`` (the same on 1 km and 3 km moves around good plans,
:func:`local_rank_check`), ``table.txt`` and
figures ``score_vs_time_<scenario>.png``, ``paths_<scenario>.png`` and
``best_vs_bounds_<scenario>.png`` (each planner's best CDP beside both bounds).
"""

from __future__ import annotations

import argparse
import json
import sys
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder
from trajopt_sat.planning import PlanningProblem, available_planners, get_planner, option_value
from solvers.bounds import cdp_path_bound, cdp_upper_bound
from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE, G2_OBJECTIVE, Objective, evaluate
from trajopt_sat.paths import resample_plan
from trajopt_sat.planfile import read_plan
from trajopt_sat.scenario import Scenario, get_scenario
from trajopt_sat.planfile import save_plan

OBJECTIVES: dict[str, Objective] = {"park": CDP_OBJECTIVE, "ch3": G1_OBJECTIVE}


def objective_of(name: str) -> Objective:
    """The objective a scenario's rows are planned and ranked by: CDP on the park, G1 elsewhere."""
    return OBJECTIVES.get(name, G1_OBJECTIVE)


@dataclass(frozen=True)
class Config:
    """Study settings.

    scenarios : scenario names (built in, or registered:
        :func:`trajopt_sat.scenario.get_scenario`); seeds : planning seeds;
    n_targets : targets per guide/score set; n_eval : evaluation targets;
    budgets : planner -> list of (label, options); plan_rate, eval_rate :
    samples per hour; surrogate_paths : random paths for the rank check.
    """

    scenarios: tuple[str, ...] = ("park", "ch3")
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    n_targets: int = 500
    n_eval: int = 20_000
    plan_rate: float = 120.0
    eval_rate: float = 360.0
    surrogate_paths: int = 200
    budgets: dict = field(default_factory=lambda: {
        "ladder": [("-", {})],
        "trail": [("-", {})],
        "pso": [("32x5", {"particles": 32, "iterations": 5}), ("128x20", {"particles": 128, "iterations": 20})],
        "mpso": [("32x5", {"particles": 32, "iterations": 5}), ("128x20", {"particles": 128, "iterations": 20})],
        "mpso-nlp": [("128x3+100", {"particles": 128, "iterations": 3, "max_iter": 100}),
                     ("128x5+200", {"particles": 128, "iterations": 5, "max_iter": 200})],
        "nlp-refine": [("100", {"max_iter": 100}), ("300", {"max_iter": 300})],
        "flow": [("lagr3", {"iterations": 3}), ("lagr3+100", {"iterations": 3, "refine_iter": 100})],
    })
    #: the path-constrained bound's network (cell m, Lagrangian seconds) per scenario
    path_bound: dict = field(default_factory=lambda: {"park": {"cell": 1609.344, "seconds": 50.0},
                                                      "ch3": {"cell": 1371.85, "seconds": 50.0, "targets": 1000}})


def quick_config() -> Config:
    return Config(scenarios=("park",), seeds=(0, 1), n_targets=200, n_eval=2000, surrogate_paths=100, budgets={
        "ladder": [("-", {})],
        "trail": [("-", {})],
        "pso": [("6x2", {"particles": 6, "iterations": 2})],
        "mpso": [("6x2", {"particles": 6, "iterations": 2})],
        "mpso-nlp": [("3x1+10", {"particles": 3, "iterations": 1, "max_iter": 10, "max_guide_targets": 200,
                                "polish_evaluations": 32, "polish_targets": 500})],
        "nlp-refine": [("20", {"max_iter": 20, "max_guide_targets": 200})],
        "flow": [("lagr3", {"iterations": 3}), ("lagr3+20", {"iterations": 3, "refine_iter": 20})],
    }, path_bound={"park": {"cell": 3218.688, "seconds": 20.0}})


def _key(scenario: str, planner: str, budget: str, seed: int) -> str:
    return f"{scenario}__{planner}__{budget.replace('+', 'p')}__s{seed}"


def scenario_label(spec: str) -> str:
    """The name a scenario's rows, keys and figures carry: the name, or a scenario file's stem."""
    return Path(spec).stem if str(spec).endswith(".toml") else str(spec)


def options_label(options: dict) -> str:
    """A budget label for planner options given on the command line: ``-`` or ``k=v,k=v`` (sorted)."""
    return ",".join(f"{k}={options[k]}" for k in sorted(options)) or "-"


def with_planner(cfg: Config, planner: str, options: dict) -> Config:
    """``cfg`` with a row of ``planner`` (a registered name) at ``options`` beside its other budgets.

    The planner is looked up and constructed once here, so an unknown
    planner or option fails before any work (ValueError /
    :class:`trajopt_sat.planning.UnknownOptionError` naming it).
    """
    from dataclasses import replace

    get_planner(planner, **options)
    label = options_label(options)
    budgets = {k: list(v) for k, v in cfg.budgets.items()}
    if all(b != label for b, _ in budgets.get(planner, [])):
        budgets.setdefault(planner, []).append((label, dict(options)))
    return replace(cfg, budgets=budgets)


def with_scenario(cfg: Config, spec: str) -> Config:
    """``cfg`` on the one scenario ``spec`` (a name or a ``.toml`` file, :func:`get_scenario`; a file by absolute path)."""
    from dataclasses import replace

    spec = str(Path(spec).resolve()) if str(spec).endswith(".toml") else str(spec)
    get_scenario(spec)  # a bad name or file fails here, before any work
    return replace(cfg, scenarios=(spec,))


def _provenance(planner: str) -> dict | None:
    """The planner's provenance for its rows' fingerprint, for planners from outside this distribution.

    None for the built-in planners (their code is in the code fingerprint of
    every row already, :func:`trajopt_sat.executor.code_fingerprint`).
    """
    from trajopt_sat.executor import FINGERPRINT_PACKAGES
    from trajopt_sat.planning import planner_provenance

    prov = planner_provenance(planner)
    if prov["class"].split(".")[0].split(":")[0] in FINGERPRINT_PACKAGES:
        return None
    return prov


def _file_digest(spec: str) -> str | None:
    """SHA-256 of a scenario file (None for a named scenario), so an edited file recomputes its rows."""
    import hashlib

    return hashlib.sha256(Path(spec).read_bytes()).hexdigest() if str(spec).endswith(".toml") else None


def planning_problem(sc: Scenario, cfg: Config, seed: int) -> PlanningProblem:
    return PlanningProblem.sample(sc, n_targets=cfg.n_targets, n_guide=3, n_score=3,
                                  objective=objective_of(sc.name), seed=seed)


def evaluation_targets(sc_eval: Scenario, cfg: Config, seed: int):
    return sc_eval.sample_targets(cfg.n_eval, np.random.default_rng(10_000 + seed), id_offset=50_000_000)


def run_row(name: str, planner: str, budget: str, opts: dict, seed: int, cfg: Config, out: Path,
            cache: dict) -> dict:
    """Plan, save the plan, score it on the evaluation sample; return the row."""
    sc = cache.setdefault(("sc", name), get_scenario(name).with_rate(cfg.plan_rate))
    sc_eval = cache.setdefault(("sce", name), get_scenario(name).with_rate(cfg.eval_rate))
    pr = cache.get(("pr", name, seed)) or cache.setdefault(("pr", name, seed), planning_problem(sc, cfg, seed))
    ev_t = cache.get(("ev", name, seed)) or cache.setdefault(("ev", name, seed), evaluation_targets(sc_eval, cfg, seed))
    t0 = time.perf_counter()
    res = get_planner(planner, **opts).plan(pr, rng=seed)
    wall = time.perf_counter() - t0
    factor = int(round(cfg.eval_rate / cfg.plan_rate))
    plan_eval = resample_plan(res.plan, sc.vehicles, factor) if factor > 1 else res.plan
    label = scenario_label(name)
    key = _key(label, planner, budget, seed)
    (out / "plans").mkdir(parents=True, exist_ok=True)
    save_plan(res.plan, out / "plans" / f"{key}.json", sc.length_unit)
    obj = objective_of(sc.name)  # as planned (planning_problem): a scenario file is ranked by its scenario's name
    ev = evaluate(plan_eval, sc_eval, ev_t, objective=obj, seed=seed, runs=10)
    bound = cache[("bound", name)]
    path_bound = cache.get(("path_bound", name), float("nan"))
    return {
        "key": key, "scenario": label, "planner": planner, "budget": budget, "seed": seed,
        "objective": obj.metric if obj.metric == "CDP" else f"G({obj.importance})",
        "score": ev.score, "cdp": ev.cdp, "cdp_se": ev.se.get("cdp"), "G1": ev.G1, "G2": ev.G2,
        "fraction_of_bound": ev.cdp / bound,
        "path_bound": path_bound, "fraction_of_path_bound": ev.cdp / path_bound,
        "planner_score": res.score, "wall_time": wall,
        "status": res.status.value, "iterations": res.stats.iterations, "plan_file": f"plans/{key}.json",
        "extra": {k: v for k, v in res.stats.extra.items() if isinstance(v, (int, float, str, bool))},
    }


def row_task(name: str, planner: str, budget: str, opts: dict, seed: int, n_targets: int, n_eval: int,
             plan_rate: float, eval_rate: float, bound: float, out_dir: str,
             path_bound: float = float("nan"), provenance: dict | None = None,
             scenario_sha256: str | None = None) -> dict:
    """One (scenario, planner, budget, seed) row as an executor task (module-level, deterministic).

    ``provenance`` (:func:`trajopt_sat.planning.planner_provenance`, for a
    planner of another distribution) is part of the task's fingerprint; a
    planner that the worker does not find by name (one added by
    :func:`trajopt_sat.planning.register` in the parent) is imported from its
    ``class``. ``scenario_sha256`` fingerprints a scenario file.
    """
    if provenance is not None and planner not in available_planners():
        import importlib

        from trajopt_sat.planning import register

        mod, qual = provenance["class"].split(":")
        obj = importlib.import_module(mod)
        for part in qual.split("."):
            obj = getattr(obj, part)
        register(obj)
    cfg = Config(scenarios=(name,), seeds=(seed,), n_targets=n_targets, n_eval=n_eval, plan_rate=plan_rate,
                 eval_rate=eval_rate)
    return run_row(name, planner, budget, dict(opts), seed, cfg, Path(out_dir),
                   {("bound", name): bound, ("path_bound", name): path_bound})


def row_tasks(cfg: Config, out: Path, cache: dict) -> list:
    """The study's rows as :class:`trajopt_sat.executor.Task` values (``cache`` holds each scenario's bounds).

    One per scenario x registered planner x budget x seed (``trail`` on the
    park only). A planner of another distribution carries its provenance
    (:func:`_provenance`) and a scenario file its SHA-256 in the task's
    keyword arguments, so both are part of the row's fingerprint.
    """
    from trajopt_sat.executor import Task

    registered = set(available_planners())
    tasks = []
    for name in cfg.scenarios:
        extra = {"scenario_sha256": _file_digest(name)} if _file_digest(name) else {}
        for planner, budgets in cfg.budgets.items():
            if planner not in registered or (planner == "trail" and name != "park"):
                continue
            prov = _provenance(planner)
            extra_p = {**extra, "provenance": prov} if prov is not None else extra
            for budget, opts in budgets:
                for seed in cfg.seeds:
                    key = _key(scenario_label(name), planner, budget, seed)
                    tasks.append(Task(key=key, fn=row_task, kwargs=dict(
                        name=name, planner=planner, budget=budget, opts=dict(opts), seed=int(seed),
                        n_targets=cfg.n_targets, n_eval=cfg.n_eval, plan_rate=cfg.plan_rate,
                        eval_rate=cfg.eval_rate, bound=cache[("bound", name)], out_dir=str(out),
                        path_bound=cache.get(("path_bound", name), float("nan")), **extra_p)))
    return tasks


def surrogate_check(cfg: Config, n_independent: int = 5000) -> dict:
    """Spearman rank correlation of each NLP surrogate with the evaluator over random flyable paths.

    Two figures per case: ``spearman`` -- the surrogate against the
    evaluator on the *same* guide targets (how faithful the smooth
    approximation is), and ``spearman_independent`` -- the surrogate (guide
    targets) against the evaluator on ``n_independent`` other targets (how
    well the ranking carries over to targets the surrogate never saw; it
    includes the sampling noise of both samples). ``spearman_score_set`` is
    the same against the problem's 500-target score set.
    """
    from trajopt_sat.evaluation import score_batch
    from scipy.stats import spearmanr

    from solvers.nlp import guide_targets, objective_kind, random_flyable_positions
    from solvers.nlp_model import TeamNLP, target_columns

    out = {}
    cases = [("park", CDP_OBJECTIVE), ("ch3", CDP_OBJECTIVE), ("ch3", G1_OBJECTIVE), ("ch3", G2_OBJECTIVE)]
    for name, obj in cases:
        if name not in cfg.scenarios:
            continue
        sc = get_scenario(name).with_rate(cfg.plan_rate)
        pr = PlanningProblem.sample(sc, n_targets=cfg.n_targets, n_guide=1, n_score=1, objective=obj, seed=99)
        kind = objective_kind(obj)
        ts, w = guide_targets(pr, 10 ** 6, np.random.default_rng(0))
        nlp = TeamNLP(sc, kind, n_targets=ts.n, options={"max_iter": 1})
        cols = target_columns(sc, ts, kind)
        B = cfg.surrogate_paths
        P = random_flyable_positions(sc, B, np.random.default_rng(5))
        sur, _ = nlp.surrogate(P, cols, w, gradient=False)
        info = obj.metric != "CDP"
        same = score_batch(P, sc, ts, objective=obj, seed=pr.seed, information=info).score(obj)
        indep_t = sc.sample_targets(n_independent, np.random.default_rng(12345), id_offset=90_000_000)
        indep = score_batch(P, sc, indep_t, objective=obj, seed=pr.seed, information=info).score(obj)
        score = pr.score_positions(P)
        label = f"{name}:{kind}"
        out[label] = {"spearman": float(spearmanr(sur, same)[0]),
                      "spearman_independent": float(spearmanr(sur, indep)[0]),
                      "spearman_score_set": float(spearmanr(sur, score)[0]),
                      "paths": B, "guide_targets": ts.n, "independent_targets": n_independent,
                      "score_targets": pr.score_sets[0].n}
    return out


def local_rank_check(cfg: Config, out: Path | None = None, *, n_paths: int = 200, scales=(1000.0, 3000.0),
                     n_independent: int = 5000) -> dict:
    """Spearman rank agreement of the NLP surrogates with the evaluator on small moves around good plans.

    The regime a refiner works in: ``n_paths`` flyable perturbations
    (:func:`solvers.nlp.perturbed_flyable_positions`, RMS displacement 1 km
    and 3 km) of the park's ``trail`` plan and of Chapter 3's ``mpso-nlp``
    plan (seed 0's plan of this study when it is in ``out/plans``, else the
    informed ladder; the figure says which). Each case is reported for the
    pass-calibrated surrogate (the default footprint order of the scenario) and for the
    single-look calibration with order 2, against the evaluator on the same
    guide targets and on ``n_independent`` other targets; G1 also for the
    ``"g1info"`` surrogate (label ``information``).
    """
    from scipy.stats import spearmanr

    from solvers.nlp import guide_targets, objective_kind, perturbed_flyable_positions
    from solvers.nlp_model import ModelCache, default_footprint_order, target_columns
    from trajopt_sat.evaluation import score_batch

    models = ModelCache()
    res = {}
    cases = [("park", CDP_OBJECTIVE), ("ch3", G1_OBJECTIVE), ("ch3", G2_OBJECTIVE)]
    for name, obj in cases:
        if name not in cfg.scenarios:
            continue
        sc = get_scenario(name).with_rate(cfg.plan_rate)
        pr = PlanningProblem.sample(sc, n_targets=cfg.n_targets, objective=obj, seed=0)
        if name == "park":
            plan, plan_name = get_planner("trail").plan(pr, rng=0).plan, "trail"
        else:
            f = None if out is None else next(iter(sorted((out / "plans").glob("ch3__mpso-nlp__*__s0.json"))), None)
            if f is not None:
                plan, plan_name = read_plan(f), f"mpso-nlp ({f.name})"
            else:
                plan, plan_name = get_planner("ladder").plan(pr).plan, "ladder (no mpso-nlp plan in the study yet)"
        kind = objective_kind(obj)
        ts, w = guide_targets(pr, 10 ** 6, np.random.default_rng(0))
        indep_t = sc.sample_targets(n_independent, np.random.default_rng(12345), id_offset=90_000_000)
        info = obj.metric != "CDP"
        for scale in scales:
            P = perturbed_flyable_positions(sc, plan, n_paths, scale, np.random.default_rng(7))
            same = score_batch(P, sc, ts, objective=obj, seed=pr.seed, information=info).score(obj)
            indep = score_batch(P, sc, indep_t, objective=obj, seed=pr.seed, information=info).score(obj)
            forms = [("pass", default_footprint_order(sc), "pass", kind), ("look-order2", 2, "look", kind)]
            if kind == "g1":
                forms.append(("information", default_footprint_order(sc), "pass", "g1info"))
            for label, order, cal, k in forms:
                nlp = models.team(sc, kind=k, n_targets=ts.n, solver="ipopt", options={"max_iter": 1},
                                  footprint_order=order)
                cols = target_columns(sc, ts, k, footprint_order=order, calibration=cal)
                sur, _ = nlp.surrogate(P, cols, w, gradient=False)
                res[f"{name}:{kind}:{scale / 1000:g}km:{label}"] = {
                    "spearman": float(spearmanr(sur, same)[0]),
                    "spearman_independent": float(spearmanr(sur, indep)[0]),
                    "evaluator_same_vs_independent": float(spearmanr(same, indep)[0]),
                    "paths": n_paths, "scale_m": scale, "plan": plan_name, "footprint_order": order,
                    "calibration": cal, "guide_targets": ts.n, "independent_targets": n_independent}
    return res


def _table(rows: list[dict]) -> str:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["scenario"], r["planner"], r["budget"]), []).append(r)
    wp = max([12] + [len(p) for _, p, _ in groups])  # a planner's name of any length keeps the columns
    wb = max([10] + [len(b) for _, _, b in groups])
    head = f"{'scenario':8} {'planner':{wp}} {'budget':{wb}} {'n':>2} {'score':>12} {'CDP %':>13} {'of bound':>9} " \
           f"{'of path':>8} {'wall s':>8}  status"
    lines = [head, "-" * len(head)]
    for (s, p, b), rs in sorted(groups.items()):
        sc = np.array([r["score"] for r in rs])
        cdp = np.array([r["cdp"] for r in rs])
        fr = np.mean([r["fraction_of_bound"] for r in rs])
        fp = np.mean([r.get("fraction_of_path_bound", float("nan")) for r in rs])
        wt = np.mean([r["wall_time"] for r in rs])
        st = ",".join(sorted({r["status"] for r in rs}))
        sd = cdp.std(ddof=1) if cdp.size > 1 else float("nan")
        lines.append(f"{s:8} {p:{wp}} {b:{wb}} {len(rs):>2} {sc.mean():>12.5g} {100 * cdp.mean():>6.1f} ± {100 * sd:<4.1f} "
                     f"{100 * fr:>8.1f}% {100 * fp:>7.1f}% {wt:>8.1f}  {st}")
    return "\n".join(lines)


def _plots(rows: list[dict], out: Path, cfg: Config) -> None:
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import plot_world, save_figure

    for name in cfg.scenarios:
        label = scenario_label(name)
        rs = [r for r in rows if r["scenario"] == label]
        if not rs:
            continue
        fig, ax = plt.subplots(figsize=(7, 5))
        for p in sorted({r["planner"] for r in rs}):
            pr = [r for r in rs if r["planner"] == p]
            ax.scatter([max(r["wall_time"], 1e-3) for r in pr], [r["score"] for r in pr], label=p, s=18)
        ax.set_xscale("log")
        ax.set_xlabel("wall time, s")
        ax.set_ylabel("CDP" if objective_of(name).metric == "CDP" else "G (evaluation sample)")
        ax.set_title(f"{label}: evaluator score vs planning time")
        ax.legend(fontsize=8)
        save_figure(fig, out / f"score_vs_time_{label}.png", dpi=110)
        seed = min(r["seed"] for r in rs)
        best: dict[str, dict] = {}
        for r in rs:
            if r["seed"] == seed and (r["planner"] not in best or r["score"] > best[r["planner"]]["score"]):
                best[r["planner"]] = r
        n = len(best)
        cols = min(3, n)
        fig, axes = plt.subplots(int(math.ceil(n / cols)), cols, figsize=(4.2 * cols, 4.2 * math.ceil(n / cols)),
                                 squeeze=False)
        sc = get_scenario(name)
        for ax, (p, r) in zip(axes.ravel(), sorted(best.items())):
            plan = read_plan(out / r["plan_file"])
            plot_world(sc.world, ax, paths=[pp.positions for pp in plan.paths],
                       title=f"{p} {r['budget']}: CDP {100 * r['cdp']:.1f} %")
        for ax in axes.ravel()[n:]:
            ax.axis("off")
        save_figure(fig, out / f"paths_{label}.png", dpi=90)


def _bound_plot(rows: list[dict], bounds: dict, out: Path, cfg: Config) -> None:
    """best_vs_bounds_<scenario>.png: each planner's best evaluation CDP beside both CDP bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    for name in cfg.scenarios:
        name = scenario_label(name)
        rs = [r for r in rows if r["scenario"] == name]
        if not rs:
            continue
        best: dict[str, float] = {}
        for r in rs:
            best[r["planner"]] = max(best.get(r["planner"], 0.0), r["cdp"])
        names = sorted(best, key=best.get)
        fig, ax = plt.subplots(figsize=(7, 0.45 * len(names) + 1.8))
        ax.barh(names, [100 * best[p] for p in names], color="tab:blue")
        eb = bounds.get(name, {})
        se = eb.get("definite:closed_form", {}).get("value")
        pb = next((v["value"] for k, v in eb.items() if k.startswith("path:")), None)
        if se is not None:
            ax.axvline(100 * se, color="tab:red", ls="--", label=f"search-effort bound {100 * se:.1f} %")
        if pb is not None and math.isfinite(pb):
            ax.axvline(100 * pb, color="tab:green", ls="-.", label=f"path-constrained bound {100 * pb:.1f} %")
        ax.set_xlabel("best CDP on the evaluation sample, %")
        ax.set_title(f"{name}: best found vs the two CDP bounds")
        ax.set_xlim(0, 105)
        ax.legend(fontsize=8, loc="lower right")
        save_figure(fig, out / f"best_vs_bounds_{name}.png", dpi=110)


def run(cfg: Config, out: Path, *, log=print, executor=None, on_code_change: str = "error") -> list[dict]:
    """Run every missing row, then write results.json, bound.json, table and figures; return the rows.

    The rows are :class:`trajopt_sat.executor.Task` values run by ``executor``
    (default: local processes, one per CPU; a Dask cluster with
    ``--scheduler``) through :func:`trajopt_sat.executor.run_tasks`: each
    finished row is written to ``out/runs/`` at once (atomically), a rerun
    skips the rows already there, and rows computed by other code are
    refused (``on_code_change="recompute"`` replaces them).
    """
    from trajopt_sat.executor import LocalExecutor, RunStore, run_tasks

    out.mkdir(parents=True, exist_ok=True)
    cache: dict = {}
    bounds = {}
    for name in cfg.scenarios:
        sc = get_scenario(name).with_rate(cfg.plan_rate)
        entry = {}
        for det in ("definite", "exponential"):
            for method, solver in (("closed_form", "CLARABEL"), ("cvxpy", "CLARABEL"), ("cvxpy", "SCS")):
                r = cdp_upper_bound(sc, method=method, solver=solver, detection=det)
                entry[f"{det}:{r.solver}"] = r.to_dict()
        cache[("bound", name)] = entry["definite:closed_form"]["value"]
        label = scenario_label(name)
        pb = dict(cfg.path_bound.get(name, {}))
        if pb:
            n_t = pb.pop("targets", None)
            ts = None if n_t is None else sc.sample_targets(int(n_t), np.random.default_rng(20_000), id_offset=70_000_000)
            r = cdp_path_bound(sc, targets=ts, cell=pb["cell"], seconds=pb["seconds"], iterations=10_000)
            entry["path:" + r.method] = r.to_dict()
            cache[("path_bound", name)] = r.value
            log(f"{label}: path-constrained bound {r.value:.4f} ({r.status}, {r.time:.1f} s, cell {r.cell:.0f} m, "
                f"{r.n_periods} periods, units: {r.units}); search-effort bound {cache[('bound', name)]:.4f}")
        bounds[label] = entry
    (out / "bound.json").write_text(json.dumps(bounds, indent=1))
    tasks = row_tasks(cfg, out, cache)
    store = RunStore(out)

    def progress(done: int, total: int, key: str, wall: float) -> None:
        row = store.get(key)
        log(f"[{done}/{total}] {key}: score {row['score']:.5g} CDP {100 * row['cdp']:.1f} % "
            f"({100 * row['fraction_of_bound']:.1f} % of bound) {row['wall_time']:.1f} s {row['status']}")

    ex = executor if executor is not None else LocalExecutor()
    try:
        results = run_tasks(tasks, store, ex, progress=progress, on_code_change=on_code_change)
    finally:
        if executor is None:
            ex.close()
    rows = [results[k] for k in sorted(results)]
    if not (out / "surrogate.json").exists():
        (out / "surrogate.json").write_text(json.dumps(surrogate_check(cfg), indent=1))
    if not (out / "surrogate_local.json").exists():
        (out / "surrogate_local.json").write_text(json.dumps(
            local_rank_check(cfg, out, n_paths=cfg.surrogate_paths), indent=1))
    (out / "results.json").write_text(json.dumps({"rows": rows, "config": {
        "scenarios": cfg.scenarios, "seeds": cfg.seeds, "n_targets": cfg.n_targets, "n_eval": cfg.n_eval,
        "plan_rate": cfg.plan_rate, "eval_rate": cfg.eval_rate,
        "budgets": {k: [b for b, _ in v] for k, v in cfg.budgets.items()}, "path_bound": cfg.path_bound}},
        indent=1))
    table = _table(rows)
    (out / "table.txt").write_text(table + "\n")
    log(table)
    _plots(rows, out, cfg)
    _bound_plot(rows, bounds, out, cfg)
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.solver_comparison", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny budgets, the park only, two seeds")
    ap.add_argument("--out", type=output_folder, default="results/solver_comparison", help="output directory (resumable)")
    ap.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT (default: local processes)")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per CPU)")
    ap.add_argument("--recompute", action="store_true",
                    help="recompute stored rows that other code computed (default: refuse to mix them)")
    ap.add_argument("--planner", action="append", default=[], metavar="NAME",
                    help="also compare this registered planner (entry point group trajopt_sat.planners; repeatable)")
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                    help="an option of the --planner(s) (repeatable; values parsed as int, float, bool or text)")
    ap.add_argument("--scenario", default=None, metavar="NAME|FILE",
                    help="compare on this scenario only (a registered name or a .toml scenario file; default: "
                         "park and ch3, or park with --quick)")
    a = ap.parse_args(argv)
    from trajopt_sat.executor import StaleResultsError, make_executor

    cfg = quick_config() if a.quick else Config()
    try:
        if a.option and not a.planner:
            raise ValueError("--option needs a --planner it applies to")
        opts = _parse_options(a.option)
        for name in a.planner:
            cfg = with_planner(cfg, name, opts)
        if a.scenario is not None:
            cfg = with_scenario(cfg, a.scenario)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        with make_executor(a.scheduler, a.workers) as ex:
            run(cfg, Path(a.out), executor=ex, on_code_change="recompute" if a.recompute else "error")
    except StaleResultsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def _parse_options(pairs: Sequence[str]) -> dict:
    """``["k=v", ...]`` into a dict; values as int, float, true/false, none, or text."""
    out = {}
    for p in pairs:
        key, sep, text = p.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--option expects KEY=VALUE, got {p!r}")
        out[key.strip()] = option_value(text.strip())
    return out
