"""Figures 3.7-3.15 of the seed for this study (PNG files in the output folder)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from trajopt_sat import units
from trajopt_sat.plotting import plot_altitude, plot_density, plot_world, save_figure
from trajopt_sat.paths import Plan
from trajopt_sat.scenario import builtin_scenario


def _plt():
    import matplotlib

    if not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def sigma_figure(scenario, path: Path) -> Path:
    """Figure 3.10: sigma_v per axis vs the height above the target (``CameraSensor.sigma``), in feet."""
    plt = _plt()
    alt = float(scenario.team.altitudes.max())
    terrain = scenario.world.altitude
    lo, hi = alt - float(terrain.max()), alt - float(terrain.min())
    dalt = np.linspace(0.0, max(hi * 1.1, 1.0), 200)
    sig = scenario.sensor.sigma(dalt)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(dalt / units.FT, sig / units.FT, color="k")
    ax.axvspan(lo / units.FT, hi / units.FT, color="0.85", label="range of Δalt over the map")
    ax.set_xlabel("Δalt (ft)")
    ax.set_ylabel("σ_v per axis (ft)")
    ax.set_title("Measurement noise vs Δalt")
    ax.legend(loc="upper left", fontsize=8)
    save_figure(fig, path, dpi=110)
    return path


def write_figures(out: Path, plans: Mapping[str, Plan], sets: Mapping, cfg) -> list[Path]:
    """The map, altitude, prior and sigma_v figures and one map per path set (threats drawn on threat sets)."""
    _plt()  # the Agg back end unless MPLBACKEND says otherwise
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    sc = builtin_scenario("ch3", samples_per_hour=float(cfg.eval_rate), duration_h=float(cfg.duration_h))
    sct = builtin_scenario("ch3-threats", samples_per_hour=float(cfg.eval_rate), duration_h=float(cfg.duration_h))
    world = sc.world
    written = []

    def save(ax, name):
        written.append(save_figure(ax.figure, fig_dir / f"{name}.png", dpi=110))

    save(plot_world(world, title="Terrain of the search region (Fig. 3.7)"), "fig_3_7_terrain")
    save(plot_altitude(world, alt_unit="ft", title="Altitude, ft (Fig. 3.8)"), "fig_3_8_altitude")
    save(plot_density(world, sc.density(), title="Prior density of a target's location (Fig. 3.9)"),
         "fig_3_9_prior")
    written.append(sigma_figure(sc, fig_dir / "fig_3_10_sigma.png"))
    centres = np.array([t.position for t in sct.threats])
    radius = sct.threats[0].radius if sct.threats else None
    for key, plan in plans.items():
        ps = sets[key]
        threats = (centres, radius) if ps.scenario == "ch3-threats" else None
        ax = plot_world(world, paths=[p.positions for p in plan.paths], threats=threats,
                        title=f"{ps.label}")
        save(ax, f"{ps.figure}_{key}")
    return written
