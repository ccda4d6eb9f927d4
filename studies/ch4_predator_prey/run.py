"""Predator–prey check of the Poisson planning horizon (seed Sections 4.5–4.6, Figures 4.9–4.15).

For every initial distance d0 and horizon factor ρ (τ = ρ/λ) the mean time
for the predator to capture the prey is estimated over ``runs`` runs with
common random numbers (the same prey histories for every ρ), and the best ρ
per distance is compared with the seed's.

Usage::

    python -m studies.ch4_predator_prey [--quick] [--runs N] [--out DIR] [--seed S] [--workers W]
                                        [--plan-rule {intercept,endpoint}] [--capture-radius M] [--t-max S]

Work is split into tasks (one distance × one block of at most ``BLOCK_RUNS``
runs); each task's generator is ``SeedSequence(seed, spawn_key=(distance
index, block index))``, so the results depend on the seed and the number of
runs only, not on the number of worker processes.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder
from trajopt_sat.horizon import optimal_horizon_factor

from .simulation import PreyHistories, PursuitModel, simulate_block

DISTANCES_M: tuple[float, ...] = (50.0, 100.0, 250.0, 500.0, 1000.0, 2000.0)
PROPOSED_RHO = 1.15
BLOCK_RUNS = 2500
FULL_RUNS = 10_000
QUICK_RUNS = 300
DEFAULT_OUT = Path("out/ch4_predator_prey")

SEED_BEST_RHO: dict[str, float] = {"50": 1.25, "100": 1.25, "250": 1.15, "500": 1.0, "1000": 1.75, "2000": 1.5}
SEED_MEAN_BEST_RHO = 1.316


def rho_grid() -> list[float]:
    """ρ = 0.25, 0.5, …, 5 plus the proposed 1.15 (21 values, ascending)."""
    values = [round(0.25 * i, 2) for i in range(1, 21)] + [PROPOSED_RHO]
    return sorted(values)


def _task(args: tuple[int, int, float, int, int, tuple[float, ...], dict]) -> tuple[int, int, np.ndarray]:
    """Run one (distance, block) task for every ρ; returns capture times (n_rho, n_block) and censor flags."""
    d_index, b_index, d0, n_runs, seed, rhos, model_kw = args
    return _block(d_index, b_index, d0, n_runs, seed, rhos, model_kw)


def block_task(d_index: int, b_index: int, d0: float, n_runs: int, seed: int, rhos: list, model_kw: dict) -> dict:
    """Executor task: one (distance, block) of runs for every ρ, as JSON lists (times, censored flags)."""
    _, _, arr = _block(d_index, b_index, d0, n_runs, seed, tuple(rhos), model_kw)
    return {"times": arr[0].tolist(), "censored": arr[1].astype(bool).tolist()}


def _block(d_index, b_index, d0, n_runs, seed, rhos, model_kw) -> tuple[int, int, np.ndarray]:
    model = PursuitModel(**model_kw)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(d_index, b_index)))
    prey = PreyHistories(n_runs, model.turn_rate, rng)
    times = np.empty((len(rhos), n_runs))
    censored = np.empty((len(rhos), n_runs), dtype=bool)
    for j, rho in enumerate(rhos):
        res = simulate_block(prey, d0, rho, model)
        times[j] = res.capture_time
        censored[j] = res.censored
    return d_index, b_index, np.stack([times, censored.astype(float)])


def run_study(
    runs: int,
    seed: int,
    workers: int,
    model: PursuitModel,
    distances: tuple[float, ...] = DISTANCES_M,
    scheduler: str | None = None,
) -> dict:
    """Simulate the study and return the results dictionary (see the module docs for its keys).

    The (distance, block) tasks go through :mod:`trajopt_sat.executor`:
    ``workers`` local processes, or a Dask cluster at ``scheduler``.
    """
    if runs < 2:
        raise ValueError(f"runs must be at least 2, got {runs!r}")
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers!r}")
    rhos = tuple(rho_grid())
    model_kw = asdict(model)
    tasks = []
    for di, d0 in enumerate(distances):
        for bi, start in enumerate(range(0, runs, BLOCK_RUNS)):
            tasks.append((di, bi, float(d0), min(BLOCK_RUNS, runs - start), int(seed), rhos, model_kw))
    # heaviest tasks (far distances) first for better load balance
    tasks.sort(key=lambda a: -a[2])

    t0 = time.perf_counter()
    parts: dict[tuple[int, int], np.ndarray] = {}
    from trajopt_sat.executor import Task, make_executor

    jobs = [Task(key=f"d{a[0]}/b{a[1]}", fn=block_task,
                 kwargs={"d_index": a[0], "b_index": a[1], "d0": a[2], "n_runs": a[3], "seed": a[4],
                         "rhos": list(a[5]), "model_kw": a[6]}) for a in tasks]
    with make_executor(scheduler, None if scheduler else workers) as ex:
        for task, res, _ in ex.run(jobs):
            kw = task.kwargs
            parts[(kw["d_index"], kw["b_index"])] = np.stack([np.asarray(res["times"], dtype=float),
                                                              np.asarray(res["censored"], dtype=float)])
    wall = time.perf_counter() - t0

    rho_exact = optimal_horizon_factor()
    curves: dict[str, dict] = {}
    best: dict[str, float] = {}
    censored_total = 0
    for di, d0 in enumerate(distances):
        blocks = sorted(k for k in parts if k[0] == di)
        arr = np.concatenate([parts[k] for k in blocks], axis=2)
        times, cens = arr[0], arr[1].astype(bool)
        mean = times.mean(axis=1)
        sd = times.std(axis=1, ddof=1)
        ci = 1.96 * sd / np.sqrt(runs)
        jb = int(np.argmin(mean))
        diff = times - times[jb]
        paired = 1.96 * diff.std(axis=1, ddof=1) / np.sqrt(runs)
        key = f"{d0:g}"
        best[key] = rhos[jb]
        censored_total += int(cens.sum())
        curves[key] = {
            "rho": list(rhos),
            "mean": mean.tolist(),
            "ci95": ci.tolist(),
            "std": sd.tolist(),
            "censored": cens.sum(axis=1).astype(int).tolist(),
            "paired_diff_vs_best": (mean - mean[jb]).tolist(),
            "paired_ci95_vs_best": paired.tolist(),
            "best_rho": rhos[jb],
            "best_mean": float(mean[jb]),
            "mean_at_proposed_rho": float(mean[rhos.index(PROPOSED_RHO)]),
        }
    return {
        "study": "ch4_predator_prey",
        "runs": int(runs),
        "seed": int(seed),
        "workers": int(workers),
        "wall_time_s": wall,
        "model": model_kw,
        "distances_m": [float(d) for d in distances],
        "rho_grid": list(rhos),
        "rho_exact": rho_exact,
        "proposed_rho": PROPOSED_RHO,
        "best_rho": best,
        "mean_best_rho": float(np.mean(list(best.values()))),
        "censored_total": censored_total,
        "curves": curves,
        "seed_reported": {"best_rho": SEED_BEST_RHO, "mean_best_rho": SEED_MEAN_BEST_RHO},
    }


def plot_results(results: dict, out: Path) -> list[Path]:
    """Figures 4.9–4.14 (mean capture time vs ρ per distance) and 4.15 (best ρ vs distance) as PNGs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    paths: list[Path] = []
    rho_exact = results["rho_exact"]
    for fig_no, key in zip(range(9, 15), results["curves"]):
        c = results["curves"][key]
        fig, ax = plt.subplots(figsize=(6, 4))
        rho = np.asarray(c["rho"])
        mean = np.asarray(c["mean"])
        ax.errorbar(rho, mean, yerr=c["ci95"], fmt="o-", ms=3, capsize=2, color="tab:blue", label="mean, 95% CI")
        jb = int(np.argmin(mean))
        ax.plot(rho[jb], mean[jb], marker="^", ms=11, color="gold", mec="k", ls="none", label=f"best ρ = {rho[jb]:g}")
        ax.axvline(results["proposed_rho"], color="red", ls="--", lw=1, label=f"proposed ρ = {results['proposed_rho']}")
        ax.axvline(rho_exact, color="darkred", ls=":", lw=1, label=f"exact ρ = {rho_exact:.4f}")
        seed_best = results["seed_reported"]["best_rho"].get(key)
        if seed_best is not None:
            ax.axvline(seed_best, color="gray", ls="-.", lw=1, label=f"seed's best ρ = {seed_best:g}")
        ax.set_xlabel("horizon factor ρ (τ = ρ/λ)")
        ax.set_ylabel("mean time to capture (s)")
        ax.set_title(f"Figure 4.{fig_no}: initial separation {key} m ({results['runs']} runs)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        paths.append(save_figure(fig, out / f"fig4_{fig_no}_capture_time_d{key}m.png", dpi=120))

    fig, ax = plt.subplots(figsize=(6, 4))
    keys = list(results["best_rho"])
    d = np.array([float(k) for k in keys])
    ours = np.array([results["best_rho"][k] for k in keys])
    ax.semilogx(d, ours, "o-", label=f"this model (mean {results['mean_best_rho']:.3f})")
    seed_vals = [results["seed_reported"]["best_rho"].get(k, np.nan) for k in keys]
    ax.semilogx(d, seed_vals, "s--", color="gray",
                label=f"seed (mean {results['seed_reported']['mean_best_rho']:.3f})")
    ax.axhline(rho_exact, color="darkred", ls=":", lw=1, label=f"exact ρ = {rho_exact:.4f}")
    ax.set_xlabel("initial distance d0 (m)")
    ax.set_ylabel("best horizon factor ρ")
    ax.set_title("Figure 4.15: best horizon vs initial distance")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    paths.append(save_figure(fig, out / "fig4_15_best_rho_vs_distance.png", dpi=120))
    return paths


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.ch4_predator_prey", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help=f"{QUICK_RUNS} runs per point (CI)")
    p.add_argument("--runs", type=int, default=None, help=f"runs per (distance, ρ) point (default {FULL_RUNS})")
    p.add_argument("--out", type=output_folder, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes (default: CPU count)")
    p.add_argument("--plan-rule", choices=("intercept", "endpoint"), default="intercept",
                   help="how a plan minimises the predicted end distance (default intercept)")
    p.add_argument("--capture-radius", type=float, default=PursuitModel.capture_radius, help="m (default 1)")
    p.add_argument("--t-max", type=float, default=PursuitModel.t_max, help="censoring time, s (default 20000)")
    p.add_argument("--no-plots", action="store_true", help="write results.json only")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT (default: local processes)")
    return p


def main(argv: list[str] | None = None) -> dict:
    """Entry point: run the study, write ``results.json`` and the figures into ``--out``; return the results."""
    args = build_parser().parse_args(argv)
    runs = args.runs if args.runs is not None else (QUICK_RUNS if args.quick else FULL_RUNS)
    model = PursuitModel(capture_radius=args.capture_radius, t_max=args.t_max, plan_rule=args.plan_rule)
    results = run_study(runs=runs, seed=args.seed, workers=args.workers, model=model, scheduler=args.scheduler)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figures = [] if args.no_plots else plot_results(results, out)
    results["figures"] = [p.name for p in figures]
    with open(out / "results.json", "w", encoding="utf-8") as f:
        json.dump(results, f, indent=2)
    print(
        f"runs={runs} wall={results['wall_time_s']:.1f}s censored={results['censored_total']} "
        f"mean best rho={results['mean_best_rho']:.3f} (seed {SEED_MEAN_BEST_RHO})"
    )
    for k, v in results["best_rho"].items():
        print(f"  d0={k:>5} m  best rho={v:<5g} seed={SEED_BEST_RHO.get(k)}")
    return results
