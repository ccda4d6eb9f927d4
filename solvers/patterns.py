"""Search patterns: ladders (Section 3.6.7) and trail following (Figure 5.4).

Ladder: the search box is split between the UAVs into equal strips; each
UAV flies a back-and-forth (boustrophedon) pattern over its strip, lanes
along the strip's long side. The lane spacing is chosen so the pattern
covers the strip once in the mission time, but never closer than one sensor
sweep width (2 x the mean footprint radius over the box), i.e.
``spacing = max(sweep width, strip area / flight length)``. With the prior,
the box is the weighted 5-95 % quantile box of the prior density (where it
puts most targets: the mountain region on the Chapter 3 map); without it,
the whole region.

Every pattern is flown by :func:`trajopt_sat.steering.follow_route`, so it
obeys the turn-rate limit and stays in the region.
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import dataclass

import numpy as np

from trajopt_sat.scenario import Scenario
from trajopt_sat.paths import Plan
from trajopt_sat.steering import follow_route

from trajopt_sat.planning import Planner, PlanningProblem, PlanResult, Status


def prior_box(scenario: Scenario, lo: float = 0.05, hi: float = 0.95) -> tuple[float, float, float, float]:
    """Weighted quantile box ``(xmin, xmax, ymin, ymax)`` m of the prior density."""
    d = scenario.density()
    w = scenario.world
    xs = (np.arange(w.shape[1]) + 0.5) * w.cell_size
    ys = (np.arange(w.shape[0]) + 0.5) * w.cell_size
    cx = np.cumsum(d.sum(axis=0))
    cy = np.cumsum(d.sum(axis=1))
    x0, x1 = np.interp([lo, hi], cx, xs)
    y0, y1 = np.interp([lo, hi], cy, ys)
    return float(x0), float(x1), float(y0), float(y1)


def mean_footprint_radius(scenario: Scenario, box) -> float:
    w = scenario.world
    x0, x1, y0, y1 = box
    j0, j1 = int(x0 // w.cell_size), int(math.ceil(x1 / w.cell_size))
    i0, i1 = int(y0 // w.cell_size), int(math.ceil(y1 / w.cell_size))
    alt = w.altitude[i0:i1, j0:j1]
    h = float(np.mean(scenario.team.altitudes))
    return float(np.mean(scenario.sensor.detection_range(h - alt)))


def ladder_routes(scenario: Scenario, box, spacing: float | None = None) -> list[np.ndarray]:
    """Waypoint routes (one per UAV) of a ladder over ``box``."""
    U = len(scenario.vehicles)
    x0, x1, y0, y1 = box
    r = mean_footprint_radius(scenario, box)
    # strips side by side along x, assigned west to east by the UAVs' start x
    order = np.argsort(scenario.team.starts[:, 0])
    strips = np.linspace(x0, x1, U + 1)
    out: list[np.ndarray] = [np.empty((0, 2))] * U
    for slot, u in enumerate(order):
        v = scenario.vehicles[u]
        sx0, sx1 = strips[slot], strips[slot + 1]
        width, height = sx1 - sx0, y1 - y0
        length = v.speed * scenario.duration
        long_y = height >= width
        span_short = width if long_y else height
        sp = spacing if spacing is not None else max(2 * r, width * height / length)
        sp = max(sp, 2.05 * v.turn_radius)
        n_lanes = max(1, int(math.floor(span_short / sp)) + 1)
        inset = 0.5 * (span_short - (n_lanes - 1) * sp) if n_lanes > 1 else 0.5 * span_short
        lanes = []
        for i in range(n_lanes):
            c = (sx0 if long_y else y0) + inset + i * sp
            a, b = ((y0 + r * 0.5, y1 - r * 0.5) if long_y else (sx0 + r * 0.5, sx1 - r * 0.5))
            ends = [(c, a), (c, b)] if long_y else [(a, c), (b, c)]
            if i % 2 == 1:
                ends = ends[::-1]
            lanes.extend(ends)
        pts = np.array(lanes, dtype=float)
        # start from the end of the pattern nearest the UAV
        s = np.asarray(v.start)
        cands = [pts, pts[::-1]]
        if long_y:
            mirrored = pts.copy()
            mirrored[:, 1] = y0 + y1 - mirrored[:, 1]
            cands += [mirrored, mirrored[::-1]]
        best = min(cands, key=lambda p: float(np.hypot(*(p[0] - s))))
        out[u] = best
    return out


def _real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_ladder_options(spacing, quantile, sweeps, *, prefix: str = "") -> None:
    """ValueError naming the field and the value unless ``spacing`` (m) and ``sweeps`` are None or positive
    finite numbers, not both given, and ``quantile`` is a number in [0, 0.5)."""
    if spacing is not None and not (_real(spacing) and spacing > 0 and math.isfinite(spacing)):
        raise ValueError(f"{prefix}spacing must be a positive number of metres, got {spacing!r}")
    if not (_real(quantile) and 0 <= quantile < 0.5):
        raise ValueError(f"{prefix}quantile must be a number in [0, 0.5), got {quantile!r}")
    if sweeps is not None and not (_real(sweeps) and sweeps > 0 and math.isfinite(sweeps)):
        raise ValueError(f"{prefix}sweeps must be a positive number of sweep widths, got {sweeps!r}")
    if sweeps is not None and spacing is not None:
        raise ValueError(f"{prefix}spacing ({spacing!r}) and {prefix}sweeps ({sweeps!r}) both set the lane "
                         "spacing: give one")


def ladder_plan(scenario: Scenario, *, use_prior: bool = True, spacing: float | None = None,
                box: tuple[float, float, float, float] | None = None, quantile: float = 0.05,
                sweeps: float | None = None) -> Plan:
    """A flyable ladder plan on ``scenario``'s grid (with or without the prior box).

    quantile : the prior box is the weighted ``quantile`` to ``1 - quantile`` box (:func:`prior_box`;
    with the prior only); spacing : lane spacing (m), or ``sweeps`` : lane spacing in sweep widths (2 x the
    mean footprint radius over the box); neither: the default of :func:`ladder_routes`. Lanes are never
    closer than 2.05 turn radii (:func:`ladder_routes`), whatever the spacing asked for.
    """
    check_ladder_options(spacing, quantile, sweeps)
    if box is None:
        box = prior_box(scenario, quantile, 1.0 - quantile) if use_prior else scenario.bounds
    if sweeps is not None:
        spacing = 2.0 * sweeps * mean_footprint_radius(scenario, box)
    routes = ladder_routes(scenario, box, spacing)
    paths = tuple(
        follow_route(v, route, scenario.n_steps, scenario.dt, scenario.bounds)
        for v, route in zip(scenario.vehicles, routes)
    )
    return Plan(paths, scenario.team.names)


class LadderPlanner(Planner):
    """Ladder pattern with the prior (``use_prior=True``) or over the whole region.

    Options: ``quantile`` (the prior box between the prior's weighted ``quantile`` and ``1 - quantile``
    quantiles in x and y; 0.05 by default), ``spacing`` (m) or ``sweeps`` (sweep widths) between lanes.
    """

    name = "ladder"
    is_pattern = True

    @dataclass(frozen=True)
    class Options:
        use_prior: bool = True
        spacing: float | None = None
        quantile: float = 0.05
        sweeps: float | None = None

    def _validate(self, o) -> None:
        check_ladder_options(o.spacing, o.quantile, o.sweeps, prefix="option ")

    def _plan(self, problem: PlanningProblem, *, rng, warm_start, initial, termination, progress) -> PlanResult:
        t0 = time.perf_counter()
        o = self.options
        plan = ladder_plan(problem.scenario, use_prior=o.use_prior, spacing=o.spacing, quantile=float(o.quantile),
                           sweeps=None if o.sweeps is None else float(o.sweeps))
        res = self._finish(self.name, problem, plan, Status.SUCCESS, [], t0, 0, 0)
        return PlanResult(res.plan, res.status, res.score, (res.score,), res.stats)


class LadderNoPriorPlanner(LadderPlanner):
    """Ladder over the whole region (the seed's 'ladder without prior')."""

    name = "ladder-noprior"

    @dataclass(frozen=True)
    class Options(LadderPlanner.Options):
        use_prior: bool = False
