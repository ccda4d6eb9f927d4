"""Paths and plans: Dubins-like kinematics (constant speed, bounded turn rate), checks, resampling.

A path is sampled on a uniform time grid ``t_k = t_0 + k*dt``. Between two
samples the vehicle flies a circular arc at constant speed ``v`` with a
constant turn rate ``omega_k = (psi_{k+1} - psi_k)/dt``, so a path is fully
determined by its start position and its heading sequence, and positions are
integrated exactly::

    p_{k+1} = p_k + v*dt * sinc(dpsi/2) * (cos(psi_k + dpsi/2), sin(psi_k + dpsi/2))

with ``dpsi = psi_{k+1} - psi_k`` and ``sinc(x) = sin(x)/x``. A path is
*flyable* when every ``|omega_k| <= omega_max``, consecutive positions obey
the arc relation above (constant speed), every sample and every arc between
samples lies in the region and the path starts at the vehicle's start state. Headings are radians from the
x axis (east), counter-clockwise; they are stored unwrapped.

A :class:`Plan` is written and read by :mod:`trajopt_sat.planfile`
(:func:`~trajopt_sat.planfile.save_plan`, :func:`~trajopt_sat.planfile.read_plan`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from .vehicles import Vehicle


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
    """One broken limit: which vehicle, which limit, where (sample index), by how much.

    For ``"region"``: ``value`` is the coordinate that is outside, ``bound``
    the limit it passes, and ``detail`` says which (``"x = ... m above x_max
    = ... m"``) and, for an arc that leaves the region between two samples
    inside it, which step (``index`` is then the step's first sample).
    """

    vehicle: str
    limit: str  # "speed" | "turn_rate" | "region" | "start" | "grid"
    index: int
    value: float
    bound: float
    detail: str = ""

    def __str__(self) -> str:
        if self.detail:
            return f"{self.vehicle}: {self.limit} at sample {self.index}: {self.detail}"
        return f"{self.vehicle}: {self.limit} at sample {self.index}: {self.value:.6g} (limit {self.bound:.6g})"


def _region_excess(p: np.ndarray, bounds, margin: float):
    """For points (M, 2): the worst excess over the region (M,) (<= 0 inside) and which limit (M,) in 0..3.

    Limits: 0 x below x_min, 1 x above x_max, 2 y below y_min, 3 y above y_max.
    """
    xmin, xmax, ymin, ymax = bounds
    ex = np.stack([xmin - p[:, 0], p[:, 0] - xmax, ymin - p[:, 1], p[:, 1] - ymax], axis=1) - margin
    which = np.argmax(ex, axis=1)
    return ex[np.arange(len(p)), which], which


_LIMIT_NAMES = (("x", "below", "x_min", 0, 0), ("x", "above", "x_max", 0, 1), ("y", "below", "y_min", 1, 2),
                ("y", "above", "y_max", 1, 3))


def _region_violation(name: str, k: int, point: np.ndarray, which: int, bounds, where: str = "") -> Violation:
    coord, side, lim_name, c, b = _LIMIT_NAMES[which]
    value, bound = float(point[c]), float(bounds[b])
    return Violation(name, "region", int(k), value, bound,
                     f"{where}{coord} = {value:.6g} m {side} {lim_name} = {bound:.6g} m")


def arc_bulge(speed: float, max_turn_rate: float, dt: float) -> float:
    """m: the farthest one step's arc can go beyond the chord between its two samples.

    An arc of turn ``delta <= max_turn_rate*dt`` and radius ``r = speed*dt/delta``
    lies within its sagitta ``r*(1 - cos(delta/2))`` of its chord, largest at
    the largest turn (``2 r`` once the turn reaches a full circle). Samples kept
    this far inside a straight edge keep the arc between them inside too.
    """
    delta = min(float(max_turn_rate) * float(dt), 2.0 * math.pi)
    if delta <= 0:
        return 0.0
    r = float(speed) * float(dt) / delta
    return r * (1.0 - math.cos(0.5 * delta))


def arc_extreme_points(positions: np.ndarray, headings: np.ndarray, speed: float, dt: float):
    """The x/y extreme points of each step's constant-rate arc strictly inside the step.

    Between samples ``k`` and ``k + 1`` the vehicle flies an arc from
    heading ``h_k`` to ``h_{k+1}``; its x is extreme where the heading passes
    through pi/2 + n*pi and its y where it passes through n*pi. With
    ``dpsi = h_{k+1} - h_k`` the signed radius is ``r = v*dt/dpsi`` and the
    point at heading ``psi`` is ``p_k + r*(sin psi - sin h_k, cos h_k - cos psi)``.
    At most four points per step (the circle's four extremes). Returns
    ``(steps (M,), points (M, 2))``.
    """
    h = np.asarray(headings, dtype=float)
    p = np.asarray(positions, dtype=float)
    h0, h1 = h[:-1], h[1:]
    dpsi = h1 - h0
    q = 0.5 * np.pi
    lo, hi = np.minimum(h0, h1), np.maximum(h0, h1)
    n_lo = np.floor(lo / q) + 1  # multiples strictly after lo
    n_hi = np.ceil(hi / q) - 1  # ... and strictly before hi
    count = np.clip(n_hi - n_lo + 1, 0, 4).astype(np.int64)
    count[np.abs(dpsi) < 1e-12] = 0
    steps = np.repeat(np.arange(h0.size), count)
    if steps.size == 0:
        return steps, np.zeros((0, 2))
    offset = np.arange(steps.size) - np.repeat(np.cumsum(count) - count, count)
    psi = (n_lo[steps] + offset) * q
    r = speed * dt / dpsi[steps]
    hk = h0[steps]
    pts = p[steps] + r[:, None] * np.stack([np.sin(psi) - np.sin(hk), np.cos(hk) - np.cos(psi)], axis=1)
    return steps, pts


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
    ``bounds`` (to ``tol*v*dt`` metres), and between samples every arc's
    extreme points (:func:`arc_extreme_points`) to the same tolerance. Start: the first sample equals the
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
        m = tol * scale
        excess, which = _region_excess(p, bounds, m)
        outside = excess > 0
        for k in np.flatnonzero(outside):
            out.append(_region_violation(name, int(k), p[k], int(which[k]), bounds))
        # between samples: an arc whose two samples are inside can still bulge out
        steps, pts = arc_extreme_points(p, h, v, dt)
        if steps.size:
            ex, wh = _region_excess(pts, bounds, m)
            bad = (ex > 0) & ~outside[steps] & ~outside[steps + 1]
            seen: set[int] = set()
            for i in np.flatnonzero(bad):
                k = int(steps[i])
                if k not in seen:
                    seen.add(k)
                    out.append(_region_violation(name, k, pts[i], int(wh[i]), bounds,
                                                 f"the arc to sample {k + 1} reaches "))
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




__all__ = ["Feasibility", "Path", "Plan", "Violation", "arc_bulge", "arc_extreme_points", "check_path", "check_plan", "integrate_headings",
           "iter_violations", "resample_path", "resample_plan", "wrap_angle"]
