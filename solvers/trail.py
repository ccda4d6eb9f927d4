"""Trail following (the seed's hand-made path of Figure 5.4) as a planner.

The trails are the world's road polylines. They are turned into a graph
(:func:`trail_graph`): each polyline is resampled every ``node_spacing``
metres; consecutive samples are joined, and every polyline end is joined to
the nearest sample of another polyline within ``join_distance`` (the
trails meet at junctions that the map stores as separate polylines). Each
node carries the prior mass of the stretch of trail it stands for (the
scenario's road share, uniform along the trail length, plus the mass of
the cells within one cell of it that are not trail, e.g. campsites).

Routes (:func:`trail_routes`) are grown for all UAVs at once, the UAV that
has flown least extending its route next, so the team spreads over the
network instead of sharing it:

* from the current node, walk to an unswept neighbour (the one closest to
  straight ahead);
* when every neighbour is swept, fly straight to the unswept node with the
  best ratio of prior mass near it to distance (the next stretch of trail
  worth searching);
* every leg sweeps (marks) all nodes within ``sweep_fraction`` x the
  sensor's footprint radius of it, so a trail seen from a parallel one is
  not flown again.

Each UAV's route is flown with :func:`trajopt_sat.steering.follow_route`
(constant speed, turn rate limited, inside the region). The planner builds
routes for a few sweep fractions, scores each flown plan with the evaluator
on the problem's score sets and returns the best; the history lists the
candidates' scores in order (best so far).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from trajopt_sat.scenario import Scenario
from trajopt_sat.targets import ROAD
from trajopt_sat.paths import Plan
from trajopt_sat.steering import follow_route
from trajopt_sat.world import World

from trajopt_sat.planning import Planner, PlanningProblem, PlanResult, Status


@dataclass(frozen=True, eq=False)
class TrailGraph:
    """Nodes (N, 2) m along the trails, undirected edges (E, 2) node indices, node prior mass (N,)."""

    nodes: np.ndarray
    edges: np.ndarray
    mass: np.ndarray

    def neighbours(self) -> list[list[int]]:
        nb: list[list[int]] = [[] for _ in range(len(self.nodes))]
        for a, b in self.edges:
            nb[int(a)].append(int(b))
            nb[int(b)].append(int(a))
        return nb


def _resample_polyline(line: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.hypot(*np.diff(line, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(math.ceil(s[-1] / spacing)) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, line[:, 0]), np.interp(t, s, line[:, 1])])


def trail_graph(scenario: Scenario, *, node_spacing: float | None = None,
                join_distance: float | None = None) -> TrailGraph:
    """The trail network of ``scenario.world`` as a graph with prior mass per node.

    node_spacing : m between samples (default: the map's cell size);
    join_distance : m within which a polyline end joins another polyline
    (default: 3 cells, the map stores junctions that far apart). Raises ValueError when the map has no trails.
    """
    world: World = scenario.world
    if not world.roads:
        raise ValueError(f"map {world.name!r} has no trails (road polylines): the trail planner needs them")
    sp = world.cell_size if node_spacing is None else float(node_spacing)
    jd = 3.0 * world.cell_size if join_distance is None else float(join_distance)
    if not (sp > 0 and jd > 0):
        raise ValueError(f"node_spacing and join_distance must be positive, got {sp!r}, {jd!r}")
    pts, owner, edges = [], [], []
    first_last = []
    n0 = 0
    for r, line in enumerate(world.roads):
        q = _resample_polyline(np.asarray(line, dtype=float), sp)
        pts.append(q)
        owner.append(np.full(len(q), r))
        edges.extend((n0 + i, n0 + i + 1) for i in range(len(q) - 1))
        first_last.append((n0, n0 + len(q) - 1))
        n0 += len(q)
    nodes = np.concatenate(pts)
    own = np.concatenate(owner)
    tree = cKDTree(nodes)
    for r, ends in enumerate(first_last):
        for e in ends:
            near = tree.query_ball_point(nodes[e], jd)
            other = [int(k) for k in near if own[k] != r]
            if other:
                k = min(other, key=lambda i: float(np.hypot(*(nodes[i] - nodes[e]))))
                edges.append((e, k))
    edges_a = np.unique(np.sort(np.array(edges, dtype=np.int64), axis=1), axis=0)
    edges_a = edges_a[edges_a[:, 0] != edges_a[:, 1]]
    # prior mass: the trail share by length, plus the cells near the trail that are not trail
    seg_len = np.hypot(*(nodes[edges_a[:, 0]] - nodes[edges_a[:, 1]]).T)
    length = np.zeros(len(nodes))
    np.add.at(length, edges_a[:, 0], 0.5 * seg_len)
    np.add.at(length, edges_a[:, 1], 0.5 * seg_len)
    shares = scenario.prior.effective_shares(world)
    mass = shares.get(ROAD, 0.0) * length / max(length.sum(), 1e-300)
    dens = scenario.density()
    off_road = dens * ~world.road_mask
    ii, jj = np.nonzero(off_road > 0)
    if ii.size:
        centres = np.column_stack([(jj + 0.5) * world.cell_size, (ii + 0.5) * world.cell_size])
        d, k = tree.query(centres, distance_upper_bound=1.5 * world.cell_size)
        hit = np.isfinite(d)
        np.add.at(mass, k[hit], off_road[ii[hit], jj[hit]])
    return TrailGraph(nodes, edges_a, mass)


def _sweep(covered: np.ndarray, tree: cKDTree, nodes: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float) -> None:
    """Mark the nodes within ``radius`` of the segment a-b as swept (in place)."""
    L = float(np.hypot(*(b - a)))
    n = max(2, int(math.ceil(L / (0.5 * radius))) + 1)
    for t in np.linspace(0.0, 1.0, n):
        for k in tree.query_ball_point(a + t * (b - a), radius):
            covered[k] = True


def trail_routes(scenario: Scenario, graph: TrailGraph, *, sweep_fraction: float = 0.8,
                 jump_power: float = 2.0, overshoot: float = 1.15,
                 rng: np.random.Generator | None = None, jitter: float = 0.5) -> list[np.ndarray]:
    """Waypoint routes (one (M, 2) m array per UAV) over the trail graph.

    sweep_fraction : nodes within this fraction of the footprint radius of
    a flown leg count as searched; jump_power : a jump goes to the unswept
    node maximising ``gain / (distance + r)^jump_power`` (``gain`` the
    unswept mass within the footprint radius ``r`` of the node), so higher
    powers prefer nearer trail; overshoot : each route is grown to this
    multiple of the distance the UAV can fly in the mission; rng : when
    given, the choices are perturbed (a uniform(0, ``jitter``) rad added to
    each neighbour's turn, a lognormal(0, ``jitter``) factor on each jump
    score), for randomised restarts.
    """
    nodes, mass = graph.nodes, graph.mass
    nb = graph.neighbours()
    tree = cKDTree(nodes)
    radius = sweep_fraction * scenario.max_detection_range()
    covered = np.zeros(len(nodes), dtype=bool)
    U = len(scenario.vehicles)
    budget = [overshoot * v.speed * scenario.duration for v in scenario.vehicles]
    used = [0.0] * U
    cur = []
    routes: list[list[np.ndarray]] = []
    heading = []
    for v in scenario.vehicles:
        s = np.asarray(v.start, dtype=float)
        _, k = tree.query(s)
        cur.append(int(k))
        routes.append([nodes[int(k)]])
        used_u = float(np.hypot(*(nodes[int(k)] - s)))
        used[len(cur) - 1] = used_u
        heading.append(float(v.heading))
    # local unswept mass within the footprint of each node (for choosing jumps)
    r_fp = scenario.max_detection_range()
    near = tree.sparse_distance_matrix(tree, r_fp, output_type="coo_matrix").tocsr()
    near.data[:] = 1.0
    active = list(range(U))
    while active:
        u = min(active, key=lambda i: used[i])
        c = cur[u]
        here = nodes[c]
        cand = [k for k in nb[c] if not covered[k]]
        if cand:
            def turn(k: int) -> float:
                d = nodes[k] - here
                return abs(math.remainder(math.atan2(d[1], d[0]) - heading[u], 2 * math.pi))
            noise = rng.uniform(0.0, jitter, len(cand)) if rng is not None else np.zeros(len(cand))
            nxt = cand[int(np.argmin([turn(k) + e for k, e in zip(cand, noise)]))]
        else:
            free = np.flatnonzero(~covered)
            if free.size == 0:
                active.remove(u)
                continue
            gain = (near @ (mass * ~covered))[free]
            dist = np.hypot(*(nodes[free] - here).T) + r_fp
            score = gain / dist ** jump_power
            if rng is not None:
                score = score * np.exp(jitter * rng.standard_normal(score.size))
            nxt = int(free[int(np.argmax(score))])
        step = nodes[nxt] - here
        heading[u] = math.atan2(step[1], step[0]) if np.any(step) else heading[u]
        _sweep(covered, tree, nodes, here, nodes[nxt], radius)
        covered[nxt] = True
        used[u] += float(np.hypot(*step))
        routes[u].append(nodes[nxt])
        cur[u] = nxt
        if used[u] >= budget[u]:
            active.remove(u)
    return [np.array(r) for r in routes]


def trail_plan(scenario: Scenario, *, sweep_fraction: float = 0.8, jump_power: float = 2.0,
               graph: TrailGraph | None = None, rng: np.random.Generator | None = None) -> Plan:
    """A flyable trail-following plan on ``scenario``'s grid (see :func:`trail_routes`)."""
    g = trail_graph(scenario) if graph is None else graph
    routes = trail_routes(scenario, g, sweep_fraction=sweep_fraction, jump_power=jump_power, rng=rng)
    paths = tuple(follow_route(v, r, scenario.n_steps, scenario.dt, scenario.bounds, cycle=True)
                  for v, r in zip(scenario.vehicles, routes))
    return Plan(paths, scenario.team.names)


class TrailPlanner(Planner):
    """Follow the trail network (Figure 5.4), spreading the team over different trails.

    Candidates: every (sweep fraction, jump power) pair of the options,
    plus ``restarts`` randomised routes (drawn from ``rng``, cycling through
    the pairs); all are flown, scored together on the problem's score sets,
    and the best is returned. node_spacing, join_distance: m (None: from the
    map's cell size).
    """

    name = "trail"
    is_pattern = True

    @dataclass(frozen=True)
    class Options:
        sweep_fractions: tuple[float, ...] = (0.5, 0.7, 0.9, 1.1)
        jump_powers: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0)
        restarts: int = 16
        node_spacing: float | None = None
        join_distance: float | None = None

    def _validate(self, o) -> None:
        for name in ("sweep_fractions", "jump_powers"):
            val = getattr(o, name)
            fr = (val,) if isinstance(val, (int, float)) else tuple(val)
            if not fr or not all(isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f)
                                 and f > 0 for f in fr):
                raise ValueError(f"option {name} must be positive numbers, got {val!r}")
            object.__setattr__(o, name, tuple(float(f) for f in fr))
        if isinstance(o.restarts, bool) or not isinstance(o.restarts, (int, np.integer)) or o.restarts < 0:
            raise ValueError(f"option restarts must be a non-negative integer, got {o.restarts!r}")
        for name in ("node_spacing", "join_distance"):
            val = getattr(o, name)
            if val is not None and not (math.isfinite(float(val)) and float(val) > 0):
                raise ValueError(f"option {name} must be a positive length (m), got {val!r}")

    def _plan(self, problem: PlanningProblem, *, rng, warm_start, initial, termination, progress) -> PlanResult:
        t0 = time.perf_counter()
        sc = problem.scenario
        for v in sc.vehicles:
            v.check_start(sc.bounds)
        g = trail_graph(sc, node_spacing=self.options.node_spacing, join_distance=self.options.join_distance)
        o = self.options
        gen = np.random.default_rng(rng)
        settings = [(f, p) for f in o.sweep_fractions for p in o.jump_powers]
        cands = [(f, p, None) for f, p in settings]
        cands += [(*settings[i % len(settings)], gen) for i in range(o.restarts)]
        plans = [trail_plan(sc, sweep_fraction=f, jump_power=p, graph=g, rng=r) for f, p, r in cands]
        scores = problem.score_positions(np.stack([p.positions for p in plans]))
        termination.spend(len(plans) * len(problem.score_sets))
        best = int(np.argmax(scores))
        hist = list(np.maximum.accumulate(scores))
        if progress is not None:
            for i, h in enumerate(hist):
                progress(i, float(h))
        f, p, r = cands[best]
        return self._finish(self.name, problem, plans[best], Status.SUCCESS, hist, t0, len(plans), len(plans),
                            sweep_fraction=f, jump_power=p, randomised=r is not None)


__all__ = ["TrailGraph", "TrailPlanner", "trail_graph", "trail_routes", "trail_plan"]
