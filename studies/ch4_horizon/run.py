"""The Poisson planning horizon: Figures 4.4 and 4.8 and a Monte Carlo check of eq. 4.4.

Usage::

    python -m studies.ch4_horizon [--quick] [--out DIR] [--seed S] [--samples N]

Writes into ``DIR`` (default ``out/ch4_horizon``):

* ``fig4_4_exponential_density.png`` — f(t)/λ = e^{−λt} against t in units of 1/λ;
* ``fig4_8_derivative_numerator.png`` — the numerator of Δ̄′ (eq. 4.5) against
  x = λτ with its root ρ marked;
* ``fig_mc_vs_closed_form.png`` — Δ̄(τ) from eq. 4.4 overlaid on Monte Carlo
  estimates (± 1.96 standard errors) at several λ;
* ``results.json`` — ``rho``, the minimal error, and the Monte Carlo table.

Each Monte Carlo point (λ index i, τ index j) draws from
``SeedSequence(seed, spawn_key=(i, j))``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from trajopt_sat.files import output_folder
from trajopt_sat.horizon import (
    derivative_numerator,
    expected_planning_error,
    expected_planning_error_derivative,
    optimal_horizon,
    optimal_horizon_factor,
    simulate_planning_error,
)

DEFAULT_OUT = Path("out/ch4_horizon")
RATES: tuple[float, ...] = (0.02, 0.1, 0.5, 2.0)  # 1/s
TAU_FACTORS: tuple[float, ...] = (0.1, 0.25, 0.5, 0.8, 1.0, 1.1462, 1.5, 2.0, 3.0, 5.0)  # τ in units of 1/λ
FULL_SAMPLES = 1_000_000
QUICK_SAMPLES = 20_000


def mc_point(i: int, j: int, lam: float, factor: float, seed: int, samples: int) -> dict:
    """One (λ, τ = factor/λ) point: closed-form Δ̄ and its Monte Carlo estimate (an executor task)."""
    tau = factor / lam
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i, j)))
    est = simulate_planning_error(tau, lam, n=samples, seed=rng)
    exact = float(expected_planning_error(tau, lam))
    return {
        "rate": lam,
        "tau": tau,
        "rate_tau": factor,
        "closed_form": exact,
        "mc_mean": est.mean,
        "mc_stderr": est.stderr,
        "rel_error": (est.mean - exact) / exact,
        "z": (est.mean - exact) / est.stderr,
    }


def mc_table(seed: int, samples: int, *, scheduler: str | None = None, workers: int | None = 1) -> list[dict]:
    """Closed-form Δ̄ against Monte Carlo estimates at every (λ, τ = factor/λ) pair.

    The points are :class:`trajopt_sat.executor.Task` values run inline
    (``workers=1``), in local processes or on a Dask cluster (``scheduler``);
    each point's generator is seeded from (seed, i, j), so the table does not
    depend on where it ran.
    """
    from trajopt_sat.executor import Task, make_executor

    tasks = [Task(key=f"mc/{i}/{j}", fn=mc_point,
                  kwargs={"i": i, "j": j, "lam": lam, "factor": f, "seed": seed, "samples": samples})
             for i, lam in enumerate(RATES) for j, f in enumerate(TAU_FACTORS)]
    out: dict[str, dict] = {}
    with make_executor(scheduler, None if scheduler else workers) as ex:
        for task, row, _ in ex.run(tasks):
            out[task.key] = row
    return [out[t.key] for t in tasks]


def plot_all(rows: list[dict], rho: float, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    paths: list[Path] = []

    # Figure 4.4
    fig, ax = plt.subplots(figsize=(6, 4))
    x = np.linspace(0.0, 6.0, 400)
    ax.plot(x, np.exp(-x), color="tab:blue")
    ax.fill_between(x, np.exp(-x), alpha=0.15)
    ax.set_xlabel("t (units of 1/λ)")
    ax.set_ylabel("f(t, λ) / λ")
    ax.set_title("Figure 4.4: normalised exponential density (any λ)")
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out / "fig4_4_exponential_density.png", dpi=120))

    # Figure 4.8
    fig, ax = plt.subplots(figsize=(6, 4))
    x = np.linspace(0.0, 3.0, 600)
    ax.plot(x, derivative_numerator(x), color="tab:blue", label=r"$1 - (3+x)e^{-x} + (2+x)e^{-2x}$")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.plot([rho], [0.0], "o", color="red", label=f"root x = ρ = {rho:.4f}")
    ax.axvline(rho, color="red", ls="--", lw=0.8)
    ax.set_xlabel("x = λτ")
    ax.set_ylabel("numerator of Δ̄′ (eq. 4.5)")
    ax.set_title("Figure 4.8: the derivative's numerator vanishes at x = ρ")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    paths.append(save_figure(fig, out / "fig4_8_derivative_numerator.png", dpi=120))

    # closed form vs Monte Carlo
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, lam in enumerate(RATES):
        color = f"C{k}"
        tau = np.geomspace(0.08 / lam, 6.0 / lam, 300)
        ax.loglog(tau, expected_planning_error(tau, lam), color=color, lw=1, label=f"eq. 4.4, λ = {lam:g} /s")
        sel = [r for r in rows if r["rate"] == lam]
        ax.errorbar(
            [r["tau"] for r in sel],
            [r["mc_mean"] for r in sel],
            yerr=[1.96 * r["mc_stderr"] for r in sel],
            fmt="o",
            ms=3,
            color=color,
            capsize=2,
        )
        tstar = float(optimal_horizon(lam))
        ax.plot([tstar], [expected_planning_error(tstar, lam)], marker="v", color=color, ms=8, mec="k")
    ax.set_xlabel("planning horizon τ (s)")
    ax.set_ylabel("expected planning-time error Δ̄ (s)")
    ax.set_title("Closed form (lines) vs Monte Carlo (points, 95% CI); ▼ at τ = ρ/λ")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    paths.append(save_figure(fig, out / "fig_mc_vs_closed_form.png", dpi=120))
    return paths


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m studies.ch4_horizon", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help=f"{QUICK_SAMPLES} Monte Carlo samples per point (CI)")
    p.add_argument("--samples", type=int, default=None, help=f"samples per point (default {FULL_SAMPLES})")
    p.add_argument("--out", type=output_folder, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--no-plots", action="store_true", help="write results.json only")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address tcp://HOST:PORT (default: local)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes (default 1: inline)")
    return p


def main(argv: list[str] | None = None) -> dict:
    """Entry point: compute ρ, the Monte Carlo table and the figures; write ``results.json``; return it."""
    args = build_parser().parse_args(argv)
    samples = args.samples if args.samples is not None else (QUICK_SAMPLES if args.quick else FULL_SAMPLES)
    t0 = time.perf_counter()
    rho = optimal_horizon_factor()
    rows = mc_table(args.seed, samples, scheduler=args.scheduler, workers=args.workers)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figures = [] if args.no_plots else plot_all(rows, rho, out)
    results = {
        "study": "ch4_horizon",
        "rho": rho,
        "rho_seed": 1.1462,
        # Δ̄(ρ/λ, λ)·λ (dimensionless minimal error); equals ρ exactly
        "min_error_times_rate": float(expected_planning_error(rho, 1.0)),
        "derivative_at_optimum": float(expected_planning_error_derivative(rho, 1.0)),
        "samples": samples,
        "seed": args.seed,
        "mc_vs_closed_form": rows,
        "max_abs_rel_error": max(abs(r["rel_error"]) for r in rows),
        "max_abs_z": max(abs(r["z"]) for r in rows),
        "wall_time_s": time.perf_counter() - t0,
        "figures": [p.name for p in figures],
    }
    with open(out / "results.json", "w", encoding="utf-8") as f:
        json.dump(results, f, indent=2)
    print(
        f"rho={rho:.6f} samples={samples} max |rel err|={results['max_abs_rel_error']:.2e} "
        f"max |z|={results['max_abs_z']:.2f}"
    )
    return results
