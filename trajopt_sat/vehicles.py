"""Vehicles and paths: Dubins-like kinematics (constant speed, bounded turn rate).

A path is sampled on a uniform time grid ``t_k = t_0 + k*dt``. Between two
samples the vehicle flies a circular arc at constant speed ``v`` with a
constant turn rate ``omega_k = (psi_{k+1} - psi_k)/dt``, so a path is fully
determined by its start position and its heading sequence, and positions are
integrated exactly::

    p_{k+1} = p_k + v*dt * sinc(dpsi/2) * (cos(psi_k + dpsi/2), sin(psi_k + dpsi/2))

with ``dpsi = psi_{k+1} - psi_k`` and ``sinc(x) = sin(x)/x``. A path is
*flyable* when every ``|omega_k| <= omega_max``, consecutive positions obey
the arc relation above (constant speed), every sample lies in the region and
the path starts at the vehicle's start state. Headings are radians from the
x axis (east), counter-clockwise; they are stored unwrapped.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Iterable, Sequence

import numpy as np

from . import units


def _finite_positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


@dataclass(frozen=True)
class Vehicle:
    """A fixed-wing UAV (immutable).

    speed : m/s (constant); max_turn_rate : rad/s; altitude : m above sea
    level (constant); start : (x, y) m; heading : rad.
    """

    name: str
    speed: float
    max_turn_rate: float
    altitude: float
    start: tuple[float, float]
    heading: float = math.pi / 2

    def __post_init__(self) -> None:
        _finite_positive(f"vehicle {self.name!r} speed", self.speed)
        _finite_positive(f"vehicle {self.name!r} max_turn_rate", self.max_turn_rate)
        if not math.isfinite(float(self.altitude)):
            raise ValueError(f"vehicle {self.name!r} altitude must be finite, got {self.altitude!r}")
        s = tuple(float(c) for c in self.start)
        if len(s) != 2 or not all(math.isfinite(c) for c in s):
            raise ValueError(f"vehicle {self.name!r} start must be two finite coordinates, got {self.start!r}")
        if not math.isfinite(float(self.heading)):
            raise ValueError(f"vehicle {self.name!r} heading must be finite, got {self.heading!r}")
        object.__setattr__(self, "start", s)

    @property
    def turn_radius(self) -> float:
        """Minimum turn radius v / omega_max, metres."""
        return self.speed / self.max_turn_rate

    def check_start(self, bounds: tuple[float, float, float, float]) -> None:
        xmin, xmax, ymin, ymax = bounds
        x, y = self.start
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise ValueError(
                f"vehicle {self.name!r} start {self.start!r} m is outside the region "
                f"[{xmin}, {xmax}] x [{ymin}, {ymax}] m"
            )


def wrap_angle(a):
    """Wrap angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2 * np.pi)


def integrate_headings(start: np.ndarray, headings: np.ndarray, speed, dt: float) -> np.ndarray:
    """Exact positions of constant-speed arcs between heading samples.

    start : (..., 2) m; headings : (..., K) rad (``headings[..., 0]`` is the
    heading at the start); speed : m/s, scalar or broadcastable to ``(...)``.
    Returns (..., K, 2) positions, ``[..., 0, :] == start``.
    """
    h = np.asarray(headings, dtype=float)
    start = np.asarray(start, dtype=float)
    dpsi = np.diff(h, axis=-1)
    mid = h[..., :-1] + 0.5 * dpsi
    step = np.asarray(speed, dtype=float)[..., None] * dt * np.sinc(dpsi / (2 * np.pi))
    dx = step * np.cos(mid)
    dy = step * np.sin(mid)
    out = np.empty(h.shape + (2,))
    out[..., 0, 0] = start[..., 0]
    out[..., 0, 1] = start[..., 1]
    out[..., 1:, 0] = start[..., 0, None] + np.cumsum(dx, axis=-1)
    out[..., 1:, 1] = start[..., 1, None] + np.cumsum(dy, axis=-1)
    return out


@dataclass(frozen=True, eq=False)
class Path:
    """One vehicle's path on a uniform time grid (immutable).

    times : (K,) s, uniform spacing ``dt``; positions : (K, 2) m;
    headings : (K,) rad.
    """

    times: np.ndarray
    positions: np.ndarray
    headings: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        p = np.asarray(self.positions, dtype=float)
        h = np.asarray(self.headings, dtype=float)
        if t.ndim != 1 or t.size < 2:
            raise ValueError(f"path times must be a 1-D array of at least 2 samples, got shape {t.shape}")
        if p.shape != (t.size, 2):
            raise ValueError(f"path positions must have shape ({t.size}, 2), got {p.shape}")
        if h.shape != t.shape:
            raise ValueError(f"path headings must have shape {t.shape}, got {h.shape}")
        for name, a in (("times", t), ("positions", p), ("headings", h)):
            bad = ~np.isfinite(a)
            if bad.any():
                idx = np.argwhere(bad)[0]
                raise ValueError(f"path {name} contains a non-finite value {a[tuple(idx)]!r} at index {tuple(int(i) for i in idx)}")
        d = np.diff(t)
        if np.any(d <= 0) or not np.allclose(d, d[0], rtol=1e-9, atol=1e-9):
            raise ValueError("path times must be strictly increasing with a uniform spacing")
        for a in (t, p, h):
            a.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "headings", h)

    @property
    def dt(self) -> float:
        return float(self.times[1] - self.times[0])

    def __len__(self) -> int:
        return int(self.times.size)

    @classmethod
    def from_headings(cls, vehicle: Vehicle, headings: np.ndarray, dt: float, t0: float = 0.0,
                      start: Sequence[float] | None = None) -> "Path":
        """The exact path of ``vehicle`` flying the heading sequence (from its start state)."""
        h = np.asarray(headings, dtype=float)
        s = np.asarray(vehicle.start if start is None else start, dtype=float)
        pos = integrate_headings(s, h, vehicle.speed, dt)
        return cls(times=t0 + dt * np.arange(h.size), positions=pos, headings=h)


@dataclass(frozen=True)
class Violation:
    """One broken limit: which vehicle, which limit, where (sample index), by how much."""

    vehicle: str
    limit: str  # "speed" | "turn_rate" | "region" | "start" | "grid"
    index: int
    value: float
    bound: float

    def __str__(self) -> str:
        return f"{self.vehicle}: {self.limit} at sample {self.index}: {self.value:.6g} (limit {self.bound:.6g})"


@dataclass(frozen=True)
class Feasibility:
    """Result of a feasibility check; ``ok`` when there is no violation."""

    violations: tuple[Violation, ...]

    @property
    def ok(self) -> bool:
        return not self.violations

    def __bool__(self) -> bool:
        return self.ok

    def summary(self, limit: int = 5) -> str:
        if self.ok:
            return "flyable"
        head = "; ".join(str(v) for v in self.violations[:limit])
        more = len(self.violations) - limit
        return head + (f"; and {more} more" if more > 0 else "")


def check_path(path: Path, vehicle: Vehicle, bounds: tuple[float, float, float, float] | None = None,
               *, tol: float = 1e-6, check_start: bool = True) -> Feasibility:
    """Which limits ``path`` breaks for ``vehicle``.

    Speed: every step's displacement must equal the constant-speed arc between
    its headings (relative tolerance ``tol`` of ``v*dt``). Turn rate:
    ``|dpsi|/dt <= omega_max*(1+tol)``. Region: every sample inside
    ``bounds`` (to ``tol*v*dt`` metres). Start: the first sample equals the
    vehicle's start position (and heading) when ``check_start``.
    """
    out: list[Violation] = []
    name = vehicle.name
    dt = path.dt
    v = vehicle.speed
    h = path.headings
    p = path.positions
    dpsi = np.diff(h)
    rate = np.abs(dpsi) / dt
    lim = vehicle.max_turn_rate * (1 + tol)
    for k in np.flatnonzero(rate > lim):
        out.append(Violation(name, "turn_rate", int(k), float(rate[k]), vehicle.max_turn_rate))
    expected = integrate_headings(p[:-1], np.stack([h[:-1], h[1:]], axis=-1), v, dt)[:, 1, :]
    err = np.hypot(*(expected - p[1:]).T)
    scale = v * dt
    for k in np.flatnonzero(err > tol * scale):
        step = float(np.hypot(*(p[k + 1] - p[k])))
        out.append(Violation(name, "speed", int(k), step / dt, v))
    if bounds is not None:
        xmin, xmax, ymin, ymax = bounds
        m = tol * scale
        outside = (p[:, 0] < xmin - m) | (p[:, 0] > xmax + m) | (p[:, 1] < ymin - m) | (p[:, 1] > ymax + m)
        for k in np.flatnonzero(outside):
            out.append(Violation(name, "region", int(k), float(p[k, 0]), float(p[k, 1])))
    if check_start:
        d0 = float(np.hypot(*(p[0] - np.asarray(vehicle.start))))
        if d0 > tol * scale:
            out.append(Violation(name, "start", 0, d0, 0.0))
        dh = abs(float(wrap_angle(h[0] - vehicle.heading)))
        if dh > 1e-6:
            out.append(Violation(name, "start_heading", 0, float(h[0]), float(vehicle.heading)))
    return Feasibility(tuple(out))


@dataclass(frozen=True, eq=False)
class Plan:
    """A team plan: one :class:`Path` per vehicle, all on the same time grid."""

    paths: tuple[Path, ...]
    names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        paths = tuple(self.paths)
        if not paths:
            raise ValueError("a plan needs at least one path")
        names = tuple(self.names) if self.names else tuple(f"uav{i + 1}" for i in range(len(paths)))
        if len(names) != len(paths):
            raise ValueError(f"plan has {len(paths)} paths but {len(names)} names")
        t0 = paths[0].times
        for i, p in enumerate(paths[1:], 1):
            if p.times.shape != t0.shape or not np.allclose(p.times, t0, atol=1e-6):
                raise ValueError(f"path {names[i]!r} is not on the same time grid as path {names[0]!r}")
        object.__setattr__(self, "paths", paths)
        object.__setattr__(self, "names", names)

    @property
    def times(self) -> np.ndarray:
        return self.paths[0].times

    @property
    def dt(self) -> float:
        return self.paths[0].dt

    @property
    def positions(self) -> np.ndarray:
        """(U, K, 2) positions, metres."""
        return np.stack([p.positions for p in self.paths])

    @property
    def headings(self) -> np.ndarray:
        """(U, K) headings, rad."""
        return np.stack([p.headings for p in self.paths])

    def __len__(self) -> int:
        return len(self.paths)

    @classmethod
    def from_headings(cls, vehicles: Sequence[Vehicle], headings: np.ndarray, dt: float,
                      t0: float = 0.0, starts: np.ndarray | None = None) -> "Plan":
        """Exact plan of a team flying heading sequences ``(U, K)``."""
        h = np.asarray(headings, dtype=float)
        if h.ndim != 2 or h.shape[0] != len(vehicles):
            raise ValueError(f"headings must have shape ({len(vehicles)}, K), got {h.shape}")
        paths = tuple(
            Path.from_headings(v, h[u], dt, t0, None if starts is None else starts[u])
            for u, v in enumerate(vehicles)
        )
        return cls(paths, tuple(v.name for v in vehicles))

    # ------------------------------------------------------------------ files
    def to_dict(self, length_unit: str = "m") -> dict:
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
                for n, p in zip(self.names, self.paths)
            ],
        }

    def save(self, path: str | FsPath, length_unit: str = "m") -> FsPath:
        """Write the plan as JSON (``.json``) or CSV (``.csv``); see :func:`read_plan`."""
        path = FsPath(path)
        if path.suffix.lower() == ".csv":
            f = units.length_factor(length_unit)
            lines = [f"# {PLAN_FORMAT} length={length_unit} time=s angle=rad", "uav,t,x,y,heading"]
            for n, p in zip(self.names, self.paths):
                for t, (x, y), h in zip(p.times, p.positions, p.headings):
                    lines.append(f"{n},{float(t)!r},{float(x) / f!r},{float(y) / f!r},{float(h)!r}")
            path.write_text("\n".join(lines) + "\n")
        else:
            path.write_text(json.dumps(self.to_dict(length_unit)))
        return path


PLAN_FORMAT = "trajopt_sat.plan/1"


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


# ---------------------------------------------------------------------------
# Steering: the fast geometric repair used by patterns and PSO


def _steer_step(x, y, psi, desired, *, v, R, dmax, dt, bounds):
    """One flyable step toward heading ``desired``: the turn clipped to ``dmax``,
    an exact arc of length ``v*dt``, and a turn back toward the region's
    centre instead when the look-ahead point (one turn radius and one step
    ahead) is within a turn radius of the edge. Works on scalars and arrays.
    Returns the new ``x, y, psi``.
    """
    xmin, xmax, ymin, ymax = bounds
    lx = x + (R + v * dt) * np.cos(psi)
    ly = y + (R + v * dt) * np.sin(psi)
    near = (lx < xmin + R) | (lx > xmax - R) | (ly < ymin + R) | (ly > ymax - R)
    if np.any(near):
        desired = np.where(near, np.arctan2(0.5 * (ymin + ymax) - y, 0.5 * (xmin + xmax) - x), desired)
    turn = np.clip(wrap_angle(desired - psi), -dmax, dmax)
    mid = psi + 0.5 * turn
    s = v * dt * np.sinc(turn / (2 * np.pi))
    return x + s * np.cos(mid), y + s * np.sin(mid), psi + turn


def steer_to_waypoints(
    start: np.ndarray,
    heading0: np.ndarray,
    waypoints: np.ndarray,
    wp_steps: np.ndarray,
    n_steps: int,
    *,
    speed: np.ndarray | float,
    max_turn_rate: np.ndarray | float,
    dt: float,
    bounds: tuple[float, float, float, float],
    margin: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fly a batch of vehicles through time-stamped waypoints, flyably.

    A vectorised pursuit controller: at every step each vehicle turns toward
    the waypoint it is due at next (``waypoints[..., j, :]`` is due at step
    ``wp_steps[j]``), with the turn clipped to ``max_turn_rate*dt``; near the
    region's edge it turns back inward, so every sample stays inside
    ``bounds``. The result is flyable by construction.

    start : (B, 2) m; heading0 : (B,) rad; waypoints : (B, J, 2) m;
    wp_steps : (J,) increasing step indices in 1..n_steps-1;
    speed, max_turn_rate : scalar or (B,). Returns headings (B, n_steps) and
    positions (B, n_steps, 2).
    """
    start = np.asarray(start, dtype=float)
    B = start.shape[0]
    wps = np.asarray(waypoints, dtype=float)
    steps = np.asarray(wp_steps, dtype=np.int64)
    v = np.broadcast_to(np.asarray(speed, dtype=float), (B,))
    wmax = np.broadcast_to(np.asarray(max_turn_rate, dtype=float), (B,))
    dmax = wmax * dt
    R = v / wmax
    if margin is None:
        margin_b = 1.05 * R + v * dt
    else:
        margin_b = np.broadcast_to(np.asarray(margin, dtype=float), (B,))
    xmin, xmax, ymin, ymax = bounds
    # index of the waypoint due at or after each step
    due = np.searchsorted(steps, np.arange(n_steps), side="left")
    due = np.minimum(due, len(steps) - 1)
    H = np.empty((B, n_steps))
    P = np.empty((B, n_steps, 2))
    psi = np.asarray(heading0, dtype=float).copy()
    x = start[:, 0].copy()
    y = start[:, 1].copy()
    H[:, 0] = psi
    P[:, 0, 0] = x
    P[:, 0, 1] = y
    ar = np.arange(B)
    for k in range(1, n_steps):
        j = due[k]
        tx = wps[ar, j, 0]
        ty = wps[ar, j, 1]
        # keep waypoints inside the safe box so pursuit never aims outside
        tx = np.clip(tx, xmin + margin_b, xmax - margin_b)
        ty = np.clip(ty, ymin + margin_b, ymax - margin_b)
        desired = np.arctan2(ty - y, tx - x)
        x, y, psi = _steer_step(x, y, psi, desired, v=v, R=R, dmax=dmax, dt=dt, bounds=bounds)
        H[:, k] = psi
        P[:, k, 0] = x
        P[:, k, 1] = y
    return H, P


def resample_path(path: Path, vehicle: Vehicle, factor_num: int, factor_den: int = 1) -> Path:
    """Resample a flyable path to ``factor_num/factor_den`` times its sample rate.

    Upsampling by an integer factor ``m`` (``factor_den == 1``) is exact: the
    arcs between samples are evaluated at the finer times. Downsampling by an
    integer factor ``m`` (``factor_num == 1``) keeps every m-th heading and
    re-integrates the arcs from the start: the average turn rate over a coarse
    interval is within the limit, so the result is flyable; positions move by
    at most the difference between one coarse arc and the fine arcs it
    replaces. Other ratios go through an upsample then a downsample.
    """
    if factor_num < 1 or factor_den < 1:
        raise ValueError(f"resampling factors must be positive integers, got {factor_num}/{factor_den}")
    g = math.gcd(factor_num, factor_den)
    up, down = factor_num // g, factor_den // g
    dt = path.dt
    h = path.headings
    if up > 1:
        frac = np.arange(up) / up
        dpsi = np.diff(h)
        fine = (h[:-1, None] + dpsi[:, None] * frac[None, :]).ravel()
        fine = np.concatenate([fine, h[-1:]])
        fdt = dt / up
        pos = integrate_headings(path.positions[0], fine, vehicle.speed, fdt)
        path = Path(path.times[0] + fdt * np.arange(fine.size), pos, fine)
        dt, h = fdt, fine
    if down > 1:
        coarse = h[::down]
        cdt = dt * down
        pos = integrate_headings(path.positions[0], coarse, vehicle.speed, cdt)
        path = Path(path.times[0] + cdt * np.arange(coarse.size), pos, coarse)
    return path


def resample_plan(plan: Plan, vehicles: Sequence[Vehicle], factor_num: int, factor_den: int = 1) -> Plan:
    """:func:`resample_path` for every path of a plan."""
    return Plan(tuple(resample_path(p, v, factor_num, factor_den) for p, v in zip(plan.paths, vehicles)), plan.names)


def check_plan(plan: Plan, vehicles: Sequence[Vehicle], bounds=None, *, tol: float = 1e-6,
               check_start: bool = True) -> Feasibility:
    """:func:`check_path` for every path of a plan, violations concatenated."""
    if len(plan.paths) != len(vehicles):
        return Feasibility((Violation("plan", "team_size", 0, float(len(plan.paths)), float(len(vehicles))),))
    out: list[Violation] = []
    for p, v in zip(plan.paths, vehicles):
        out.extend(check_path(p, v, bounds, tol=tol, check_start=check_start).violations)
    return Feasibility(tuple(out))


def iter_violations(f: Feasibility) -> Iterable[Violation]:
    return iter(f.violations)


def follow_route(
    vehicle: Vehicle,
    route: np.ndarray,
    n_steps: int,
    dt: float,
    bounds: tuple[float, float, float, float],
    *,
    start: Sequence[float] | None = None,
    heading: float | None = None,
    t0: float = 0.0,
    capture: float | None = None,
    cycle: bool = True,
) -> Path:
    """Fly waypoints in order (not time-stamped), flyably, for ``n_steps`` samples.

    The vehicle turns toward the current waypoint at up to its turn rate and
    moves on to the next one when within ``capture`` metres (default
    ``0.6 * turn radius + v*dt``) or when the waypoint falls behind it within
    1.2 turn radii (it cannot be reached without circling). At the end of the
    route it flies the route backwards (``cycle``) or holds the last heading.
    Near the region's edge it turns inward, so the path stays inside.
    """
    route = np.asarray(route, dtype=float)
    if route.ndim != 2 or route.shape[1] != 2 or len(route) < 1:
        raise ValueError(f"route must have shape (M, 2), got {route.shape}")
    v, wmax = vehicle.speed, vehicle.max_turn_rate
    R = v / wmax
    cap = 0.6 * R + v * dt if capture is None else float(capture)
    xmin, xmax, ymin, ymax = bounds
    x, y = (vehicle.start if start is None else start)
    psi = vehicle.heading if heading is None else heading
    H = np.empty(n_steps)
    P = np.empty((n_steps, 2))
    H[0], P[0] = psi, (x, y)
    order = list(range(len(route)))
    idx = 0
    direction = 1
    for k in range(1, n_steps):
        tx, ty = route[order[idx]]
        dx, dy = tx - x, ty - y
        dist = math.hypot(dx, dy)
        behind = dist < 1.2 * R and abs(float(wrap_angle(math.atan2(dy, dx) - psi))) > math.pi / 2
        if dist < cap or behind:
            nxt = idx + direction
            if 0 <= nxt < len(order):
                idx = nxt
            elif cycle and len(order) > 1:
                direction = -direction
                idx = idx + direction
            tx, ty = route[order[idx]]
        desired = math.atan2(ty - y, tx - x)
        x, y, psi = (float(a) for a in _steer_step(x, y, psi, desired, v=v, R=R, dmax=wmax * dt, dt=dt,
                                                   bounds=bounds))
        H[k], P[k] = psi, (x, y)
    return Path(t0 + dt * np.arange(n_steps), P, H)
