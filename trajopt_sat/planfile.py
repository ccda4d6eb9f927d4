"""Plan files: the ``trajopt_sat.plan/1`` format in JSON and CSV (:func:`read_plan`, :func:`save_plan`)."""

from __future__ import annotations

import json
from pathlib import Path as FsPath

import numpy as np

from . import units
from .files import atomic_write_text
from .paths import Path, Plan
from .repair import Track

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


def headings_from_positions(xy: np.ndarray, start_heading: float | None = None) -> np.ndarray:
    """Headings (rad) of a constant-speed path flown as constant-rate arcs through the samples ``xy`` (K, 2).

    On such an arc the chord from sample k to k+1 points along the mean of
    the two headings, :math:`c_k = (\\psi_k + \\psi_{k+1})/2`, so
    :math:`\\psi_{k+1} = 2 c_k - \\psi_k` is exact once :math:`\\psi_0` is
    known: ``start_heading`` (the vehicle's, when the caller knows it), else
    the median over consecutive steps of the :math:`\\psi_0` for which the
    two steps turn at the same rate (exact when most consecutive steps do:
    straight legs and steady turns; a wrong :math:`\\psi_0` would make every
    other step turn the other way). A path of one step is straight.
    """
    xy = np.asarray(xy, dtype=float)
    K = xy.shape[0]
    if K < 2:
        return np.zeros(K) if start_heading is None else np.full(K, float(start_heading))
    d = np.diff(xy, axis=0)
    c = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    if start_heading is not None:
        psi0 = float(start_heading)
        psi0 = c[0] + (psi0 - c[0] + np.pi) % (2 * np.pi) - np.pi  # the branch nearest the first chord
    elif K == 2:
        psi0 = c[0]
    else:
        g = np.empty(K)  # the headings for psi_0 = 0: psi_k = (-1)^k psi_0 + g_k
        g[0] = 0.0
        for k in range(K - 1):
            g[k + 1] = 2.0 * c[k] - g[k]
        dg = np.diff(g)
        sign = np.where(np.arange(K - 2) % 2 == 0, 1.0, -1.0)
        psi0 = float(np.median(sign * (dg[:-1] - dg[1:]) / 4.0))
    h = np.empty(K)
    h[0] = psi0
    for k in range(K - 1):
        h[k + 1] = 2.0 * c[k] - h[k]
    return h


_UNIT_KEYS = {"length": units.LENGTH_UNITS, "time": units.TIME_UNITS, "angle": {"rad": 1.0, "deg": units.DEG}}


def _numbers(entry: dict, key: str, i: int, source: str) -> np.ndarray:
    v = entry[key]
    if not isinstance(v, (list, tuple)) or not v:
        raise ValueError(f"plan {source}: uavs[{i}].{key} must be a non-empty list of numbers, "
                         f"got {type(v).__name__}")
    for j, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ValueError(f"plan {source}: uavs[{i}].{key}[{j}] must be a number, got {x!r}")
    a = np.asarray(v, dtype=float)
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"plan {source}: uavs[{i}].{key}[{int(bad[0])}] is {float(a[bad[0]])!r}: values must be finite")
    return a


def tracks_from_dict(data: dict, source: str = "<plan>") -> tuple[tuple[Track, ...], str]:
    """The samples of the JSON structure of a plan file, checked field by field, in SI units.

    Returns the tracks (one per UAV, headings None where the file gives
    none) and the file's length unit. See :func:`plan_from_dict` for the
    fields; any problem raises ValueError naming the field and the value.
    """
    if not isinstance(data, dict):
        raise ValueError(f"plan {source}: expected a JSON object with a 'uavs' list, got {type(data).__name__}")
    fmt = data.get("format", PLAN_FORMAT)
    if fmt != PLAN_FORMAT:
        raise ValueError(f"plan {source}: format {fmt!r} is not {PLAN_FORMAT!r}")
    u = data.get("units", {})
    if u is None:
        u = {}
    if not isinstance(u, dict):
        raise ValueError(f"plan {source}: units must be an object like {{\"length\": \"m\", \"time\": \"s\", "
                         f"\"angle\": \"rad\"}}, got {u!r}")
    for k, v in u.items():
        if k not in _UNIT_KEYS:
            raise ValueError(f"plan {source}: units.{k}: unknown unit kind; known: {sorted(_UNIT_KEYS)}")
        if v not in _UNIT_KEYS[k]:
            raise ValueError(f"plan {source}: units.{k} = {v!r}; one of {sorted(_UNIT_KEYS[k])}")
    f = units.length_factor(u.get("length", "m"))
    tf = units.time_factor(u.get("time", "s"))
    af = _UNIT_KEYS["angle"][u.get("angle", "rad")]
    uavs = data.get("uavs")
    if not isinstance(uavs, list) or not uavs:
        raise ValueError(f"plan {source}: uavs must be a non-empty list of objects, got {uavs!r}"[:300])
    return tuple(_track(entry, i, source, f, tf, af) for i, entry in enumerate(uavs)), u.get("length", "m")


def _track(entry, i: int, source: str, f: float, tf: float, af: float) -> Track:
    """``uavs[i]`` of a plan file as a :class:`~trajopt_sat.repair.Track` (SI units)."""
    if not isinstance(entry, dict):
        raise ValueError(f"plan {source}: uavs[{i}] must be an object with t, x, y, got {entry!r}"[:300])
    for key in ("t", "x", "y"):
        if key not in entry:
            raise ValueError(f"plan {source}: uavs[{i}] lacks the field {key!r}")
    t = _numbers(entry, "t", i, source) * tf
    x = _numbers(entry, "x", i, source) * f
    y = _numbers(entry, "y", i, source) * f
    if not (t.size == x.size == y.size):
        raise ValueError(f"plan {source}: uavs[{i}] has {t.size} times, {x.size} x and {y.size} y: "
                         "they must match")
    h = None
    if "heading" in entry and entry["heading"] is not None:
        h = _numbers(entry, "heading", i, source) * af
        if h.size != t.size:
            raise ValueError(f"plan {source}: uavs[{i}] has {h.size} headings for {t.size} samples")
    name = entry.get("name", f"uav{i + 1}")
    if not isinstance(name, str) or not name:
        raise ValueError(f"plan {source}: uavs[{i}].name must be a non-empty string, got {name!r}")
    return Track(name, t, np.stack([x, y], axis=1), h)


def plan_from_dict(data: dict, source: str = "<plan>", *, start_headings=None) -> Plan:
    """Build a plan from the JSON structure written by :func:`plan_to_dict`, checking every field.

    ``format`` (optional) must be ``trajopt_sat.plan/1``; ``units``
    (optional) a table of ``length`` (m, km, nmi, mi, ft), ``time`` (s, min,
    h), ``angle`` (rad, deg); ``uavs`` a non-empty list of objects with
    ``t``, ``x``, ``y`` (equal-length lists of finite numbers), optional
    ``heading`` (same length; missing: :func:`headings_from_positions`, from
    ``start_headings[i]`` when given) and ``name``. Any other problem raises
    ValueError naming the field and the value.
    """
    tracks, _ = tracks_from_dict(data, source)
    if start_headings is not None and len(start_headings) != len(tracks):
        start_headings = None
    paths = []
    for i, tr in enumerate(tracks):
        h = tr.headings
        if h is None:
            h = headings_from_positions(tr.positions, None if start_headings is None else start_headings[i])
        try:
            paths.append(Path(tr.times, tr.positions, h))
        except ValueError as exc:
            raise ValueError(f"plan {source}: uavs[{i}]: {exc}") from None
    try:
        return Plan(tuple(paths), tuple(tr.name for tr in tracks))
    except ValueError as exc:
        raise ValueError(f"plan {source}: {exc}") from None


def load_plan_data(path: str | FsPath) -> tuple[dict, str]:
    """The JSON structure of a plan file (a CSV file's rows turned into it) and the name errors cite."""
    path = FsPath(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"plan file {str(path)!r} cannot be read: {exc}") from None
    if path.suffix.lower() == ".csv":
        return _csv_to_dict(text, str(path)), repr(str(path))
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"plan file {str(path)!r} is not valid JSON: {exc}") from None
    return data, repr(str(path))


def read_plan(path: str | FsPath, *, start_headings=None, repair=None, max_move: float | None = None) -> Plan:
    """Read a plan file; with ``repair`` (a scenario), the flyable plan nearest to its samples.

    JSON: ``{"format": "trajopt_sat.plan/1", "units": {"length": "m"|"km"|"nmi"|"mi"|"ft",
    "time": "s"|"min"|"h"}, "uavs": [{"name", "t", "x", "y", "heading"?}, ...]}``.
    CSV: header ``uav,t,x,y[,heading]`` (one row per UAV per sample), optional
    first comment line ``# trajopt_sat.plan/1 length=nmi time=s angle=rad``.
    Missing headings are reconstructed from the arcs between the samples
    (:func:`headings_from_positions`; ``start_headings``: the vehicles' start
    headings, which make it exact). Raises ValueError naming the file, the
    field and the value for anything else.

    repair : a :class:`~trajopt_sat.scenario.Scenario` whose time grid the
        samples lie on (a track, or waypoints at some of its times): the
        samples are moved onto constant-speed, constant-turn-rate arcs from
        the scenario's start states, as little as possible (least squares),
        inside its region and clear of its threats; headings in the file are
        ignored. See :func:`repair_plan_file` (the largest move per vehicle)
        and :func:`trajopt_sat.repair.repair_tracks` (``max_move``, the
        errors).
    """
    if repair is not None:
        return repair_plan_file(path, repair, max_move=max_move).plan
    data, source = load_plan_data(path)
    return plan_from_dict(data, source, start_headings=start_headings)


def repair_plan_file(path: str | FsPath, scenario, *, max_move: float | None = None, repairer: str = "nlp"):
    """Read a plan file and repair it on ``scenario`` (:func:`trajopt_sat.repair.repair_tracks`).

    Returns the :class:`~trajopt_sat.repair.RepairResult`: the flyable plan,
    the largest move per vehicle and where, and the file's length unit.
    """
    from .repair import repair_tracks

    data, source = load_plan_data(path)
    tracks, length_unit = tracks_from_dict(data, source)
    return repair_tracks(tracks, scenario, max_move=max_move, repairer=repairer, source=source,
                         length_unit=length_unit)


def _csv_to_dict(text: str, source: str) -> dict:
    """The rows of a CSV plan file as the JSON structure of :func:`plan_from_dict`."""
    length_unit, time_unit, angle_unit = "m", "s", "rad"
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
                elif tok.startswith("angle="):
                    angle_unit = tok.split("=", 1)[1]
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
            if len(d["heading"]) != len(d["t"]):
                raise ValueError(f"plan file {source!r}: uav {name!r} has a heading on {len(d['heading'])} of its "
                                 f"{len(d['t'])} rows: give it on every row or on none")
            e["heading"] = d["heading"]
        uavs.append(e)
    return {"units": {"length": length_unit, "time": time_unit, "angle": angle_unit}, "uavs": uavs}


__all__ = ["PLAN_FORMAT", "headings_from_positions", "load_plan_data", "plan_from_dict", "plan_to_dict", "read_plan",
           "repair_plan_file", "save_plan", "tracks_from_dict"]
