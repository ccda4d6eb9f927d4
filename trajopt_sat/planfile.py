"""Plan files: the ``trajopt_sat.plan/1`` format in JSON and CSV (:func:`read_plan`, :func:`save_plan`)."""

from __future__ import annotations

import json
from pathlib import Path as FsPath

import numpy as np

from . import units
from .files import atomic_write_text
from .paths import Path, Plan

PLAN_FORMAT = "trajopt_sat.plan/1"


def plan_to_dict(plan: Plan, length_unit: str = "m") -> dict:
    """The JSON structure of a plan file (lengths in ``length_unit``); read back by :func:`plan_from_dict`."""
    f = units.length_factor(length_unit)
    return {
        "format": PLAN_FORMAT,
        "units": {"length": length_unit, "time": "s", "angle": "rad"},
        "uavs": [
            {
                "name": n,
                "t": p.times.tolist(),
                "x": (p.positions[:, 0] / f).tolist(),
                "y": (p.positions[:, 1] / f).tolist(),
                "heading": p.headings.tolist(),
            }
            for n, p in zip(plan.names, plan.paths)
        ],
    }


def save_plan(plan: Plan, path: str | FsPath, length_unit: str = "m") -> FsPath:
    """Write ``plan`` as JSON (``.json``) or CSV (``.csv``), atomically; see :func:`read_plan`."""
    path = FsPath(path)
    if path.suffix.lower() == ".csv":
        f = units.length_factor(length_unit)
        lines = [f"# {PLAN_FORMAT} length={length_unit} time=s angle=rad", "uav,t,x,y,heading"]
        for n, p in zip(plan.names, plan.paths):
            for t, (x, y), h in zip(p.times, p.positions, p.headings):
                lines.append(f"{n},{float(t)!r},{float(x) / f!r},{float(y) / f!r},{float(h)!r}")
        atomic_write_text(path, "\n".join(lines) + "\n")
    else:
        atomic_write_text(path, json.dumps(plan_to_dict(plan, length_unit)))
    return path


def _heading_from_xy(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    if x.size < 2:
        return np.zeros_like(x)
    d = np.arctan2(np.diff(y), np.diff(x))
    return np.unwrap(np.concatenate([d[:1], d]))


def plan_from_dict(data: dict, source: str = "<plan>") -> Plan:
    """Build a plan from the JSON structure written by :meth:`Plan.to_dict`."""
    if not isinstance(data, dict) or "uavs" not in data:
        raise ValueError(f"plan {source}: expected an object with a 'uavs' list")
    u = data.get("units", {}) or {}
    f = units.length_factor(u.get("length", "m"))
    tf = units.time_factor(u.get("time", "s"))
    paths, names = [], []
    for i, entry in enumerate(data["uavs"]):
        for key in ("t", "x", "y"):
            if key not in entry:
                raise ValueError(f"plan {source}: uavs[{i}] lacks the field {key!r}")
        try:
            t = np.asarray(entry["t"], dtype=float) * tf
            x = np.asarray(entry["x"], dtype=float) * f
            y = np.asarray(entry["y"], dtype=float) * f
        except (TypeError, ValueError) as exc:
            raise ValueError(f"plan {source}: uavs[{i}] has non-numeric samples: {exc}") from None
        h = np.asarray(entry["heading"], dtype=float) if "heading" in entry else _heading_from_xy(x, y)
        try:
            paths.append(Path(t, np.stack([x, y], axis=1), h))
        except ValueError as exc:
            raise ValueError(f"plan {source}: uavs[{i}]: {exc}") from None
        names.append(str(entry.get("name", f"uav{i + 1}")))
    return Plan(tuple(paths), tuple(names))


def read_plan(path: str | FsPath) -> Plan:
    """Read a plan file.

    JSON: ``{"format": "trajopt_sat.plan/1", "units": {"length": "m"|"km"|"nmi"|"mi"|"ft",
    "time": "s"|"min"|"h"}, "uavs": [{"name", "t", "x", "y", "heading"?}, ...]}``.
    CSV: header ``uav,t,x,y[,heading]`` (one row per UAV per sample), optional
    first comment line ``# trajopt_sat.plan/1 length=nmi time=s``. Missing
    headings are taken from the direction of travel. Raises ValueError naming
    the problem for an unreadable file.
    """
    path = FsPath(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"plan file {str(path)!r} cannot be read: {exc}") from None
    if path.suffix.lower() == ".csv":
        return _read_plan_csv(text, str(path))
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"plan file {str(path)!r} is not valid JSON: {exc}") from None
    return plan_from_dict(data, repr(str(path)))


def _read_plan_csv(text: str, source: str) -> Plan:
    length_unit, time_unit = "m", "s"
    rows = []
    header = None
    for ln, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            for tok in s[1:].split():
                if tok.startswith("length="):
                    length_unit = tok.split("=", 1)[1]
                elif tok.startswith("time="):
                    time_unit = tok.split("=", 1)[1]
            continue
        cells = [c.strip() for c in s.split(",")]
        if header is None:
            header = cells
            missing = {"uav", "t", "x", "y"} - set(header)
            if missing:
                raise ValueError(f"plan file {source!r}: CSV header lacks {sorted(missing)} (line {ln})")
            continue
        if len(cells) != len(header):
            raise ValueError(f"plan file {source!r}: line {ln} has {len(cells)} fields, header has {len(header)}")
        rows.append((ln, dict(zip(header, cells))))
    if header is None or not rows:
        raise ValueError(f"plan file {source!r}: no CSV rows")
    by_uav: dict[str, dict[str, list]] = {}
    for ln, r in rows:
        d = by_uav.setdefault(r["uav"], {"t": [], "x": [], "y": [], "heading": []})
        try:
            for key in ("t", "x", "y"):
                d[key].append(float(r[key]))
            if "heading" in r:
                d["heading"].append(float(r["heading"]))
        except ValueError:
            raise ValueError(f"plan file {source!r}: line {ln} has a non-numeric value") from None
    uavs = []
    for name, d in by_uav.items():
        e = {"name": name, "t": d["t"], "x": d["x"], "y": d["y"]}
        if d["heading"]:
            e["heading"] = d["heading"]
        uavs.append(e)
    return plan_from_dict({"units": {"length": length_unit, "time": time_unit}, "uavs": uavs}, repr(source))


__all__ = ["PLAN_FORMAT", "plan_from_dict", "plan_to_dict", "read_plan", "save_plan"]
