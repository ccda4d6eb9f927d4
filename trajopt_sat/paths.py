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

    For ``"speed"`` (a step that is not one constant-speed, constant-turn-rate
    arc): ``value`` is the distance between samples ``index`` and ``index + 1``
    (m), ``bound`` the distance the exact arc between their headings spans
    (m), and ``detail`` says both and how far the arc ends from the second
    sample. For ``"turn_rate"``: ``value`` and ``bound`` in rad/s, ``detail``
    in degrees.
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


def _arc_violation(name: str, k: int, path: "Path", vehicle: Vehicle, miss: float) -> Violation:
    """A step whose samples do not lie on one constant-speed, constant-turn-rate arc, in the user's terms.

    ``value`` is the distance between the two samples (m), ``bound`` the
    distance the exact arc between their headings spans (m); ``miss`` how far
    (m) that arc ends from the second sample.
    """
    p, h, t, dt, v = path.positions, path.headings, path.times, path.dt, vehicle.speed
    step = float(np.hypot(*(p[k + 1] - p[k])))
    dpsi = float(h[k + 1] - h[k])
    chord = v * dt * float(np.sinc(dpsi / (2 * np.pi)))
    return Violation(name, "speed", k, step, chord, (
        f"samples {k} and {k + 1} (t = {t[k]:g} s, {t[k + 1]:g} s) are {step:.6g} m apart; one constant-speed, "
        f"constant-turn-rate arc at {v:.6g} m/s for {dt:g} s ({v * dt:.6g} m), turning {_deg(dpsi)} deg between "
        f"their headings ({_deg(h[k])} to {_deg(h[k + 1])} deg), spans {chord:.6g} m and ends {miss:.3g} m from "
        f"sample {k + 1}"))


def _deg(a: float) -> str:
    """An angle (rad) in degrees, to 0.001 deg."""
    return f"{round(math.degrees(float(a)), 3) + 0.0:g}"


def _turn_violation(name: str, k: int, path: "Path", vehicle: Vehicle) -> Violation:
    """A step that turns faster than the vehicle can (``value``, ``bound``: rad/s)."""
    h, dt = path.headings, path.dt
    rate = abs(float(h[k + 1] - h[k])) / dt
    return Violation(name, "turn_rate", k, rate, vehicle.max_turn_rate, (
        f"the heading turns {_deg(h[k + 1] - h[k])} deg in {dt:g} s to sample {k + 1}: "
        f"{math.degrees(rate):.4g} deg/s, the vehicle turns at most {math.degrees(vehicle.max_turn_rate):.4g} "
        f"deg/s (rad/s: {rate:.6g}, limit {vehicle.max_turn_rate:.6g})"))


#: what a plan whose steps are not arcs needs, said once after its violations
ARC_HINT = ("each step must be one constant-speed, constant-turn-rate arc at the vehicle's speed (headings a "
            "plan file leaves out are rebuilt from the positions, exactly only when they lie on such arcs); "
            "`trajopt-sat repair PLAN --scenario S --out FIXED` (or "
            "trajopt_sat.planfile.read_plan(..., repair=scenario)) moves the samples onto such arcs")


@dataclass(frozen=True)
class Feasibility:
    """Result of a feasibility check; ``ok`` when there is no violation.

    ``region_checked`` is False when the check had no region (``check_plan``
    with vehicles and no bounds): ``ok`` then speaks for the speed, turn and
    start limits only, and :meth:`summary` says so.
    """

    violations: tuple[Violation, ...]
    region_checked: bool = True

    @property
    def ok(self) -> bool:
        return not self.violations

    def __bool__(self) -> bool:
        return self.ok

    def summary(self, limit: int = 5) -> str:
        """One line: ``"flyable"``, or the first ``limit`` violations, how many more, and what fixes them."""
        if self.ok:
            if not self.region_checked:
                return ("flyable under the speed, turn and start limits; the region was not checked "
                        "(give check_plan the scenario, or its bounds)")
            return "flyable"
        head = "; ".join(str(v) for v in self.violations[:limit])
        more = len(self.violations) - limit
        head += f"; and {more} more" if more > 0 else ""
        if any(v.limit in ("speed", "turn_rate") for v in self.violations):
            head += f". {ARC_HINT[0].upper()}{ARC_HINT[1:]}"
        return head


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
        out.append(_turn_violation(name, int(k), path, vehicle))
    expected = integrate_headings(p[:-1], np.stack([h[:-1], h[1:]], axis=-1), v, dt)[:, 1, :]
    err = np.hypot(*(expected - p[1:]).T)
    scale = v * dt
    for k in np.flatnonzero(err > tol * scale):
        out.append(_arc_violation(name, int(k), path, vehicle, float(err[k])))
    out.sort(key=lambda x: x.index)  # in the order the vehicle flies them (stable: a turn before its step's arc)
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


def check_plan(plan: Plan, vehicles, bounds=None, *, tol: float = 1e-6, check_start: bool = True) -> Feasibility:
    """:func:`check_path` for every path of a plan, violations concatenated.

    vehicles : a :class:`~trajopt_sat.scenario.Scenario` -- its team, and its
        region always (``bounds`` must then be None or the scenario's) -- or a
        sequence of vehicles, one per path.
    bounds : ``(x_min, x_max, y_min, y_max)`` m with a sequence of vehicles;
        None checks no region, and the result says so
        (``region_checked`` False, and in :meth:`Feasibility.summary`).
    """
    if hasattr(vehicles, "vehicles") and hasattr(vehicles, "bounds"):  # a scenario
        sb = tuple(float(b) for b in vehicles.bounds)
        if bounds is not None and tuple(float(b) for b in bounds) != sb:
            raise ValueError(f"check_plan: bounds {tuple(bounds)} are not the scenario's {sb}: give the scenario "
                             "alone (its region is always checked) or its vehicles with the bounds")
        vehicles, bounds = vehicles.vehicles, sb
    if len(plan.paths) != len(vehicles):
        return Feasibility((Violation("plan", "team_size", 0, float(len(plan.paths)), float(len(vehicles))),),
                           bounds is not None)
    out: list[Violation] = []
    for p, v in zip(plan.paths, vehicles):
        out.extend(check_path(p, v, bounds, tol=tol, check_start=check_start).violations)
    return Feasibility(tuple(out), bounds is not None)


def grid_text(dt: float, n: int, t0: float = 0.0) -> str:
    """A time grid in words: ``"dt = 10 s from 0 s to 7200 s (721 samples)"``."""
    return f"dt = {dt:g} s from {t0:g} s to {t0 + dt * (n - 1):g} s ({n} samples)"


def _grid_ratio(a: float, b: float) -> int | None:
    """``a / b`` when it is a whole number >= 1 (to 1e-9), else None."""
    r = a / b
    m = int(round(r))
    return m if m >= 1 and abs(r - m) <= 1e-9 * max(1.0, r) else None


def plan_on_grid(plan: Plan, vehicles: Sequence[Vehicle], dt: float, n: int, t0: float = 0.0, *,
                 what: str = "plan", target: str = "the problem", flyable: bool = True) -> Plan:
    """``plan`` on the time grid ``t0 + k dt`` (``k < n``), resampled exactly, or ValueError naming both grids.

    Grids nest when they have the same start and end and one step is a
    whole multiple of the other. A coarser plan is upsampled exactly along
    its arcs (:func:`resample_path`; the plan must fly its arcs at the
    vehicles' speeds). A finer plan keeps every m-th sample: the positions
    at the grid's times are the plan's own, and with ``flyable`` (a plan to
    fly, e.g. a warm start) the kept samples must still be one constant-rate
    arc per step, which holds when the plan turns at one rate within each
    coarse step. Any other grid is refused; ``what`` and ``target`` name the
    two sides in the message.
    """
    here = grid_text(plan.dt, len(plan.times), float(plan.times[0]))
    there = grid_text(dt, n, t0)
    if len(plan.times) == n and abs(plan.dt - dt) <= 1e-9 * dt and abs(float(plan.times[0]) - t0) <= 1e-6:
        return plan
    end, t_end = float(plan.times[-1]), t0 + dt * (n - 1)
    up, down = _grid_ratio(plan.dt, dt), _grid_ratio(dt, plan.dt)
    if abs(float(plan.times[0]) - t0) > 1e-6 or abs(end - t_end) > 1e-6 or (up is None and down is None):
        raise ValueError(f"{what} is on a grid of {here} and {target} on a grid of {there}: they do not nest "
                         "(same start and end, one step a whole multiple of the other), so it cannot be resampled "
                         "exactly; make it on the other grid")
    if up is not None:
        feas = check_plan(plan, vehicles, None, check_start=False)
        if not feas.ok:
            raise ValueError(f"{what} on a grid of {here} is resampled along its arcs to the grid of {target} "
                             f"({there}), so it must fly them: {feas.summary(2)}")
        return resample_plan(plan, vehicles, up)
    sub = Plan(tuple(Path(p.times[::down], p.positions[::down], p.headings[::down]) for p in plan.paths),
               plan.names)
    feas = check_plan(sub, vehicles, None, check_start=False) if flyable else None
    if feas is not None and not feas.ok:
        raise ValueError(f"{what} on a grid of {here}, keeping one sample in {down} for the grid of {target} "
                         f"({there}), is not one constant-rate arc per step there ({feas.violations[0]}): make it "
                         "on that grid, or "
                         f"re-fly it approximately with trajopt_sat.paths.resample_plan(plan, vehicles, 1, {down})")
    return sub


def iter_violations(f: Feasibility) -> Iterable[Violation]:
    return iter(f.violations)




__all__ = ["ARC_HINT", "Feasibility", "Path", "Plan", "Violation", "arc_bulge", "arc_extreme_points", "check_path",
           "check_plan", "grid_text", "integrate_headings", "iter_violations", "plan_on_grid", "resample_path",
           "resample_plan", "wrap_angle"]
