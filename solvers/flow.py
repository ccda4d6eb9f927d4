r"""Path-constrained search: a time-expanded flow over coarse cells, its bound on CDP, and a planner.

The optimal searcher path problem (Eagle & Yee 1990; Lejeune, Royset & Ma
2023) on a coarse cell grid. Unlike :func:`solvers.bounds.cdp_upper_bound`,
which allocates sweep effort to any cells at all, the team here must *move*:
each searcher is in one cell at each period boundary and goes to a
neighbouring cell (or stays) per period.

**The network** (:func:`flow_grid`). Square cells of side ``c`` (m) tile the
region (a partial last row/column is kept: it lies partly inside); cells are
indexed row-major ``i * nx + j`` (``i`` north, ``j`` east). Boundaries
``t_k = k T``, ``k = 0..P`` with ``P = ceil(duration / T)``. The period is
chosen so one period's flight reaches the neighbouring cells and no further:
``v_max T <= c``, so the cells holding a vehicle at consecutive boundaries
differ by at most one in each index (king moves, staying included). A node
``(C, k)`` is absent when cell ``C`` lies entirely inside the kill disk of a
threat active at ``t_k`` (a vehicle there has been lost; the flow may stop
anywhere, see below). Each vehicle is one unit of flow from the cell of its
start at ``k = 0``; it may stop at any node (free end) or, with ``ends``,
must end at ``k = P`` in one of its end cells.

*The turn rate is relaxed entirely*: any king move (staying included) is an
arc in every period, whatever the heading; a flyable path's cell sequence is
one of these sequences, and the relaxation forgets which ones a bounded turn
rate forbids. The speed is relaxed to ``v_max`` for every vehicle and to one
cell per period in each index (a diagonal move is ``sqrt(2) c``).

**Targets** (:class:`Units`): units of probability mass ``m_n`` at points,
each with a *reach* ``rho_{n,k}`` (m) per boundary: the unit can be seen in
the looks attributed to boundary ``k`` by a vehicle whose position at ``t_k``
lies in cell ``C`` only if ``dist(point_{n,k}, square C) < rho_{n,k}``.
Stationary targets (the lost hiker) come from the prior
(:func:`prior_units`: trail pieces of <= ``piece`` m with their share of the
trail mass, the sampler's law; other classes at cell centres with the cell's
mass), or from a sample; moving ones from target samples
(:func:`sample_units`), each target a unit of mass ``1/N`` with its own
per-period position.

**Why the bound is an upper bound** on the evaluator's CDP of every flyable
plan. Take any plan; a vehicle's position ``x(t)`` moves at most
``v_max |t - s|`` between times ``t`` and ``s``. (1) *Cells.* Put the
vehicle at boundary ``k`` in the cell holding ``x(t_k)`` (for ``t_k`` after
the end of the mission, the last cell, staying; after being lost, stop).
Consecutive cells are king neighbours because ``v_max T <= c``: the
sequence is a path of the network. (2) *Looks.* Attribute every look at
``t_j`` to the nearest boundary ``t_k`` (``|t_j - t_k| <= T/2``). At that
look the vehicle is within ``v_max |t_j - t_k|`` of ``x(t_k)``, which lies in
``C``; a target seen at that look is within the footprint radius ``r`` of
the vehicle; so ``dist(target(t_j), C) < r + v_max |t_j - t_k|``, and the
target is within ``|target(t_j) - target(t_k)|`` of its boundary position.
The unit's reach is the maximum of ``r_{n,j} + v_max|t_j - t_k| +
|p_n(t_j) - p_n(t_k)|`` over its window (``r_{n,j}`` the footprint over the
target's terrain at that look, largest over the team; for a prior unit the
distance from the point to any place in its cell, or half the trail piece,
is added): a unit not within reach of any visited node is never seen. This
holds for looks at any rate (the windows cover continuous time), so the
bound for the planning grid also holds at the evaluation rate. (3)
*Detection.* With ``q_{n,k}`` the probability of seeing the unit in one
visit of the window (1 for a definite-range sensor with ``P_D = 1``, else
``1 - prod (1 - P_D)`` over the window's looks, or 1 with ``pd="certain"``),
the unit is detected with probability at most ``min(1, sum_visits q)``
(union bound; exact for ``q = 1``), and for independent looks exactly at
most ``1 - exp(-sum_visits w)``, ``w = -ln(1 - q)``. (4) *Relaxation.*
Maximising these concave functions over the convex hull of the network's
paths (the flow polytope: totally unimodular, its vertices are the paths)
can only be larger than over the one path the plan induces. So
``value >= E[CDP]`` of every flyable plan, for the prior's law
(:func:`prior_units`) or for the sample the units were made from
(:func:`sample_units`: the evaluator's CDP on that sample, exactly with
``pd="certain"``, in expectation over the look draws otherwise).

Two ways to compute the relaxation's value (:func:`cdp_path_bound`):

* ``method="cvxpy"``: the flow LP (``detection="definite"``) or the
  exponential-cone program (``"exponential"``) in cvxpy, solved by Clarabel
  (SCS as the cross-check); for small networks (the node-arc form has
  ``9 (P+1) nx ny`` arcs per vehicle).
* ``method="lagrangian"`` (the default; definite form): column generation
  (Dantzig-Wolfe). A restricted master LP (HiGHS) mixes the paths generated
  so far; its duals ``0 <= mu_n <= m_n`` on the coverage rows price the next
  path of each vehicle, a longest path over the time-expanded network (a
  dynamic programme, :func:`longest_path`). For every ``mu``,
  ``L(mu) = sum_n max(0, m_n - mu_n) + sum_u longest_path_u(mu)`` is an upper
  bound (weak duality); the smallest seen is returned (``status`` says
  whether the master met it). For stationary units and certain detection
  the *entry form* is used: a unit is earned when a path enters its reach
  (``[start in reach] + sum_k [C_k not in reach, C_{k+1} in reach]``), so
  staying or circling in a rich cell earns nothing more; it is valid
  (a detected unit's reach is entered at its first visit) and never looser
  than counting visits.

Known weakness (measured on the park at 120 samples/h): the relaxation
itself is above the search-effort bound, it is not only slow to converge.
A visit credits every unit within its reach (footprint + half a period's
flight + the cell), a region of ``(c + 2 reach)^2`` = 84, 117, 196 and
418 km^2 at 0.8, 1.6, 3.2 and 6.4 km cells, while one period newly sweeps
at most ``2 r v T`` = 5.2, 10.4, 20.7 and 41.4 km^2; and since the coverage
is linear in the flow, paths of small weight that weave in and out of rich
reaches earn them again and again. The master LP, a lower bound on the
relaxation's value, reached 0.932 (1.6 km, 300 s), 0.935 (3.2 km, 40 s)
and 0.980 (6.4 km, 40 s), above ``cdp_upper_bound``'s 0.9165, and 0.895 at
0.8 km after 425 s, still rising; the certificate stays at the trivial 1.0. The integer model is tighter (receding-horizon paths
reach 0.756 and 0.755 of it at 0.8 and 1.6 km cells) but its optimum is not
proved at these sizes.

``method="effort"`` (:func:`effort_path_bound`) adds the sweep-effort budget
to the network: the area first swept in a window is at most ``2 r l_k``.
On the park it equals ``cdp_upper_bound`` to 1e-12 (0.916494 at 12.9, 9.7
and 6.4 km cells; 7 s, 19-39 s, ~8 min): the vehicles start on the trails, the
flow splits, and the budgets sum to the flight length, so the motion costs
nothing in any relaxation linear in the flow. What keeps real plans near
0.79 is that two connected 6.4 km swaths of 161 km cannot pass all 428 km
of trail; that is combinatorial (an integer property of the paths), and
no budget per window sees it: a trail crossed across the swath adds up to
``2 sqrt(2 r l)`` of new trail in a window, more than ``l``. Treating the
trail hikers rigorously as mass on lines (the trail density smoothed over a
disk of radius ``rho`` and the footprint grown by ``rho``) loosens the
effort bound to about 0.95 of the mass or more for ``rho`` of 1 to 9 km (a
rough computation). Moving targets (Chapter 3) have no effort model that is
a bound (``cdp_upper_bound``'s docstring), and the sample relaxation is
exactly the trivial 1.0 there (a 1,000-target sample at 2.9 km cells: the
master LP meets the Lagrangian at 1.0 in 5 s, while the model's greedy
integer paths reach 0.466). The bounds here are valid certificates, not yet
tight ones.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from trajopt_sat.planning import (Planner, PlanningProblem, PlanResult, Status, nonnegative, nonnegative_int,
                                  positive_int)
from trajopt_sat.scenario import Scenario
from trajopt_sat.targets import ROAD, TargetSet
from trajopt_sat.paths import Path, Plan
from trajopt_sat.steering import follow_route

#: king moves (di, dj), staying first
MOVES = tuple((di, dj) for di in (0, -1, 1) for dj in (0, -1, 1))
METHODS = ("lagrangian", "cvxpy", "effort")
DETECTIONS = ("definite", "exponential")


# ---------------------------------------------------------------------------
# the network


@dataclass(frozen=True, eq=False)
class FlowGrid:
    """The time-expanded network.

    cell : side of a cell, m; nx, ny : cells east, north; period : T, s;
    n_periods : P (boundaries 0..P); present : (P+1, ny*nx) bool nodes;
    starts : (U,) start cell per vehicle; ends : (U, ny*nx) bool end cells
    or None (free end); v_max : m/s; bounds : region (xmin, xmax, ymin, ymax).
    """

    cell: float
    nx: int
    ny: int
    period: float
    n_periods: int
    present: np.ndarray
    starts: np.ndarray
    ends: np.ndarray | None
    v_max: float
    bounds: tuple[float, float, float, float]

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    @property
    def boundary_times(self) -> np.ndarray:
        return self.period * np.arange(self.n_periods + 1)

    def centres(self) -> np.ndarray:
        """(ny*nx, 2) cell centres, m (clipped into the region for partial cells)."""
        x0, x1, y0, y1 = self.bounds
        jj, ii = np.meshgrid(np.arange(self.nx), np.arange(self.ny))
        cx = np.minimum(x0 + (jj.ravel() + 0.5) * self.cell, 0.5 * (x0 + jj.ravel() * self.cell + x1))
        cy = np.minimum(y0 + (ii.ravel() + 0.5) * self.cell, 0.5 * (y0 + ii.ravel() * self.cell + y1))
        return np.column_stack([cx, cy])

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        x0, _, y0, _ = self.bounds
        j = np.clip(((xy[..., 0] - x0) // self.cell).astype(np.int64), 0, self.nx - 1)
        i = np.clip(((xy[..., 1] - y0) // self.cell).astype(np.int64), 0, self.ny - 1)
        return i * self.nx + j

    def arcs(self) -> tuple[np.ndarray, np.ndarray]:
        """(A,) tail and head cells of every king move inside the grid."""
        ii, jj = np.divmod(np.arange(self.n_cells), self.nx)
        tails, heads = [], []
        for di, dj in MOVES:
            ok = (ii + di >= 0) & (ii + di < self.ny) & (jj + dj >= 0) & (jj + dj < self.nx)
            tails.append(np.flatnonzero(ok))
            heads.append((ii[ok] + di) * self.nx + jj[ok] + dj)
        return np.concatenate(tails), np.concatenate(heads)


def flow_grid(scenario: Scenario, *, cell: float | None = None, period: float | None = None,
              ends=None) -> FlowGrid:
    """The network of ``scenario``: cell side ``cell`` m (default: the map's), period ``period`` s
    (default and largest: ``cell / v_max``); ``ends``: None, or per vehicle an (M, 2) array of end points
    (m) whose cells are the allowed end cells."""
    w = scenario.world
    c = float(w.cell_size if cell is None else cell)
    if not (math.isfinite(c) and c > 0):
        raise ValueError(f"cell must be a positive length (m), got {cell!r}")
    v_max = float(scenario.team.speeds.max())
    T = c / v_max if period is None else float(period)
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"period must be positive (s), got {period!r}")
    if v_max * T > c * (1 + 1e-12):
        raise ValueError(f"period {T:g} s is too long for cells of {c:g} m: one period's flight "
                         f"({v_max * T:g} m) must not exceed the cell side")
    x0, x1, y0, y1 = scenario.bounds
    nx, ny = int(math.ceil((x1 - x0) / c - 1e-9)), int(math.ceil((y1 - y0) / c - 1e-9))
    P = int(math.ceil(scenario.duration / T - 1e-9))
    present = np.ones((P + 1, ny * nx), dtype=bool)
    if scenario.threats:
        jj, ii = np.meshgrid(np.arange(nx), np.arange(ny))
        xa, xb = x0 + jj.ravel() * c, np.minimum(x0 + (jj.ravel() + 1) * c, x1)
        ya, yb = y0 + ii.ravel() * c, np.minimum(y0 + (ii.ravel() + 1) * c, y1)
        tk = T * np.arange(P + 1)
        for th in scenario.threats:
            px, py = th.position
            far = np.hypot(np.maximum(np.abs(xa - px), np.abs(xb - px)), np.maximum(np.abs(ya - py), np.abs(yb - py)))
            inside = far < th.radius
            present[np.ix_(tk >= th.appears_at - 1e-9, inside)] = False
    grid0 = FlowGrid(c, nx, ny, T, P, present, np.zeros(0, dtype=np.int64), None, v_max, scenario.bounds)
    starts = grid0.cell_of(scenario.team.starts)
    if not present[0, starts].all():
        raise ValueError("a vehicle starts in a cell inside an active threat's kill radius")
    end_mask = None
    if ends is not None:
        if len(ends) != len(scenario.vehicles):
            raise ValueError(f"ends: one array of end points per vehicle ({len(scenario.vehicles)}), got {len(ends)}")
        end_mask = np.zeros((len(ends), ny * nx), dtype=bool)
        for u, e in enumerate(ends):
            e = np.atleast_2d(np.asarray(e, dtype=float))
            end_mask[u, grid0.cell_of(e)] = True
    return FlowGrid(c, nx, ny, T, P, present, starts.astype(np.int64), end_mask, v_max, scenario.bounds)


# ---------------------------------------------------------------------------
# targets as units of mass with a reach


@dataclass(frozen=True, eq=False)
class Units:
    """Units of target mass: mass (M,), points (S, M, 2) m and reach (S, M) m, S = 1 (stationary) or P+1;
    q (S, M) detection probability of one visit of a window; source : a label."""

    mass: np.ndarray
    points: np.ndarray
    reach: np.ndarray
    q: np.ndarray
    source: str

    @property
    def stationary(self) -> bool:
        return self.points.shape[0] == 1


def _footprint(scenario: Scenario, alt: np.ndarray) -> np.ndarray:
    h = float(scenario.team.altitudes.max())
    return np.asarray(scenario.sensor.detection_range(h - np.asarray(alt, dtype=float)), dtype=float)


def prior_units(scenario: Scenario, grid: FlowGrid, *, piece: float | None = None, slack: bool = True) -> Units:
    """Stationary prior units: trail pieces (<= ``piece`` m, default a quarter cell of the map) with the
    road share by length, and each other class's mass at cell centres (reach + the half diagonal).

    Detection is certain per visit (q = 1 where P_D > 0): the definite-range form. ``slack=False``
    gives the bare footprint radius (a planning model, not a bound). Raises ValueError for moving
    targets (use :func:`sample_units`).
    """
    if scenario.motion.max_speed > 0:
        raise ValueError("prior_units needs stationary targets; moving ones enter through sample_units")
    w = scenario.world
    c = w.cell_size
    piece = 0.25 * c if piece is None else float(piece)
    shares = scenario.prior.effective_shares(w)
    masks = scenario.prior.class_masks(w)
    class_mass = scenario.prior.class_mass(w)
    half_window = 0.5 * grid.period * grid.v_max if slack else 0.0
    grow = 1.0 if slack else 0.0
    pts, mass, reach = [], [], []
    alt = w.altitude.ravel()
    centres = w.cell_centres().reshape(-1, 2)
    for cls, share in shares.items():
        if cls == ROAD:
            total = float(w.road_lengths.sum())
            for line in w.roads:
                seg = np.diff(line, axis=0)
                for a, d in zip(line[:-1], seg):
                    L = float(np.hypot(*d))
                    if L <= 0:
                        continue
                    n = max(1, int(math.ceil(L / piece)))
                    t = (np.arange(n) + 0.5) / n
                    p = a + t[:, None] * d
                    pts.append(p)
                    mass.append(np.full(n, share * L / n / total))
                    reach.append(_footprint(scenario, w.altitude_at(p)) + grow * 0.5 * L / n)
        else:
            m = masks[cls].ravel()
            if not m.any():
                continue
            pts.append(centres[m])
            mass.append(class_mass[cls].ravel()[m])
            reach.append(_footprint(scenario, alt[m]) + grow * c / math.sqrt(2))
    pts_a = np.concatenate(pts)
    mass_a = np.concatenate(mass)
    reach_a = np.concatenate(reach) + half_window
    pd = getattr(scenario.sensor, "pd_value", None)
    q = np.full(mass_a.shape, 1.0 if pd is None or pd > 0 else 0.0)
    return Units(mass_a, pts_a[None], reach_a[None], q[None], "prior")


def sample_units(scenario: Scenario, grid: FlowGrid, targets: TargetSet, *, pd: str = "certain",
                 slack: bool = True) -> Units:
    """One unit of mass 1/N per target of ``targets`` (on ``scenario``'s time grid), reach per boundary.

    pd : ``"certain"`` (q = 1 where a look can detect: a bound on the evaluator's CDP of this sample
    for every draw) or ``"expected"`` (q = 1 - prod(1 - P_D) over the window's looks: a bound on
    the expected CDP over the draws).
    """
    if pd not in ("certain", "expected"):
        raise ValueError(f"pd must be 'certain' or 'expected', got {pd!r}")
    if targets.n_steps != scenario.n_steps:
        raise ValueError(f"targets have {targets.n_steps} steps, the scenario grid {scenario.n_steps}")
    w = scenario.world
    t = targets.times
    kof = np.minimum(np.rint(t / grid.period).astype(np.int64), grid.n_periods)  # window of each look
    off = np.abs(t - grid.period * kof) if slack else np.zeros_like(t)
    pos = targets.positions.astype(float)  # (K, N, 2)
    N = targets.n
    stationary = bool(np.all(targets.speeds == 0))
    alt = w.altitude.ravel()[w.flat_index(pos)]  # (K, N)
    r = _footprint(scenario, alt)
    pdv = np.asarray(scenario.sensor.detection_probability(targets.terrain, targets.on_road_steps), dtype=float)
    r = np.where(pdv > 0, r, -np.inf)
    S = 1 if stationary else grid.n_periods + 1
    reach = np.full((S, N), -np.inf)
    miss = np.ones((S, N))
    bpos = np.empty((S, N, 2))
    if stationary:
        bpos[0] = pos[0]
        reach[0] = np.max(r + grid.v_max * off[:, None], axis=0)
        if pd == "expected":
            # a stationary unit's window at boundary k: the looks of that window (the largest over windows)
            logmiss = np.zeros((grid.n_periods + 1, N))
            np.add.at(logmiss, kof, np.log(np.clip(1 - pdv, 1e-300, 1)))
            miss[0] = np.exp(logmiss.max(axis=0))
    else:
        tk = grid.boundary_times
        # position at each boundary: the look nearest to it (boundaries past the end: the last)
        near = np.clip(np.rint(tk / scenario.dt).astype(np.int64), 0, scenario.n_steps - 1)
        bpos[:] = pos[near]
        drift = np.hypot(*(pos - bpos[kof]).transpose(2, 0, 1)) if slack else 0.0  # (K, N)
        np.maximum.at(reach, kof, r + grid.v_max * off[:, None] + drift)
        if pd == "expected":
            logmiss = np.zeros((S, N))
            np.add.at(logmiss, kof, np.log(np.clip(1 - pdv, 1e-300, 1)))
            miss = np.exp(logmiss)
    q = np.where(np.isfinite(reach), 1.0 - miss if pd == "expected" else 1.0, 0.0)
    reach = np.where(np.isfinite(reach), reach, 0.0)
    return Units(np.full(N, 1.0 / N), bpos, reach, q, f"sample of {N}")


def reach_matrix(grid: FlowGrid, points: np.ndarray, reach: np.ndarray, *, to_centre: bool = False) -> sp.csr_matrix:
    """(M, ny*nx) 0/1 CSR: cell C reaches unit n when ``dist(point_n, square C) < reach_n`` (or the
    distance to C's centre, ``to_centre``: a planning model, not a bound)."""
    pts = np.asarray(points, dtype=float)
    rho = np.asarray(reach, dtype=float)
    M = pts.shape[0]
    c = grid.cell
    x0, x1, y0, y1 = grid.bounds
    own = grid.cell_of(pts)
    oi, oj = np.divmod(own, grid.nx)
    Kr = int(math.ceil(float(rho.max(initial=0.0)) / c)) + 1
    rows, cols = [], []
    for di in range(-Kr, Kr + 1):
        for dj in range(-Kr, Kr + 1):
            ci, cj = oi + di, oj + dj
            ok = (ci >= 0) & (ci < grid.ny) & (cj >= 0) & (cj < grid.nx) & (rho > 0)
            xa, xb = x0 + cj * c, np.minimum(x0 + (cj + 1) * c, x1)
            ya, yb = y0 + ci * c, np.minimum(y0 + (ci + 1) * c, y1)
            if to_centre:
                dx, dy = 0.5 * (xa + xb) - pts[:, 0], 0.5 * (ya + yb) - pts[:, 1]
            else:
                dx = np.maximum(np.maximum(xa - pts[:, 0], pts[:, 0] - xb), 0.0)
                dy = np.maximum(np.maximum(ya - pts[:, 1], pts[:, 1] - yb), 0.0)
            ok &= dx * dx + dy * dy < rho * rho
            idx = np.flatnonzero(ok)
            rows.append(idx)
            cols.append(ci[idx] * grid.nx + cj[idx])
    r = np.concatenate(rows)
    cc = np.concatenate(cols)
    return sp.csr_matrix((np.ones(r.size), (r, cc)), shape=(M, grid.n_cells))


@dataclass(frozen=True, eq=False)
class FlowModel:
    """A network and its units: A[s] (M, cells) reach matrices (s = 0 for stationary, else per boundary),
    weighted by q (the detection probability of one visit)."""

    grid: FlowGrid
    units: Units
    A: tuple[sp.csr_matrix, ...]
    pairs: tuple | None = None
    A0csc: sp.csc_matrix | None = None

    def a(self, k: int) -> sp.csr_matrix:
        return self.A[0] if len(self.A) == 1 else self.A[k]


def flow_model(grid: FlowGrid, units: Units, *, entry: bool = True, to_centre: bool = False) -> FlowModel:
    """The reach matrices; ``entry``: stationary units with q in {0, 1} earn on entering a reach (tighter);
    ``to_centre``: see :func:`reach_matrix`."""
    mats = []
    for s in range(units.points.shape[0]):
        A = reach_matrix(grid, units.points[s], units.reach[s], to_centre=to_centre)
        mats.append(sp.diags(units.q[s]) @ A if np.any(units.q[s] != 1) else A)
    model = FlowModel(grid, units, tuple(sp.csr_matrix(m) for m in mats))
    if entry and len(mats) == 1:
        model = FlowModel(grid, units, model.A, _pair_matrices(model), model.A[0].tocsc())
    return model


# ---------------------------------------------------------------------------
# longest paths over the time-expanded network


def longest_path(grid: FlowGrid, reward: np.ndarray, u: int, shared: np.ndarray | None = None, *,
                 stay: bool = True, diagonal: bool = True) -> tuple[float, np.ndarray]:
    """Best reward of one path of vehicle ``u`` and its cells (P+1,) (-1 after a free end).

    reward : (P+1, cells) earned at each node a path is in; shared : None, or (9, cells) the part of
    the reward of the node reached by move ``d`` from cell ``C`` already earned at ``C`` (the entry
    form: a unit counts when the path enters its reach, so staying earns nothing); stay : False
    leaves out the staying move (a planning model: a fixed-wing vehicle cannot hover); diagonal :
    False leaves out the diagonal moves (a planning model whose every move is one cell side, flown
    in one period when ``v T = c``).
    """
    P = grid.n_periods
    ny, nx = grid.ny, grid.nx
    R = np.where(grid.present, reward, -np.inf).reshape(P + 1, ny, nx)
    S = None if shared is None else shared.reshape(len(MOVES), ny, nx)
    free = grid.ends is None
    W = np.empty((P + 1, ny, nx))  # best reward after reaching (C, k), excluding the node's own
    choice = np.zeros((P + 1, ny, nx), dtype=np.int8)  # 0..8 a move, 9 stop
    W[P] = 0.0 if free else np.where(grid.ends[u].reshape(ny, nx), 0.0, -np.inf)
    choice[P] = 9
    pad = np.full((ny + 2, nx + 2), -np.inf)
    for k in range(P - 1, -1, -1):
        pad[1:-1, 1:-1] = R[k + 1] + W[k + 1]
        best = np.full((ny, nx), 0.0 if free else -np.inf)
        arg = np.full((ny, nx), 9, dtype=np.int8)
        for m, (di, dj) in enumerate(MOVES):
            if (not stay and m == 0) or (not diagonal and di != 0 and dj != 0):
                continue
            cand = pad[1 + di:1 + di + ny, 1 + dj:1 + dj + nx]
            if S is not None:
                cand = cand - S[m]
            better = cand > best
            best = np.where(better, cand, best)
            arg[better] = m
        W[k] = best
        choice[k] = arg
    s = int(grid.starts[u])
    val = float(R[0].ravel()[s] + W[0].ravel()[s])
    cells = np.full(P + 1, -1, dtype=np.int64)
    i, j = divmod(s, nx)
    for k in range(P + 1):
        cells[k] = i * nx + j
        m = int(choice[k, i, j])
        if m == 9:
            break
        i, j = i + MOVES[m][0], j + MOVES[m][1]
    return val, cells


def _shift_columns(grid: FlowGrid, d: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Cells C whose move ``d`` stays in the grid, and C + d."""
    ii, jj = np.divmod(np.arange(grid.n_cells), grid.nx)
    ok = (ii + d[0] >= 0) & (ii + d[0] < grid.ny) & (jj + d[1] >= 0) & (jj + d[1] < grid.nx)
    src = np.flatnonzero(ok)
    return src, (ii[ok] + d[0]) * grid.nx + jj[ok] + d[1]


def _pair_matrices(model: FlowModel) -> tuple[sp.csc_matrix, ...] | None:
    """Stationary certain detection: per move d, (M, cells) with entry [n, C] = A[n, C] A[n, C + d]."""
    if len(model.A) != 1 or np.any((model.units.q != 0) & (model.units.q != 1)):
        return None
    A = model.A[0].tocsc()
    n = model.grid.n_cells
    Az = sp.hstack([A, sp.csc_matrix((A.shape[0], 1))], format="csc")  # a zero column at index n
    out = []
    for d in MOVES:
        src, dst = _shift_columns(model.grid, d)
        idx = np.full(n, n)
        idx[src] = dst
        out.append(A.multiply(Az[:, idx]).tocsc())
    return tuple(out)


def _rewards(model: FlowModel, mu: np.ndarray) -> np.ndarray:
    g = model.grid
    if len(model.A) == 1:
        return np.broadcast_to(model.A[0].T @ mu, (g.n_periods + 1, g.n_cells))
    return np.stack([a.T @ mu for a in model.A])


def _shared(model: FlowModel, mu: np.ndarray) -> np.ndarray | None:
    pairs = model.pairs
    if pairs is None:
        return None
    return np.stack([b.T @ mu for b in pairs])


def coverage(model: FlowModel, paths) -> np.ndarray:
    """(M,) how many times ``paths`` (each (P+1,) cells, -1 = stopped) earn each unit: entries into its
    reach (stationary, certain detection: the entry form) or summed q over the visits."""
    tot = np.zeros(model.units.mass.size)
    for cells in paths:
        ks = np.flatnonzero(cells >= 0)
        if len(model.A) == 1:
            if model.pairs is not None:
                cols = model.A0csc[:, cells[ks]].toarray()  # (M, visits)
                tot += cols[:, 0] + np.maximum(0.0, np.diff(cols, axis=1)).sum(axis=1)
            else:
                cnt = np.bincount(cells[ks], minlength=model.grid.n_cells).astype(float)
                tot += model.A[0] @ cnt
        else:
            for k in ks:
                tot += model.A[k][:, int(cells[k])].toarray().ravel()
    return tot


def path_value(model: FlowModel, paths, *, detection: str = "definite") -> float:
    """The model's CDP of integer cell paths: sum m_n min(1, cov_n) (definite) or 1 - exp(-w cov)."""
    if detection == "definite":
        return float(model.units.mass @ np.minimum(1.0, coverage(model, paths)))
    # exponential: visits' log-miss summed (q per visit)
    logmiss = np.zeros(model.units.mass.size)
    for cells in paths:
        for k in np.flatnonzero(cells >= 0):
            a = model.a(int(k))[:, int(cells[k])].toarray().ravel()
            logmiss += np.log(np.clip(1 - a, 1e-300, 1))
    return float(model.units.mass @ (1 - np.exp(logmiss)))


@dataclass
class Lagrangian:
    """State of the subgradient descent on the dual: best dual bound, best primal paths and value."""

    bound: float = math.inf
    primal: float = -math.inf
    paths: list = field(default_factory=list)
    iterations: int = 0
    master: float = -math.inf
    history: list = field(default_factory=list)


def greedy_paths(model: FlowModel, weights: np.ndarray) -> list[np.ndarray]:
    """One path per vehicle in turn, each the longest path for ``weights`` on the units the earlier ones
    have not covered."""
    w = np.array(weights, dtype=float)
    paths = []
    covered = np.zeros(w.size)
    for u in range(len(model.grid.starts)):
        wu = w * np.maximum(0.0, 1 - covered)
        _, cells = longest_path(model.grid, _rewards(model, wu), u, _shared(model, wu))
        paths.append(cells)
        covered = np.minimum(1.0, coverage(model, paths))
    return paths


def reweighted_paths(model: FlowModel, weights: np.ndarray, *, rounds: int = 6, order=None,
                     stay: bool = True) -> list[np.ndarray]:
    """A primal heuristic: vehicles in ``order`` one after another, each on the units the earlier ones
    left; a vehicle's path is re-solved ``rounds`` times with each unit's weight divided by the
    number of times the last path earned it (so a unit is worth its mass once, not once per visit),
    keeping the path of best true coverage."""
    m = np.array(weights, dtype=float)
    U = len(model.grid.starts)
    order = list(range(U)) if order is None else list(order)
    paths: list = [None] * U
    covered = np.zeros(m.size)
    for u in order:
        wu = m * (1 - covered)
        w_eff = wu.copy()
        best, best_cells = -1.0, None
        for _ in range(rounds):
            _, cells = longest_path(model.grid, _rewards(model, w_eff), u, _shared(model, w_eff), stay=stay)
            c = coverage(model, [cells])
            v = float(wu @ np.minimum(1.0, c))
            if v > best + 1e-15:
                best, best_cells = v, cells
            w_eff = np.where(c > 1, wu / np.maximum(c, 1.0), wu)
        paths[u] = best_cells
        covered = np.minimum(1.0, coverage(model, [p for p in paths if p is not None]))
    return paths


def receding_paths(model: FlowModel, weights: np.ndarray, *, horizon: int = 20, commit: int = 4,
                   stay: bool = False, diagonal: bool = True) -> list[np.ndarray]:
    """A primal heuristic: the vehicles take turns; each plans the longest path over the next
    ``horizon`` periods for the mass no vehicle has covered yet, flies its first ``commit`` moves,
    and the covered units are taken off (stationary units only)."""
    g = model.grid
    if len(model.A) != 1:
        raise ValueError("receding_paths needs stationary units")
    U = len(g.starts)
    P = g.n_periods
    A = model.A0csc if model.A0csc is not None else model.A[0].tocsc()
    left = np.array(weights, dtype=float)
    paths = [np.full(P + 1, -1, dtype=np.int64) for _ in range(U)]
    for u in range(U):
        paths[u][0] = g.starts[u]
        left[A[:, [int(g.starts[u])]].toarray().ravel() > 0] = 0.0
    k = 0
    while k < P:
        H = min(horizon, P - k)
        for u in range(U):
            cur = int(paths[u][k])
            sub = FlowGrid(g.cell, g.nx, g.ny, g.period, H, g.present[k:k + H + 1], np.array([cur]), None,
                           g.v_max, g.bounds)
            R = np.broadcast_to(model.A[0].T @ left, (H + 1, g.n_cells))
            _, cells = longest_path(sub, R, 0, _shared(model, left), stay=stay, diagonal=diagonal)
            n = min(commit, H)
            step = cells[1:n + 1]
            if np.any(step < 0):  # nothing left to earn ahead: keep to the last cell reached
                last = int(cells[np.flatnonzero(cells >= 0)[-1]])
                step = np.where(step >= 0, step, last)
            paths[u][k + 1:k + 1 + n] = step
            hit = np.asarray(A[:, step].sum(axis=1)).ravel() > 0
            left[hit] = 0.0
        k += min(commit, H)
    return paths


def lagrangian_bound(model: FlowModel, *, iterations: int = 200, seconds: float | None = None,
                     tol: float = 1e-4, state: Lagrangian | None = None) -> Lagrangian:
    """The definite-form relaxation by column generation (Dantzig-Wolfe), with its Lagrangian bound.

    Restricted master LP (HiGHS): ``max sum m_n y_n`` s.t. ``y_n <= sum_p lambda_p cov_{p,n}``,
    ``y <= 1``, ``sum_p lambda_{u,p} = 1`` per vehicle over its generated paths. Its duals ``mu`` on
    the coverage rows price the next path of each vehicle (a longest path, :func:`longest_path`), and
    ``L(mu) = sum_n max(0, m_n - mu_n) + sum_u longest_path_u(mu)`` is an upper bound for every ``mu``
    (weak duality); the smallest is kept. The master's value is a lower bound on the relaxation;
    they meet at its optimum. The best integer cell paths (the greedy heuristic on the master's
    duals and on the mass) are kept as the primal.
    """
    from scipy.optimize import linprog

    st = state or Lagrangian()
    m = model.units.mass
    M = m.size
    U = len(model.grid.starts)
    t0 = time.perf_counter()
    cols: list[tuple[int, np.ndarray]] = []  # (vehicle, coverage (M,))
    keys: set = set()

    def add(u: int, cells: np.ndarray) -> bool:
        key = (u, cells.tobytes())
        if key in keys:
            return False
        keys.add(key)
        cols.append((u, coverage(model, [cells])))
        return True

    def primal(cands) -> None:
        v = float(m @ np.minimum(1.0, coverage(model, cands)))
        if v > st.primal:
            st.primal, st.paths = v, [np.array(c) for c in cands]

    g0 = greedy_paths(model, m)
    primal(g0)
    for u, c in enumerate(g0):
        add(u, c)
    mu = m.copy()
    for it in range(iterations):
        R = _rewards(model, mu)
        Sh = _shared(model, mu)
        vals, paths = zip(*(longest_path(model.grid, R, u, Sh) for u in range(U)))
        L = float(np.sum(np.maximum(0.0, m - mu)) + sum(vals))
        st.bound = min(st.bound, L)
        new = [add(u, c) for u, c in enumerate(paths)]
        if it > 0 and (not any(new) or st.bound - st.master <= tol * max(st.bound, 1e-12)):
            st.history.append((L, st.master, st.primal))
            break
        if it % 3 == 0:
            primal(greedy_paths(model, mu))
        # restricted master: variables [lambda (n_cols), y (M)], minimise -m y
        n = len(cols)
        cov = sp.csr_matrix(np.stack([c for _, c in cols], axis=1)) if n else None
        A_ub = sp.hstack([-cov, sp.identity(M)], format="csr")
        owner = np.array([u for u, _ in cols])
        A_eq = sp.hstack([sp.csr_matrix((np.ones(n), (owner, np.arange(n))), shape=(U, n)),
                          sp.csr_matrix((U, M))], format="csr")
        res = linprog(np.concatenate([np.zeros(n), -m]), A_ub=A_ub, b_ub=np.zeros(M), A_eq=A_eq,
                      b_eq=np.ones(U), bounds=[(0, None)] * n + [(0, 1)] * M, method="highs")
        master = -float(res.fun)
        mu = np.clip(-np.asarray(res.ineqlin.marginals), 0.0, m)
        st.history.append((L, master, st.primal))
        st.iterations += 1
        st.master = max(st.master, master)
        if seconds is not None and time.perf_counter() - t0 > seconds:
            break
    return st


# ---------------------------------------------------------------------------
# cvxpy (node-arc form)


def _cvxpy_problem(model: FlowModel, detection: str):
    import cvxpy as cp

    g = model.grid
    tails, heads = g.arcs()
    P, n = g.n_periods, g.n_cells
    U = len(g.starts)
    keep = []  # arcs (k, a) with both nodes present
    for k in range(P):
        ok = g.present[k, tails] & g.present[k + 1, heads]
        keep.append(np.flatnonzero(ok))
    nvar = sum(k.size for k in keep)
    f = cp.Variable((U, nvar), nonneg=True)
    stop = cp.Variable((U, (P + 1) * n), nonneg=True)
    # incidence: node (k, c) index k*n + c
    col, row_out, row_in = [], [], []
    base = 0
    for k in range(P):
        a = keep[k]
        col.append(base + np.arange(a.size))
        row_out.append(k * n + tails[a])
        row_in.append((k + 1) * n + heads[a])
        base += a.size
    col_a, out_a, in_a = np.concatenate(col), np.concatenate(row_out), np.concatenate(row_in)
    N_nodes = (P + 1) * n
    Out = sp.csr_matrix((np.ones(nvar), (out_a, col_a)), shape=(N_nodes, nvar))
    In = sp.csr_matrix((np.ones(nvar), (in_a, col_a)), shape=(N_nodes, nvar))
    cons = []
    visits = []
    for u in range(U):
        supply = np.zeros(N_nodes)
        supply[int(g.starts[u])] = 1.0
        # inflow + supply = outflow + stop at every node; absent nodes carry nothing
        cons.append(In @ f[u] + supply == Out @ f[u] + stop[u])
        absent = np.flatnonzero(~g.present.ravel())
        if absent.size:
            cons.append(stop[u][absent] == 0)
        if g.ends is not None:
            allowed = np.zeros(N_nodes, dtype=bool)
            allowed[P * n:] = g.ends[u]
            cons.append(stop[u][np.flatnonzero(~allowed)] == 0)
        visits.append(stop[u] + Out @ f[u])  # flow through each node
    vis = sum(visits)
    if len(model.A) == 1:
        Z = sp.kron(np.ones((1, P + 1)), sp.identity(n), format="csr")  # node -> cell
        cov = model.A[0] @ (Z @ vis)
    else:
        big = sp.hstack([model.A[k] for k in range(P + 1)], format="csr")  # (M, (P+1) n)
        cov = big @ vis
    m = model.units.mass
    if detection == "definite":
        y = cp.Variable(m.size)
        cons += [y <= 1, y <= cov, y >= 0]
        obj = cp.Maximize(m @ y)
    else:
        # with q the per-visit probability, A holds q; use w = -ln(1 - q) instead
        if len(model.A) == 1:
            Aw = model.A[0].copy()
            Aw.data = -np.log(np.clip(1 - Aw.data, 1e-12, 1))
            covw = Aw @ (Z @ vis)
        else:
            mats = []
            for k in range(P + 1):
                a = model.A[k].copy()
                a.data = -np.log(np.clip(1 - a.data, 1e-12, 1))
                mats.append(a)
            covw = sp.hstack(mats, format="csr") @ vis
        obj = cp.Maximize(m @ (1 - cp.exp(-covw)))
    return cp.Problem(obj, cons), f, stop


@dataclass(frozen=True)
class PathBoundResult:
    """The path-constrained bound: value, status, how it was computed and the solver's own report.

    value : upper bound on CDP; status : ``"optimal"`` / cvxpy's status / ``"iteration_limit"`` (the
    Lagrangian's best value, still a bound, above the master LP's by ``report["gap"]``); primal : the
    best integer cell paths' model value found by the greedy heuristic; report : the solver's
    statistics.
    """

    value: float
    status: str
    method: str
    solver: str
    detection: str
    time: float
    primal: float
    cell: float
    period: float
    n_periods: int
    units: str
    report: dict

    def to_dict(self) -> dict:
        return {"value": self.value, "status": self.status, "method": self.method, "solver": self.solver,
                "detection": self.detection, "time": self.time, "primal": self.primal, "cell_m": self.cell,
                "period_s": self.period, "periods": self.n_periods, "units": self.units, "report": self.report}


def cdp_path_bound(scenario: Scenario, *, targets: TargetSet | None = None, cell: float | None = None,
                   period: float | None = None, ends=None, method: str = "lagrangian", solver: str = "CLARABEL",
                   detection: str = "definite", pd: str = "certain", iterations: int = 200,
                   seconds: float | None = None, model: FlowModel | None = None,
                   **solver_options) -> PathBoundResult:
    """Upper bound on the CDP of every flyable plan of ``scenario`` that respects motion (module doc).

    targets : None (stationary prior: :func:`prior_units`) or a sample on the scenario's grid
    (:func:`sample_units`, ``pd``); cell, period, ends : :func:`flow_grid`; method : ``"lagrangian"``
    (``iterations``/``seconds`` of subgradient descent) or ``"cvxpy"`` (``solver``: CLARABEL, SCS...,
    ``solver_options`` to ``Problem.solve``); detection : ``"definite"`` or ``"exponential"``
    (cvxpy only). ``model`` reuses a built :class:`FlowModel`. ``method="effort"``: the network combined
    with the sweep-effort budget (:func:`effort_path_bound`; prior of stationary targets, ``seconds`` the
    HiGHS time limit).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {METHODS}")
    if detection not in DETECTIONS:
        raise ValueError(f"unknown detection model {detection!r}; expected one of {DETECTIONS}")
    if method == "lagrangian" and detection != "definite":
        raise ValueError("the Lagrangian method solves the definite form; use method='cvxpy' for 'exponential'")
    if method == "effort":
        if targets is not None or ends is not None or model is not None or detection != "definite":
            raise ValueError("method='effort' takes the prior of stationary targets, free ends and the definite "
                             "form (no targets, ends, model or detection='exponential')")
        return effort_path_bound(scenario, cell=cell, period=period, time_limit=seconds)
    t0 = time.perf_counter()
    if model is None:
        grid = flow_grid(scenario, cell=cell, period=period, ends=ends)
        units = prior_units(scenario, grid) if targets is None else sample_units(scenario, grid, targets, pd=pd)
        model = flow_model(grid, units)
    grid = model.grid
    t_build = time.perf_counter() - t0
    if method == "lagrangian":
        st = lagrangian_bound(model, iterations=iterations, seconds=seconds)
        el = time.perf_counter() - t0
        status = "optimal" if st.bound - st.master <= 1e-4 * st.bound else "iteration_limit"
        return PathBoundResult(min(1.0, st.bound), status, method, "colgen-dp", detection, el, st.primal,
                               grid.cell, grid.period, grid.n_periods, model.units.source,
                               {"iterations": st.iterations, "lagrangian": st.bound, "master": st.master,
                                "gap": st.bound - st.master,
                                "build_s": t_build})
    import cvxpy as cp

    name = str(solver).upper()
    if name not in cp.installed_solvers():
        raise ValueError(f"cvxpy solver {solver!r} is not installed; installed: {cp.installed_solvers()}")
    prob, f, stop = _cvxpy_problem(model, detection)
    try:
        prob.solve(solver=name, **solver_options)
    except cp.error.SolverError as exc:
        return PathBoundResult(float("nan"), f"solver_error: {exc}", method, name, detection,
                               time.perf_counter() - t0, float("nan"), grid.cell, grid.period, grid.n_periods,
                               model.units.source, {})
    el = time.perf_counter() - t0
    stats = prob.solver_stats
    rep = {"solve_time": getattr(stats, "solve_time", None), "iterations": getattr(stats, "num_iters", None),
           "variables": int(sum(v.size for v in prob.variables())), "build_s": t_build}
    val = float(prob.value) if prob.value is not None else float("nan")
    return PathBoundResult(val, str(prob.status), method, name, detection, el, float("nan"), grid.cell,
                           grid.period, grid.n_periods, model.units.source, rep)


# ---------------------------------------------------------------------------
# motion combined with the search-effort budget


def effort_path_bound(scenario: Scenario, *, cell: float | None = None, period: float | None = None,
                      time_limit: float | None = None) -> PathBoundResult:
    r"""The flow network combined with the sweep-effort budget of :func:`solvers.bounds.cdp_upper_bound`.

    Stationary targets; the effort model of ``cdp_upper_bound`` (each map cell's prior mass uniform over
    its area, found when its area is swept; certain detection within the footprint). Variables: the
    flow of the network (:func:`flow_grid`, all vehicles in one flow: the coverage below depends only
    on the total, and a total flow splits into one path per start), and ``z[U, k, C]``, the area of
    unit ``U`` (the map cells of one density inside one network cell) *first* swept in the window of
    boundary ``k`` by the vehicles in cell ``C``. Constraints, each holding for the plan's own cell
    path (so the LP value is at least its CDP in the model):

    * ``z[U, k, C] <= R[U, C] x[k, C]``: only cells of ``U`` within ``r + v_max T / 2`` of square ``C``
      (area ``R[U, C]``) can be swept in the window (``x`` the flow through the node);
    * ``sum_k,C z[U, k, C] <= area(U)``: an area is first swept once;
    * ``sum_U z[U, k, C] <= 2 r l_k x[k, C] + pi r^2 [k = 0, C a start]``: a curve ``x(t)`` extended by
      ``ds`` adds at most ``|D(x(s + ds), r) \ D(x(s), r)| <= 2 r ds`` to the area within ``r`` of it, so
      the area first swept in a window of flight length ``l_k`` is at most ``2 r l_k``, plus the
      initial disk (a footprint of one radius ``r``; with a footprint varying over the terrain the
      budget is ``2 r_max l_k + pi r_max^2`` per window and ``2 r_max L + pi r_max^2`` per vehicle over
      the mission, no longer by increments).

    Solved by HiGHS (``scipy.optimize.linprog``). Its value is at most ``cdp_upper_bound``'s (the
    budgets sum to its flight length) and lower when the flight to the rich cells costs effort; it
    inherits that bound's model, so for trail hikers (mass on lines, spread over the cell by the
    model) it is a bound in the same sense as ``cdp_upper_bound``, not beyond it.
    """
    from scipy.optimize import linprog

    t0 = time.perf_counter()
    if scenario.motion.max_speed > 0:
        raise ValueError("effort_path_bound needs stationary targets (the effort model is the prior's at t = 0)")
    g = flow_grid(scenario, cell=cell, period=period)
    w = scenario.world
    dens = scenario.density().ravel()
    rcell = np.max(scenario.sensor.detection_range(scenario.team.altitudes[:, None] - w.altitude.ravel()), axis=0)
    keep = np.flatnonzero((dens > 0) & (rcell > 0))
    r_max = float(rcell[keep].max())
    constant_r = bool(np.allclose(rcell[keep], r_max, rtol=1e-12, atol=0.0))
    v, T, P, n, D = g.v_max, g.period, g.n_periods, g.n_cells, scenario.duration
    cm = w.cell_size
    ii, jj = np.divmod(keep, w.shape[1])
    bx, by = jj * cm, ii * cm
    own = g.cell_of(np.column_stack([bx + cm / 2, by + cm / 2]))
    _, dcls = np.unique(np.round(dens[keep] / dens[keep].max(), 12), return_inverse=True)
    _, grp = np.unique(own * (dcls.max() + 1) + dcls, return_inverse=True)
    nU = int(grp.max()) + 1
    area = np.bincount(grp, minlength=nU) * cm * cm
    mass = np.bincount(grp, weights=dens[keep], minlength=nU)
    # R[U, C]: area of U's cells within r + v T / 2 of square C
    reach = rcell[keep] + 0.5 * v * T
    x0, x1, y0, y1 = g.bounds
    oi, oj = np.divmod(own, g.nx)
    Kr = int(math.ceil((float(reach.max()) + cm) / g.cell)) + 1
    rows, cols = [], []
    for di in range(-Kr, Kr + 1):
        for dj in range(-Kr, Kr + 1):
            ti, tj = oi + di, oj + dj
            ok = (ti >= 0) & (ti < g.ny) & (tj >= 0) & (tj < g.nx)
            xa, xb = x0 + tj * g.cell, np.minimum(x0 + (tj + 1) * g.cell, x1)
            ya, yb = y0 + ti * g.cell, np.minimum(y0 + (ti + 1) * g.cell, y1)
            dx = np.maximum(np.maximum(xa - (bx + cm), bx - xb), 0.0)
            dy = np.maximum(np.maximum(ya - (by + cm), by - yb), 0.0)
            idx = np.flatnonzero(ok & (dx * dx + dy * dy < reach * reach))
            rows.append(grp[idx])
            cols.append(ti[idx] * g.nx + tj[idx])
    rr, cc = np.concatenate(rows), np.concatenate(cols)
    R = sp.csr_matrix((np.full(rr.size, cm * cm), (rr, cc)), shape=(nU, n)).tocoo()
    R.sum_duplicates()
    # the network's arcs between present nodes; stops at present nodes
    tails, heads = g.arcs()
    keep_a = [np.flatnonzero(g.present[k, tails] & g.present[k + 1, heads]) for k in range(P)]
    a_k = np.concatenate([np.full(a.size, k) for k, a in enumerate(keep_a)])
    a_i = np.concatenate(keep_a)
    nf, N = a_i.size, (P + 1) * n
    out_node, in_node = a_k * n + tails[a_i], (a_k + 1) * n + heads[a_i]
    Out = sp.csr_matrix((np.ones(nf), (out_node, np.arange(nf))), shape=(N, nf))
    In = sp.csr_matrix((np.ones(nf), (in_node, np.arange(nf))), shape=(N, nf))
    supply = np.zeros(N)
    np.add.at(supply, g.starts, 1.0)
    nz = R.nnz
    nzv = nz * (P + 1)
    Aeq = sp.hstack([In - Out, -sp.identity(N), sp.csr_matrix((N, nzv))], format="csr")
    X = sp.hstack([Out, sp.identity(N)], format="csr")  # flow through each node
    kk = np.repeat(np.arange(P + 1), nz)
    ee = np.tile(np.arange(nz), P + 1)
    node_e = kk * n + R.col[ee]
    A1 = sp.hstack([-sp.diags(R.data[ee]) @ X[node_e], sp.identity(nzv)], format="csr")
    tk = g.boundary_times
    lk = v * np.clip(np.minimum(tk + T / 2, D) - np.maximum(tk - T / 2, 0.0), 0.0, None)
    cap = math.pi * r_max ** 2
    per_node = 2 * r_max * np.repeat(lk, n)
    S = sp.csr_matrix((np.ones(nzv), (node_e, np.arange(nzv))), shape=(N, nzv))
    A2 = sp.hstack([-sp.diags(per_node if constant_r else per_node + cap) @ X, S], format="csr")
    b2 = np.zeros(N)
    if constant_r:
        np.add.at(b2, g.starts, cap)
    A3 = sp.hstack([sp.csr_matrix((nU, nf + N)),
                    sp.csr_matrix((np.ones(nzv), (R.row[ee], np.arange(nzv))), shape=(nU, nzv))], format="csr")
    blocks, rhs = [A1, A2, A3], [np.zeros(nzv), b2, area]
    if not constant_r:
        L = float(scenario.team.speeds.sum() * D)
        blocks.append(sp.hstack([sp.csr_matrix((1, nf + N)), sp.csr_matrix(np.ones((1, nzv)))], format="csr"))
        rhs.append(np.array([2 * r_max * L + len(g.starts) * cap]))
    c = np.zeros(nf + N + nzv)
    c[nf + N:] = -(mass / area)[R.row[ee]]
    ub = np.full(c.size, np.inf)
    ub[nf:nf + N] = np.where(g.present.ravel(), np.inf, 0.0)
    opts = {} if time_limit is None else {"time_limit": float(time_limit)}
    t_build = time.perf_counter() - t0
    res = linprog(c, A_ub=sp.vstack(blocks, format="csr"), b_ub=np.concatenate(rhs), A_eq=Aeq, b_eq=-supply,
                  bounds=np.column_stack([np.zeros(c.size), ub]), method="highs", options=opts)
    el = time.perf_counter() - t0
    ok = res.status == 0
    # a solve stopped early (time limit) certifies nothing: value nan
    val = -float(res.fun) if ok else float("nan")
    rep = {"variables": int(c.size), "rows": int(A1.shape[0] + A2.shape[0] + A3.shape[0] + N), "units": nU,
           "r_max_m": r_max, "increments": constant_r, "build_s": t_build, "message": str(res.message)}
    return PathBoundResult(min(1.0, val) if ok else val, "optimal" if ok else f"highs_status_{res.status}",
                           "effort", "HIGHS", "definite", el, float("nan"), g.cell, g.period, g.n_periods,
                           "prior cells (effort model)", rep)


def milp_paths(model: FlowModel, *, time_limit: float | None = None, mip_rel_gap: float = 1e-4):
    """Solve the definite-form model as a MILP with HiGHS (scipy.optimize.milp): binary arcs and stops.

    Returns (paths, value, bound, gap, status message): the cell paths, the model's value, HiGHS's
    dual bound and relative gap at stop.
    """
    from scipy.optimize import Bounds, LinearConstraint, milp

    g = model.grid
    tails, heads = g.arcs()
    P, n = g.n_periods, g.n_cells
    U = len(g.starts)
    keep = [np.flatnonzero(g.present[k, tails] & g.present[k + 1, heads]) for k in range(P)]
    nA = sum(k.size for k in keep)
    N_nodes = (P + 1) * n
    col = np.concatenate([base + np.arange(k.size) for base, k in zip(np.cumsum([0] + [k.size for k in keep[:-1]]), keep)])
    out_a = np.concatenate([k_ * n + tails[a] for k_, a in enumerate(keep)])
    in_a = np.concatenate([(k_ + 1) * n + heads[a] for k_, a in enumerate(keep)])
    Out = sp.csr_matrix((np.ones(nA), (out_a, col)), shape=(N_nodes, nA))
    In = sp.csr_matrix((np.ones(nA), (in_a, col)), shape=(N_nodes, nA))
    M = model.units.mass.size
    nv_u = nA + N_nodes
    nvar = U * nv_u + M
    blocks, lo, hi = [], [], []
    visit_rows = []
    for u in range(U):
        supply = np.zeros(N_nodes)
        supply[int(g.starts[u])] = 1.0
        row = sp.hstack([In - Out, -sp.identity(N_nodes)])  # In f - Out f - stop = -supply
        blk = [sp.csr_matrix((N_nodes, nv_u))] * U + [sp.csr_matrix((N_nodes, M))]
        blk[u] = row
        blocks.append(sp.hstack(blk))
        lo.append(-supply)
        hi.append(-supply)
        vis = sp.hstack([Out, sp.identity(N_nodes)])  # node throughput
        vb = [sp.csr_matrix((N_nodes, nv_u))] * U
        vb[u] = vis
        visit_rows.append(sp.hstack(vb))
    V = sum(visit_rows)  # (N_nodes, U*nv_u)
    if len(model.A) == 1:
        Z = sp.kron(np.ones((1, P + 1)), sp.identity(n), format="csr")
        C = model.A[0] @ Z
    else:
        C = sp.hstack([model.A[k] for k in range(P + 1)], format="csr")
    cov = C @ V  # (M, U*nv_u)
    blocks.append(sp.hstack([-cov, sp.identity(M)]))  # y - cov <= 0
    lo.append(np.full(M, -np.inf))
    hi.append(np.zeros(M))
    A_all = sp.vstack(blocks, format="csr")
    ub = np.ones(nvar)
    stop_ok = np.ones(N_nodes, dtype=bool) if g.ends is None else np.zeros(N_nodes, dtype=bool)
    absent = ~g.present.ravel()
    for u in range(U):
        s_ok = stop_ok.copy()
        if g.ends is not None:
            s_ok[P * n:] = g.ends[u]
        s_ok &= ~absent
        ub[u * nv_u + nA: (u + 1) * nv_u] = s_ok.astype(float)
    integ = np.ones(nvar)
    integ[U * nv_u:] = 0
    c = np.zeros(nvar)
    c[U * nv_u:] = -model.units.mass
    opts = {"mip_rel_gap": mip_rel_gap, "disp": False}
    if time_limit is not None:
        opts["time_limit"] = max(1.0, float(time_limit))
    res = milp(c, constraints=LinearConstraint(A_all, np.concatenate(lo), np.concatenate(hi)),
               integrality=integ, bounds=Bounds(np.zeros(nvar), ub), options=opts)
    if res.x is None:
        return None, float("nan"), float("nan"), float("nan"), str(res.message)
    x = res.x
    paths = []
    for u in range(U):
        fu = x[u * nv_u: u * nv_u + nA] > 0.5
        cells = np.full(P + 1, -1, dtype=np.int64)
        cur = int(g.starts[u])
        cells[0] = cur
        arc_k = np.concatenate([np.full(k.size, k_) for k_, k in enumerate(keep)])
        arc_t = tails[np.concatenate(keep)]
        arc_h = heads[np.concatenate(keep)]
        for k in range(P):
            sel = np.flatnonzero(fu & (arc_k == k) & (arc_t == cur))
            if sel.size == 0:
                break
            cur = int(arc_h[sel[0]])
            cells[k + 1] = cur
        paths.append(cells)
    value = path_value(model, paths)
    bound = -float(getattr(res, "mip_dual_bound", np.nan))
    gap = float(getattr(res, "mip_gap", np.nan))
    return paths, value, bound, gap, str(res.message)


# ---------------------------------------------------------------------------
# cell paths -> flyable plans, and the planner


def cell_paths_to_plan(scenario: Scenario, grid: FlowGrid, paths, *, timed: bool = True) -> Plan:
    """Fly the cell paths flyably (turn rate, speed and region respected): ``timed``, the cell centres
    are waypoints due at the boundaries' steps (:func:`solvers.waypoints.repair_geometric`); else they
    are an ordered route flown at the vehicle's own speed (:func:`trajopt_sat.vehicles.follow_route`;
    the relaxed network moves faster on diagonals, so the route may be cut short)."""
    from solvers.waypoints import repair_geometric

    centres = grid.centres()
    if not timed:
        out = []
        for v, cells in zip(scenario.vehicles, paths):
            cl = np.array(cells)
            cl = cl[cl >= 0]
            cl = cl[np.concatenate([[True], np.diff(cl) != 0])]
            route = centres[cl[1:]] if cl.size > 1 else centres[cl]
            out.append(follow_route(v, route, scenario.n_steps, scenario.dt, scenario.bounds, cycle=False,
                                    capture=0.5 * grid.cell))
        return Plan(tuple(out), scenario.team.names)
    K = scenario.n_steps
    steps_all = np.clip(np.rint(grid.boundary_times / scenario.dt).astype(np.int64), 0, K - 1)
    U = len(scenario.vehicles)
    wp_steps = np.unique(steps_all[steps_all >= 1])
    wps = np.empty((1, U, wp_steps.size, 2))
    for u, cells in enumerate(paths):
        cl = np.array(cells)
        last = int(np.flatnonzero(cl >= 0)[-1])
        cl = np.where(cl >= 0, cl, cl[last])
        for j, s in enumerate(wp_steps):
            k = int(np.flatnonzero(steps_all == s)[-1])  # the latest boundary due at that step
            wps[0, u, j] = centres[cl[k]]
    P_, H_ = repair_geometric(scenario, wps, wp_steps)
    paths_out = tuple(Path(scenario.times, P_[0, u], H_[0, u]) for u in range(U))
    return Plan(paths_out, scenario.team.names)


class FlowPlanner(Planner):
    """Cell paths from the time-expanded flow model, flown by the geometric repair.

    The planning model is the network of :func:`flow_grid` with the bare footprint (each unit within
    the footprint radius of a cell's centre; not the bound's grown reach). Cell paths come from the
    reweighted longest paths (:func:`reweighted_paths`, both vehicle orders) and, by ``method``:
    ``"lagrangian"`` (column generation, ``iterations`` rounds; its best integer paths; the gap at
    stop = its Lagrangian bound against the best model value) or ``"milp"`` (HiGHS through scipy,
    binary arcs, the budget's seconds as its time limit; HiGHS's gap at stop); receding : (horizon,
    commit) periods of :func:`receding_paths` candidates (stationary targets). cell, period: the
    network (defaults: cell = max(two map cells, one turn diameter), period = cell / v_max). Every
    candidate is flown twice (the cell centres as time-stamped waypoints, and as an ordered route at
    the vehicle's own speed, :func:`cell_paths_to_plan`) and scored with the evaluator on
    the score sets; the best is returned. Stationary targets are the prior's units, moving ones the
    problem's guide sets (or score sets when there are none). ``refine_iter > 0`` refines the best
    flown plan by the NLP (:func:`solvers.nlp.refine`, that many iterations; the problem needs guide
    sets) and keeps the refined plan when the evaluator scores it higher.
    """

    name = "flow"
    anytime = True
    iteration_unit = "column-generation round"

    @dataclass(frozen=True)
    class Options:
        method: str = "lagrangian"
        cell: float | None = None
        period: float | None = None
        iterations: int = 10
        rounds: int = 6
        receding: tuple = ((20, 4), (40, 8), (80, 16))
        mip_rel_gap: float = 1e-3
        refine_iter: int = 0

    def _validate(self, o) -> None:
        if o.method not in ("lagrangian", "milp"):
            raise ValueError(f"option method must be 'lagrangian' or 'milp', got {o.method!r}")
        positive_int("iterations", o.iterations)
        positive_int("rounds", o.rounds)
        nonnegative("mip_rel_gap", o.mip_rel_gap)
        nonnegative_int("refine_iter", o.refine_iter)
        for k in ("cell", "period"):
            v = getattr(o, k)
            if v is not None and not (math.isfinite(float(v)) and float(v) > 0):
                raise ValueError(f"option {k} must be positive, got {v!r}")

    def _plan(self, problem: PlanningProblem, *, rng, warm_start, initial, termination, progress) -> PlanResult:
        t0 = time.perf_counter()
        sc = problem.scenario
        o = self.options
        cell = o.cell if o.cell is not None else max(2 * sc.world.cell_size,
                                                     2 * max(v.turn_radius for v in sc.vehicles))
        grid = flow_grid(sc, cell=cell, period=o.period)
        if sc.motion.max_speed > 0:
            ts = problem.guide_sets if problem.guide_sets else problem.score_sets
            merged = TargetSet(ts[0].times, np.concatenate([t.positions for t in ts], axis=1),
                               np.concatenate([t.terrain for t in ts], axis=1), np.concatenate([t.on_road for t in ts]),
                               np.concatenate([t.ids for t in ts]), np.concatenate([t.speeds for t in ts]))
            units = sample_units(sc, grid, merged, pd="certain", slack=False)
        else:
            units = prior_units(sc, grid, slack=False)
        model = flow_model(grid, units, entry=True, to_centre=True)
        m = units.mass
        U = len(sc.vehicles)
        sets = [reweighted_paths(model, m, rounds=o.rounds, order=order, stay=False)
                for order in (range(U), range(U - 1, -1, -1))]
        if units.stationary:
            sets += [receding_paths(model, m, horizon=h, commit=c, diagonal=d) for h, c in o.receding
                     for d in (True, False)]
        values = [path_value(model, p) for p in sets]
        extra = {"cell_m": grid.cell, "period_s": grid.period, "periods": grid.n_periods, "method": o.method}
        status = Status.SUCCESS
        remaining = termination.remaining_seconds()
        if o.method == "milp":
            paths, val, bnd, gap, msg = milp_paths(model, time_limit=None if math.isinf(remaining) else remaining,
                                                   mip_rel_gap=o.mip_rel_gap)
            if paths is not None:
                sets.append(paths)
                values.append(val)
            extra.update(model_bound=bnd, gap=gap, solver_message=msg)
            if "time" in msg.lower():
                status = Status.TIME_LIMIT
            it_done = 1
        else:
            iters = termination.iterations(o.iterations)
            st = lagrangian_bound(model, iterations=iters,
                                  seconds=None if math.isinf(remaining) else 0.8 * remaining)
            if st.paths:
                sets.append(st.paths)
                values.append(st.primal)
            extra.update(model_bound=st.bound, gap=(st.bound - max(values)) / max(st.bound, 1e-12))
            if st.iterations < iters and termination.exhausted:
                status = Status.TIME_LIMIT
            it_done = st.iterations
        extra["model_value"] = max(values)
        plans = [cell_paths_to_plan(sc, grid, p, timed=t) for p in sets for t in (True, False)]
        scores = problem.score_positions(np.stack([p.positions for p in plans]))
        termination.spend(len(plans) * len(problem.score_sets))
        best = int(np.argmax(scores))
        hist = list(np.maximum.accumulate(scores))
        if progress is not None:
            for i, h in enumerate(hist):
                progress(i, float(h))
        extra["candidate"] = best // 2
        extra["timed"] = best % 2 == 0
        plan = plans[best]
        if o.refine_iter > 0 and problem.guide_sets and not termination.exhausted:
            from solvers.nlp import RefineSettings, refine

            res = refine(problem, plan, RefineSettings(max_iter=o.refine_iter), termination=termination)
            extra.update(flow_score=float(scores[best]), refined_score=float(res.score))
            if res.score > scores[best]:
                plan = res.plan
                hist.append(float(res.score))
        return self._finish(self.name, problem, plan, status, hist, t0, len(plans), it_done, **extra)


__all__ = ["FlowGrid", "FlowModel", "Units", "PathBoundResult", "FlowPlanner", "MOVES", "flow_grid",
           "prior_units", "sample_units", "reach_matrix", "flow_model", "longest_path", "coverage", "path_value",
           "greedy_paths", "reweighted_paths", "receding_paths", "lagrangian_bound", "cdp_path_bound", "effort_path_bound", "milp_paths", "cell_paths_to_plan",
           "Lagrangian"]
