"""Quick-look figures of worlds, altitude and densities (matplotlib).

``matplotlib.pyplot`` is imported inside the functions, so importing this
module is cheap and safe on headless machines; when no display is available
the non-interactive Agg back end is used. Every function draws into ``ax`` (a
new figure when omitted) and returns the axes.

Axes are labelled in the map's natural display unit: nautical miles for the
Chapter 3 map and statute miles for the park (``unit=None`` picks ``"mi"`` for
a world named ``"park"`` and ``"nmi"`` otherwise); any unit of
:data:`trajopt_sat.units.LENGTH_UNITS` may be given.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from .units import length_factor
from .world import Terrain, World

__all__ = ["TERRAIN_COLOURS", "default_unit", "plot_world", "plot_altitude", "plot_density", "save_figure"]

TERRAIN_COLOURS: dict[int, str] = {
    int(Terrain.MOUNTAIN): "#8c6d5a",  # only used in the legend: mountains are shaded by altitude
    int(Terrain.DESERT): "#e3cf9a",
    int(Terrain.FOREST): "#3f8a3a",
    int(Terrain.WATER): "#4a7fc1",
    int(Terrain.CAMPSITE): "#8b5a2b",
    int(Terrain.OPEN): "#b7d98b",
}
"""Display colour of each terrain code."""

_PATH_COLOURS = ("#d62728", "#1f77b4", "#ff7f0e", "#9467bd", "#17becf", "#e377c2")


def default_unit(world: World) -> str:
    """Display length unit of ``world``: ``"mi"`` for the park, ``"nmi"`` otherwise."""
    return "mi" if world.name == "park" else "nmi"


def _pyplot():
    import matplotlib

    if not os.environ.get("DISPLAY") and not os.environ.get("MPLBACKEND"):
        try:
            matplotlib.use("Agg")
        except Exception:  # noqa: BLE001 - a back end already in use is fine
            pass
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, *, dpi: int, tight_bbox: bool = False) -> Path:
    """Write ``fig`` to ``path`` and close it; returns the path.

    The figure is laid out tightly: ``fig.tight_layout()`` before saving, or
    with ``tight_bbox`` the saved area cropped to the drawing
    (``bbox_inches="tight"``) instead.
    """
    import matplotlib.pyplot as plt

    if tight_bbox:
        fig.savefig(path, dpi=dpi, bbox_inches="tight")
    else:
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def _axes(ax):
    if ax is not None:
        return ax
    plt = _pyplot()
    _, ax = plt.subplots(figsize=(7, 6.2))
    return ax


def _setup(ax, world: World, unit: str) -> tuple[float, list[float]]:
    f = length_factor(unit)
    extent = [0.0, world.width / f, 0.0, world.height / f]
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal")
    ax.set_xlabel(f"x ({unit})")
    ax.set_ylabel(f"y ({unit})")
    return f, extent


def _terrain_rgb(world: World) -> np.ndarray:
    from matplotlib import colormaps
    from matplotlib.colors import to_rgb

    rgb = np.zeros(world.shape + (3,))
    for code, colour in TERRAIN_COLOURS.items():
        rgb[world.terrain == code] = to_rgb(colour)
    mountain = world.terrain == int(Terrain.MOUNTAIN)
    if mountain.any():
        alt = world.altitude[mountain]
        lo, hi = float(alt.min()), float(alt.max())
        t = (alt - lo) / (hi - lo) if hi > lo else np.zeros_like(alt)
        # low valleys pale brown, peaks dark brown / grey
        rgb[mountain] = colormaps["copper_r"](0.15 + 0.75 * t)[:, :3]
    return rgb


def plot_world(
    world: World,
    ax=None,
    *,
    paths: Sequence[np.ndarray] | None = None,
    threats: np.ndarray | tuple[np.ndarray, float] | None = None,
    threat_radius: float | None = None,
    show_altitude: bool = False,
    unit: str | None = None,
    title: str | None = None,
    path_colours: Sequence[str] | None = None,
):
    """Terrain map with roads/trails and optional paths and threat circles.

    Parameters
    ----------
    world : the map.
    ax : matplotlib axes to draw into (a new figure when ``None``).
    paths : UAV paths, each an (M, 2) array of positions in metres; each is
        drawn in its own colour with a circle at its start.
    threats : threat centres, an (n, 2) array in metres, or a pair
        ``(centres, radius)``; the kill radius in metres may also be given
        as ``threat_radius`` (default 3 nmi, the seed's kill radius).
    show_altitude : overlay altitude contours.
    unit : display length unit (default :func:`default_unit`).
    title : axes title (default: the map name).
    path_colours : colours of the paths.
    """
    from matplotlib.patches import Circle, Patch

    unit = unit or default_unit(world)
    ax = _axes(ax)
    f, extent = _setup(ax, world, unit)
    ax.imshow(_terrain_rgb(world), origin="lower", extent=extent, interpolation="nearest")
    if show_altitude:
        cs = world.cell_size / f
        xs = (np.arange(world.shape[1]) + 0.5) * cs
        ys = (np.arange(world.shape[0]) + 0.5) * cs
        cont = ax.contour(xs, ys, world.altitude, levels=8, colors="k", linewidths=0.4, alpha=0.6)
        ax.clabel(cont, fmt="%.0f m", fontsize=6)
    for r, line in enumerate(world.roads):
        ax.plot(line[:, 0] / f, line[:, 1] / f, color="0.45", lw=1.3,
                label=("trails" if world.name == "park" else "roads") if r == 0 else None)
    if threats is not None:
        centres, radius = threats if isinstance(threats, tuple) else (threats, None)
        radius = threat_radius if radius is None else radius
        if radius is None:
            from .units import NMI

            radius = 3.0 * NMI
        centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        for m, c in enumerate(centres):
            ax.add_patch(Circle(tuple(c / f), radius / f, fill=False, ec="red", lw=1.4, ls="--",
                                label="threat" if m == 0 else None))
            ax.plot(*(c / f), marker="x", color="red", ms=6)
    colours = list(path_colours) if path_colours else list(_PATH_COLOURS)
    for p, path in enumerate(paths or ()):
        a = np.asarray(path, dtype=float)
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"paths[{p}] must have shape (M, 2), got {a.shape}")
        col = colours[p % len(colours)]
        ax.plot(a[:, 0] / f, a[:, 1] / f, color=col, lw=1.6, label=f"path {p + 1}")
        ax.plot(a[0, 0] / f, a[0, 1] / f, marker="o", ms=7, mec="k", mfc=col)
    present = [int(c) for c in np.unique(world.terrain)]
    handles = [Patch(color=TERRAIN_COLOURS[c], label=Terrain(c).name.lower()) for c in present]
    h2, l2 = ax.get_legend_handles_labels()
    ax.legend(handles=handles + h2, loc="upper right", fontsize=7, framealpha=0.85)
    ax.set_title(title if title is not None else f"{world.name} terrain")
    return ax


def plot_altitude(world: World, ax=None, *, unit: str | None = None, alt_unit: str = "ft",
                  title: str | None = None):
    """Altitude raster with a colour bar (``alt_unit`` ``"ft"`` or ``"m"``)."""
    unit = unit or default_unit(world)
    ax = _axes(ax)
    _, extent = _setup(ax, world, unit)
    g = length_factor(alt_unit)
    im = ax.imshow(world.altitude / g, origin="lower", extent=extent, cmap="terrain", interpolation="nearest")
    ax.figure.colorbar(im, ax=ax, label=f"altitude ({alt_unit})", shrink=0.85)
    ax.set_title(title if title is not None else f"{world.name} altitude")
    return ax


def plot_density(world: World, density: np.ndarray, ax=None, *, unit: str | None = None,
                 title: str | None = None, show_roads: bool = True):
    """A per-cell density raster of shape ``world.shape`` (e.g. a target prior)."""
    d = np.asarray(density, dtype=float)
    if d.shape != world.shape:
        raise ValueError(f"density has shape {d.shape}, the world has shape {world.shape}: they must match")
    unit = unit or default_unit(world)
    ax = _axes(ax)
    f, extent = _setup(ax, world, unit)
    im = ax.imshow(d, origin="lower", extent=extent, cmap="viridis", interpolation="nearest")
    ax.figure.colorbar(im, ax=ax, label="density per cell", shrink=0.85)
    if show_roads:
        for line in world.roads:
            ax.plot(line[:, 0] / f, line[:, 1] / f, color="w", lw=0.5, alpha=0.6)
    ax.set_title(title if title is not None else f"{world.name} density")
    return ax
