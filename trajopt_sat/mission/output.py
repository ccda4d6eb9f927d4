"""What a mission run writes: the event log, the flown plan, metrics and pictures.

Files in the output folder:

* ``events.jsonl`` -- one JSON object per line, in time order: ``start``,
  ``replan`` (window length, λ̂, the policy's τ and the clamping, planner
  status and score), ``detection``, ``threat_appears``, ``uav_lost``,
  ``planner_error`` (a planner raised: its type, message and the fallback
  flown), ``window_end``, ``end``. No wall-clock times: the same mission and seed give
  the same file byte for byte.
* ``flown_plan.json`` -- the flown paths (:meth:`trajopt_sat.paths.Plan.save`,
  the format ``trajopt-sat evaluate`` reads), in the scenario's length unit.
* ``tracks.json`` -- each track's estimated positions from its first
  detection on: ``{"format": "trajopt_sat.tracks/1", "units": {"length": "m",
  "time": "s"}, "tracks": [{"track", "target", "t", "x", "y"}, ...]}`` (metres
  from the map's lower-left corner, as the log's detections; ``target`` the
  true target's index the track follows). ``trajopt-sat export RUN_DIR
  --format html`` draws it (:mod:`trajopt_sat.webmap`).
* ``metrics.json`` -- G, G_s, detections, observations, losses, planner ``errors`` accumulated as
  flown; the evaluator's scores of the flown paths against the true targets;
  wall time and the real-time factor (mission time / wall time).
* ``map.png`` -- the map with the flown paths (solid), every planned window
  (dashed), the tracks' estimated positions and the true targets' end positions,
  axes in the mission's length unit, the legend beside the map.
* ``phi.png`` -- Φ_k = Σ_n tr(I_{n,k}) over time, replans marked.
* ``mission.gif`` -- an animation (at most ``frames`` frames, PillowWriter).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .loop import MissionResult, _r
from ..plotting import _pyplot, plot_world, save_figure
from ..units import length_factor
from ..files import atomic_write_text
from ..planfile import save_plan

_COLOURS = ("#d62728", "#1f77b4", "#ff7f0e", "#9467bd", "#17becf", "#e377c2")


def write_log(result: MissionResult, path: Path) -> Path:
    atomic_write_text(path, "".join(json.dumps(e, sort_keys=True) + "\n" for e in result.log))
    return path


def write_tracks(result: MissionResult, path: Path) -> Path:
    """``tracks.json``: each track's estimate history in metres (module docstring); deterministic text."""
    times = result.scenario.times
    tracks = []
    for j, (h, n) in enumerate(zip(result.tracks.history, result.tracks.ids)):
        tracks.append({"track": j, "target": int(n), "t": [_r(float(times[k])) for k, _, _ in h],
                       "x": [round(x, 3) for _, x, _ in h], "y": [round(y, 3) for _, _, y in h]})
    doc = {"format": "trajopt_sat.tracks/1", "units": {"length": "m", "time": "s"}, "tracks": tracks}
    atomic_write_text(path, json.dumps(doc, sort_keys=True) + "\n")
    return path


def _threats(ax, result: MissionResult, f: float) -> None:
    from matplotlib.patches import Circle

    for th in result.scenario.threats:
        pop = th.appears_at > 0
        ax.add_patch(Circle((th.position[0] / f, th.position[1] / f), th.radius / f, fill=False,
                            ec="magenta" if pop else "red", lw=1.2, ls="--"))


def plot_map(result: MissionResult, path: Path) -> Path:
    plt = _pyplot()
    sc = result.scenario
    unit = sc.length_unit
    f = length_factor(unit)
    fig, ax = plt.subplots(figsize=(7, 7))
    plot_world(sc.world, ax=ax, paths=[p.positions for p in result.flown.paths], unit=unit,
               title=f"{result.name}: flown (solid), planned (dashed), tracks (black)")
    _threats(ax, result, f)
    for _, alive, seg in result.segments:
        for i, u in enumerate(alive):
            ax.plot(seg[i, :, 0] / f, seg[i, :, 1] / f, color=_COLOURS[u % len(_COLOURS)], lw=0.7, ls="--",
                    alpha=0.5)
    for h in result.tracks.history:
        a = np.array([(x, y) for _, x, y in h])
        ax.plot(a[:, 0] / f, a[:, 1] / f, color="k", lw=0.8)
        ax.plot(a[-1, 0] / f, a[-1, 1] / f, "k+", ms=6)
    if result.truth.targets is not None:
        tp = result.truth.targets.positions[-1]
        ax.plot(tp[:, 0] / f, tp[:, 1] / f, "o", mfc="none", mec="0.3", ms=4)
    _legend_outside(ax, result)
    save_figure(fig, path, dpi=100, tight_bbox=True)
    return path


def _legend_outside(ax, result: MissionResult) -> None:
    """The map's legend (terrain, trails, paths) and the mission's marks, right of the axes (never over the map)."""
    from matplotlib.lines import Line2D

    old = ax.get_legend()
    handles = list(old.legend_handles) if old is not None else []
    labels = [t.get_text() for t in old.get_texts()] if old is not None else []
    if old is not None:
        old.remove()
    extra = [(Line2D([], [], color="0.3", ls="--", lw=0.7), "planned windows"),
             (Line2D([], [], color="k", lw=0.8, marker="+", ms=6), "tracks (+ last estimate)")]
    if result.truth.targets is not None:
        extra.append((Line2D([], [], ls="none", marker="o", mfc="none", mec="0.3", ms=4), "true targets at the end"))
    if result.scenario.threats:
        extra.append((Line2D([], [], color="red", ls="--", lw=1.2), "threat (magenta: pop-up)"))
    ax.legend(handles + [h for h, _ in extra], labels + [t for _, t in extra], loc="upper left",
              bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=7, framealpha=0.9)


def plot_phi(result: MissionResult, path: Path) -> Path:
    plt = _pyplot()
    t = result.scenario.times / 60.0
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(t, result.phi, lw=1.2, label="Φ_k (tracks)")
    if result.evaluation is not None and result.evaluation.phi is not None:
        ax.plot(t, result.evaluation.phi, lw=0.8, ls=":", color="k", label="evaluator (true targets)")
    for e in result.log:
        if e["type"] == "replan":
            ax.axvline(e["t"] / 60.0, color="0.7", lw=0.5)
    ax.set_xlabel("time (min)")
    ax.set_ylabel("Σ tr(I)  (1/m² + s²/m²)")
    ax.set_title(f"{result.name}: Φ_k over time (grey: replans)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    save_figure(fig, path, dpi=100, tight_bbox=True)
    return path


def animate(result: MissionResult, path: Path, *, frames: int = 60) -> Path:
    """A small GIF of the mission (≤ ``frames`` frames)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    plt = _pyplot()
    sc = result.scenario
    f = length_factor(sc.length_unit)
    K1 = sc.n_steps
    ks = np.unique(np.linspace(0, K1 - 1, max(2, min(frames, K1))).round().astype(int))
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    plot_world(sc.world, ax=ax, unit=sc.length_unit, title="")
    ax.get_legend().remove()
    _threats(ax, result, f)
    pos = result.flown.positions
    lines = [ax.plot([], [], color=_COLOURS[u % len(_COLOURS)], lw=1.4)[0] for u in range(pos.shape[0])]
    truth_pts, = ax.plot([], [], "o", mfc="none", mec="w", ms=3)
    track_pts, = ax.plot([], [], "k+", ms=6)
    title = ax.set_title("")
    ts = result.truth.targets

    def draw(k):
        for u, ln in enumerate(lines):
            ln.set_data(pos[u, :k + 1, 0] / f, pos[u, :k + 1, 1] / f)
        if ts is not None:
            truth_pts.set_data(ts.positions[k, :, 0] / f, ts.positions[k, :, 1] / f)
        est = [next(((x, y) for kk, x, y in reversed(h) if kk <= k), None) for h in result.tracks.history]
        est = np.array([e for e in est if e is not None]).reshape(-1, 2)
        track_pts.set_data(est[:, 0] / f, est[:, 1] / f)
        title.set_text(f"t = {sc.times[k] / 60:.0f} min, tracks {len(est)}")
        return [*lines, truth_pts, track_pts, title]

    anim = FuncAnimation(fig, draw, frames=list(ks), blit=False)
    anim.save(path, writer=PillowWriter(fps=6), dpi=60)
    plt.close(fig)
    return path


def write_outputs(result: MissionResult, out: Path, *, frames: int = 60) -> dict[str, Path]:
    """Write every output file into ``out`` (created); returns name -> path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "events": write_log(result, out / "events.jsonl"),
        "plan": save_plan(result.flown, out / "flown_plan.json", length_unit=result.scenario.length_unit),
        "tracks": write_tracks(result, out / "tracks.json"),
    }
    atomic_write_text(out / "metrics.json", json.dumps(result.metrics, indent=2, sort_keys=True))
    paths["metrics"] = out / "metrics.json"
    paths["map"] = plot_map(result, out / "map.png")
    paths["phi"] = plot_phi(result, out / "phi.png")
    if frames > 0:
        paths["animation"] = animate(result, out / "mission.gif", frames=frames)
    return paths
