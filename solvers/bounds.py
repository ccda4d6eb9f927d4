r"""Upper bounds on the cumulative detection probability (CDP) for a flight length.

The optimal allocation of search effort over the prior grid, ignoring path
continuity (Koopman, Stone). The team flies a total length
:math:`L = \sum_u v_u (K-1)\Delta t` (m). Cell ``i`` (area :math:`a_i`, m²)
holds prior mass :math:`p_i` (:meth:`Scenario.density`), and a sensor passing
over it sweeps a width :math:`W_i = 2 r_i` (m), with :math:`r_i` the footprint
radius over that cell: the disk radius, or for the camera
:math:`\max_u (h_u - \text{alt}_i)\tan\theta` (largest over the team, so the
bound stays one).

**(a) Definite range** (``detection="definite"``, the default, the bound the
study reports): a fraction :math:`x_i` of a cell covered costs
:math:`a_i x_i / W_i` metres of flight and finds its targets with probability
:math:`q_i`:

.. math:: \max \sum_i q_i p_i x_i \quad\text{s.t.}\quad
          \sum_i \frac{a_i}{W_i} x_i \le L + \sum_u \frac{\pi r_{max}}{2},
          \qquad 0 \le x_i \le 1,

an LP (fractional knapsack; closed form: fill cells by
:math:`q_i p_i W_i / a_i`, best first). The extra length is the two half
disks at each path end (a path of length ``L`` covers at most
:math:`2 r L + \pi r^2`). ``q_i`` is the best detection probability of one
pass: :math:`1 - (1 - P_{D,i})^{n_i}` with :math:`n_i = \lceil 2 r_i / (v \Delta t) \rceil`
looks in a pass across the footprint and :math:`P_{D,i}` the cell's
terrain value (with the road bonus in road cells): 1 for the lost-hiker disk
sensor. ``pd="certain"`` sets :math:`q_i = 1` (looser, but a bound for any
number of passes).

**(b) Exponential detection** (``detection="exponential"``): effort
:math:`z_i` metres of flight in cell ``i`` finds its targets with probability
:math:`1 - \exp(-w_i z_i)`, :math:`w_i = W_i P_{D,i} / a_i` (random search
within the cell, sweep width :math:`2 r_i P_{D,i}`):

.. math:: \max \sum_i p_i (1 - e^{-w_i z_i}) \quad\text{s.t.}\quad \sum_i z_i \le L,\ z \ge 0,

an exponential-cone problem (Stone's optimal allocation); closed form by
water-filling, :math:`z_i = \max(0, \ln(p_i w_i/\mu)/w_i)` with :math:`\mu`
found by bisection. Since :math:`1 - e^{-wz} \le wz`, (b) never exceeds
(a); (b) bounds what any allocation of *random* search can achieve, (a)
bounds a systematic path too.

Validity. For a **stationary** target (the lost hiker) (a) is rigorous up to
the footprint varying between neighbouring cells (exact for the disk
sensor): no path of length ``L`` can cover more prior mass. Under ``pd="one_pass"``
the camera's repeated passes over a cell could in principle exceed
:math:`q_i`; ``pd="certain"`` removes that caveat. For **moving** targets
(Chapter 3) the bound is for the prior at t = 0: targets that move into the
swept area after the start are not counted, so a plan could beat it in
principle; with the Chapter 3 speeds (mountain targets, 90 % of the mass,
at 8.75 kt) the mass moved in two hours is small, and it is reported as a
reference, not a proof.

``cdp_upper_bound(scenario, method="closed_form"|"cvxpy", solver=...)``:
``method="cvxpy"`` poses the same problem in cvxpy and solves it with
``solver`` (Clarabel by default; SCS, ECOS when installed) -- the closed
form and the conic solvers agree to 1e-4 (tests).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from trajopt_sat.scenario import Scenario
from .flow import cdp_path_bound  # noqa: F401  (the path-constrained bound, solvers.flow)

DETECTIONS = ("definite", "exponential")
METHODS = ("closed_form", "cvxpy")


@dataclass(frozen=True)
class BoundResult:
    """An upper bound on CDP: value in [0, 1], how it was solved, in what time (s).

    status : ``"optimal"`` for the closed form, cvxpy's status otherwise;
    detection : ``"definite"`` or ``"exponential"``; length : the team's
    flight length, m; cells : cells with prior mass.
    """

    value: float
    solver: str
    time: float
    status: str
    detection: str
    length: float
    cells: int

    def to_dict(self) -> dict:
        return {"value": self.value, "solver": self.solver, "time": self.time, "status": self.status,
                "detection": self.detection, "length_m": self.length, "cells": self.cells}


@dataclass(frozen=True)
class EffortModel:
    """Per-cell data of the allocation problem (cells with prior mass only).

    p : (M,) prior mass; area : (M,) m²; sweep : (M,) sweep width 2 r_i, m;
    pd : (M,) P_D per look; q : (M,) best one-pass detection probability;
    length : total flight length, m; caps : end-cap length allowance, m.
    """

    p: np.ndarray
    area: np.ndarray
    sweep: np.ndarray
    pd: np.ndarray
    q: np.ndarray
    length: float
    caps: float


def effort_model(scenario: Scenario, *, pd: str = "one_pass") -> EffortModel:
    """The per-cell sweep widths, detection probabilities and the flight length of ``scenario``."""
    if pd not in ("one_pass", "certain"):
        raise ValueError(f"pd must be 'one_pass' or 'certain', got {pd!r}")
    w = scenario.world
    dens = scenario.density().ravel()
    sensor = scenario.sensor
    alt = w.altitude.ravel()
    team = scenario.team
    r = np.max(sensor.detection_range(team.altitudes[:, None] - alt), axis=0)
    terrain = w.terrain.ravel().astype(np.int64)
    road = w.road_mask.ravel()
    pdv = np.asarray(sensor.detection_probability(terrain, road), dtype=float)
    step = float(team.speeds.min()) * scenario.dt
    n_looks = np.maximum(1, np.ceil(2 * r / step))
    q = np.ones_like(pdv) if pd == "certain" else 1 - (1 - pdv) ** n_looks
    keep = (dens > 0) & (r > 0) & (pdv > 0)
    length = float(sum(team.speeds) * (scenario.n_steps - 1) * scenario.dt)
    r_max = float(r.max()) if r.size else 0.0
    caps = len(scenario.vehicles) * math.pi * r_max / 2
    area = np.full(int(keep.sum()), w.cell_size ** 2)
    return EffortModel(dens[keep], area, 2 * r[keep], pdv[keep], q[keep], length, caps)


# ---------------------------------------------------------------------------
# closed forms


def knapsack(value: np.ndarray, cost: np.ndarray, budget: float) -> float:
    """max sum(value*x) s.t. sum(cost*x) <= budget, 0 <= x <= 1 (greedy fractional knapsack)."""
    order = np.argsort(-value / cost, kind="stable")
    c = np.cumsum(cost[order])
    full = np.searchsorted(c, budget, side="right")
    tot = float(value[order][:full].sum())
    if full < order.size:
        rem = budget - (c[full - 1] if full > 0 else 0.0)
        tot += float(value[order[full]] * max(rem, 0.0) / cost[order[full]])
    return tot


def water_filling(p: np.ndarray, w: np.ndarray, budget: float, *, tol: float = 1e-13) -> tuple[float, np.ndarray]:
    """max sum p_i (1 - exp(-w_i z_i)) s.t. sum z = budget, z >= 0.

    z_i = max(0, ln(p_i w_i / mu) / w_i) with mu by bisection on log mu.
    Returns the optimum and z (M,) (units of ``budget``).
    """
    pw = p * w
    lo, hi = math.log(pw.max()) - 200.0, math.log(pw.max())

    def total(logmu: float) -> float:
        return float(np.sum(np.maximum(0.0, (np.log(pw) - logmu) / w)))

    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if total(mid) > budget:
            lo = mid
        else:
            hi = mid
        if hi - lo < tol:
            break
    z = np.maximum(0.0, (np.log(pw) - hi) / w)
    return float(np.sum(p * (1 - np.exp(-w * z)))), z


# ---------------------------------------------------------------------------
# cvxpy


def _cvxpy_problem(m: EffortModel, detection: str):
    import cvxpy as cp

    if detection == "definite":
        cost = m.area / m.sweep / 1000.0  # km of flight per unit coverage
        x = cp.Variable(m.p.size)
        prob = cp.Problem(cp.Maximize((m.q * m.p) @ x),
                          [cost @ x <= (m.length + m.caps) / 1000.0, x >= 0, x <= 1])
    else:
        w = m.sweep * m.pd / m.area * 1000.0  # per km
        z = cp.Variable(m.p.size)
        prob = cp.Problem(cp.Maximize(cp.sum(cp.multiply(m.p, 1 - cp.exp(-cp.multiply(w, z))))),
                          [cp.sum(z) <= m.length / 1000.0, z >= 0])
    return prob


def cdp_upper_bound(scenario: Scenario, *, method: str = "closed_form", solver: str = "CLARABEL",
                    detection: str = "definite", pd: str = "one_pass", **solver_options) -> BoundResult:
    """Upper bound on the CDP any team path of the scenario's flight length can reach (see the module doc).

    method : ``"closed_form"`` (knapsack / water-filling, milliseconds) or
    ``"cvxpy"`` (solved by ``solver``: ``"CLARABEL"``, ``"SCS"``, ``"ECOS"``...;
    ``solver_options`` passed to ``Problem.solve``). Raises ValueError for an
    unknown method, detection model or solver (naming it).
    """
    if method not in METHODS:
        raise ValueError(f"unknown bound method {method!r}; expected one of {METHODS}")
    if detection not in DETECTIONS:
        raise ValueError(f"unknown detection model {detection!r}; expected one of {DETECTIONS}")
    m = effort_model(scenario, pd=pd)
    t0 = time.perf_counter()
    if method == "closed_form":
        if detection == "definite":
            val = knapsack(m.q * m.p, m.area / m.sweep, m.length + m.caps)
        else:
            val, _ = water_filling(m.p, m.sweep * m.pd / m.area, m.length)
        return BoundResult(min(val, 1.0), "closed_form", time.perf_counter() - t0, "optimal", detection,
                           m.length, int(m.p.size))
    import cvxpy as cp

    name = str(solver).upper()
    if name not in cp.installed_solvers():
        raise ValueError(f"cvxpy solver {solver!r} is not installed; installed: {cp.installed_solvers()}")
    prob = _cvxpy_problem(m, detection)
    t0 = time.perf_counter()
    try:
        prob.solve(solver=name, **solver_options)
    except cp.error.SolverError as exc:
        return BoundResult(float("nan"), name, time.perf_counter() - t0, f"solver_error: {exc}", detection,
                           m.length, int(m.p.size))
    el = time.perf_counter() - t0
    val = float(prob.value) if prob.value is not None else float("nan")
    return BoundResult(val, name, el, str(prob.status), detection, m.length, int(m.p.size))


__all__ = ["BoundResult", "EffortModel", "effort_model", "knapsack", "water_filling", "cdp_upper_bound",
           "DETECTIONS", "METHODS", "cdp_path_bound"]
