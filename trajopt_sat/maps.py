"""Deterministic synthetic maps and the maps shipped with the package.

The seed's maps are not published, so this module generates maps with the
same ingredients from a seed (``numpy.random.default_rng(seed)`` and smooth
Gaussian-filtered noise only; no global random state):

* :func:`generate_ch3_map` -- the Chapter 3 search region: a square 60 nmi
  wide, 162 x 162 cells of mountain, desert and forest, altitude 2,808 to
  9,295 ft, and a network of roads that start and end on the boundary.
* :func:`generate_park_map` -- the Chapter 5 lost-hiker park: 60 x 60 statute
  miles of forest with lakes, a river, campsites and a hiking-trail network
  linking the campsites.

The maps actually used by scenarios are the shipped data files
``trajopt_sat/data/ch3_map.npz`` and ``park_map.npz``, read by
:func:`builtin_map`, so results do not move when a generator is changed.
Regenerate them with ``python -m trajopt_sat.maps --write``.

All coordinates are metres in the :class:`~trajopt_sat.world.World` frame
(origin at the lower-left corner, ``x`` east, ``y`` north); headings are
radians counter-clockwise from east (``pi/2`` is north).
"""

from __future__ import annotations

import argparse
import functools
import importlib.resources
import math
from pathlib import Path

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph
from scipy.spatial import Delaunay

from .units import FT, MILE, NMI
from .world import Terrain, World, rasterize_polylines

__all__ = [
    "CH3_WIDTH",
    "CH3_ALT_MIN",
    "CH3_ALT_MAX",
    "CH3_STARTS",
    "PARK_WIDTH",
    "PARK_MAIN_CAMP",
    "PARK_STARTS",
    "BUILTIN_MAPS",
    "generate_ch3_map",
    "generate_park_map",
    "builtin_map",
    "threat_sites_ch3",
    "write_builtin_maps",
]

# ---------------------------------------------------------------------- constants
CH3_WIDTH: float = 60.0 * NMI
"""Side of the Chapter 3 square region, metres (60 nmi)."""
CH3_ALT_MIN: float = 2808.0 * FT
"""Lowest terrain altitude of the Chapter 3 map, metres (2,808 ft)."""
CH3_ALT_MAX: float = 9295.0 * FT
"""Highest terrain altitude of the Chapter 3 map, metres (9,295 ft)."""

CH3_STARTS: tuple[tuple[float, float, float], ...] = (
    (1.25 * NMI, 1.25 * NMI, math.pi / 2),
    (58.75 * NMI, 1.25 * NMI, math.pi / 2),
)
"""Chapter 3 UAV start states ``(x m, y m, heading rad)``: (1.25, 1.25) nmi and
(58.75, 1.25) nmi, both heading north."""

PARK_WIDTH: float = 60.0 * MILE
"""Side of the Chapter 5 park, metres (60 statute miles)."""
PARK_MAIN_CAMP: tuple[float, float] = (30.0 * MILE, 6.0 * MILE)
"""Centre of the main campsite / trailhead of the park, metres. It is fixed
(independent of the generator seed) so that :data:`PARK_STARTS` fits every
generated park."""
PARK_STARTS: tuple[tuple[float, float, float], ...] = (
    (29.0 * MILE, 5.0 * MILE, 3 * math.pi / 4),
    (31.0 * MILE, 5.0 * MILE, math.pi / 4),
)
"""Chapter 5 helicopter start states ``(x m, y m, heading rad)``: one mile
south-west and south-east of the main campsite, heading north-west and
north-east."""

BUILTIN_MAPS: tuple[str, ...] = ("ch3", "park")
"""Names accepted by :func:`builtin_map`."""

_CH3_SHARES = {"mountain": 0.38, "desert": 0.34}  # forest takes the rest (0.28)
_N_ROADS_CH3 = 5
_PARK_TRAIL_TARGET = 280.0 * MILE  # total trail length aimed at, metres


# ---------------------------------------------------------------------- helpers
def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], sigma: float) -> np.ndarray:
    """Gaussian-filtered white noise rescaled to zero mean and unit std."""
    f = ndimage.gaussian_filter(rng.standard_normal(shape), sigma, mode="reflect")
    f -= f.mean()
    return f / f.std()


def _unit(f: np.ndarray) -> np.ndarray:
    """``f`` rescaled linearly to [0, 1]."""
    lo, hi = float(f.min()), float(f.max())
    return (f - lo) / (hi - lo)


def _largest_component(mask: np.ndarray) -> np.ndarray:
    lab, n = ndimage.label(mask)
    if n == 0:
        return mask.copy()
    sizes = ndimage.sum(mask, lab, index=np.arange(1, n + 1))
    return lab == (1 + int(np.argmax(sizes)))


def _remove_specks(terrain: np.ndarray, min_cells: int) -> np.ndarray:
    """Merge connected patches smaller than ``min_cells`` into their surroundings.

    Each small patch takes the most common terrain code on its one-cell border.
    """
    out = terrain.copy()
    for code in np.unique(out):
        lab, n = ndimage.label(out == code)
        if n <= 1:
            continue
        sizes = ndimage.sum(np.ones_like(lab), lab, index=np.arange(1, n + 1))
        for k in np.nonzero(sizes < min_cells)[0]:
            patch = lab == k + 1
            ring = ndimage.binary_dilation(patch) & ~patch
            vals = out[ring]
            vals = vals[vals != code]
            if vals.size:
                out[patch] = np.bincount(vals).argmax()
    return out


def _boundary_point(side: str, t: float, w: float, h: float) -> np.ndarray:
    """Point at fraction ``t`` along side ``side`` ("S", "N", "W" or "E") of a w x h box."""
    if side == "S":
        return np.array([t * w, 0.0])
    if side == "N":
        return np.array([t * w, h])
    if side == "W":
        return np.array([0.0, t * h])
    if side == "E":
        return np.array([w, t * h])
    raise ValueError(f"side must be one of 'S', 'N', 'W', 'E', got {side!r}")


def _curved_road(rng: np.random.Generator, p0: np.ndarray, p1: np.ndarray, w: float, h: float,
                 *, n: int = 121, bend: float = 0.12) -> np.ndarray:
    """A gently curving polyline from ``p0`` to ``p1`` (metres), ``n`` vertices.

    The chord is displaced sideways by a smoothed random walk, tapered to zero
    at both ends, with peak displacement ``bend`` times the chord length; the
    interior is kept at least a few metres inside the ``w x h`` box so only the
    end points lie on the boundary.
    """
    s = np.linspace(0.0, 1.0, n)
    chord = p1 - p0
    length = float(np.hypot(*chord))
    normal = np.array([-chord[1], chord[0]]) / length
    walk = ndimage.gaussian_filter1d(np.cumsum(rng.standard_normal(n)), n / 10.0, mode="nearest")
    walk = walk - (walk[0] + s * (walk[-1] - walk[0]))  # zero at both ends
    walk /= max(np.abs(walk).max(), 1e-12)
    offset = bend * length * walk * np.sin(np.pi * s) ** 0.5
    pts = p0 + s[:, None] * chord + offset[:, None] * normal
    eps = 10.0
    pts[1:-1, 0] = np.clip(pts[1:-1, 0], eps, w - eps)
    pts[1:-1, 1] = np.clip(pts[1:-1, 1], eps, h - eps)
    pts[0], pts[-1] = p0, p1
    return pts


# ---------------------------------------------------------------------- Chapter 3
def generate_ch3_map(seed: int = 3, *, cells: int = 162) -> World:
    """The Chapter 3 search region (deterministic in ``seed``).

    A square :data:`CH3_WIDTH` (60 nmi) wide with ``cells x cells`` cells.

    * **Mountain** (about 38 % of the cells): one connected region centred
      north of the middle, away from the UAV starts at the two bottom corners.
      Its relief is squared smooth noise, so it holds broad low-lying basins
      (down to the map's minimum altitude, where the sensor reaches furthest)
      between high peaks (up to the maximum).
    * **Desert** (about 34 %): flat and low, mainly in the south and along the
      bottom edge between the two start points.
    * **Forest** (the rest): rolling hills of middling altitude.
    * **Altitude**: rescaled linearly so the minimum is exactly 2,808 ft and the
      maximum exactly 9,295 ft (stored in metres).
    * **Roads**: :data:`_N_ROADS_CH3` gently curving polylines, each starting
      and ending on the boundary (on two different sides), crossing each other.

    Parameters
    ----------
    seed : seed of ``numpy.random.default_rng``.
    cells : cells per side (the seed uses 162).

    Returns
    -------
    World named ``"ch3"`` with cell size ``CH3_WIDTH / cells`` metres.
    """
    if int(cells) != cells or cells < 16:
        raise ValueError(f"cells must be an integer >= 16, got {cells!r}")
    cells = int(cells)
    rng = np.random.default_rng(seed)
    shape = (cells, cells)
    k = cells / 162.0  # noise scales follow the grid
    v, u = np.meshgrid((np.arange(cells) + 0.5) / cells, (np.arange(cells) + 0.5) / cells, indexing="ij")

    # --- regions
    centre = np.array([0.5, 0.60]) + rng.uniform(-0.05, 0.05, size=2)
    r = np.hypot((u - centre[0]) / 1.0, (v - centre[1]) / 0.85)
    edge = np.minimum.reduce([u, 1.0 - u, v, 1.0 - v])  # distance to the boundary, fraction of width
    mscore = -r + 0.09 * _smooth_noise(rng, shape, 9 * k) + 0.04 * _smooth_noise(rng, shape, 4 * k)
    mscore -= 0.6 * np.clip(0.08 - edge, 0.0, None) / 0.08  # keep the mountain off the edges
    mountain = mscore > np.quantile(mscore, 1.0 - _CH3_SHARES["mountain"])
    mountain = ndimage.binary_fill_holes(_largest_component(mountain))

    dscore = 1.2 * (0.55 - v) + 0.35 * np.abs(u - 0.5) + 0.25 * _smooth_noise(rng, shape, 10 * k)
    dscore[mountain] = -np.inf
    n_desert = int(round(_CH3_SHARES["desert"] * cells * cells))
    order = np.argsort(dscore, axis=None)[::-1]
    desert = np.zeros(cells * cells, dtype=bool)
    desert[order[:n_desert]] = True
    desert = desert.reshape(shape) & ~mountain

    terrain = np.full(shape, int(Terrain.FOREST), dtype=np.int8)
    terrain[desert] = int(Terrain.DESERT)
    terrain[mountain] = int(Terrain.MOUNTAIN)
    terrain = _remove_specks(terrain, min_cells=int(40 * k * k) + 1)
    mountain = terrain == int(Terrain.MOUNTAIN)

    # --- altitude (feet while building, then rescaled and converted to metres)
    base = 3600.0 + 250.0 * _smooth_noise(rng, shape, 12 * k)
    desert_alt = base - 300.0 + 60.0 * _smooth_noise(rng, shape, 6 * k)
    forest_alt = base + 900.0 + 450.0 * _smooth_noise(rng, shape, 5 * k)
    # mountain relief: squared smooth noise gives wide low basins and sharp peaks;
    # the distance to the mountain edge lifts the rim so basins sit inside.
    relief = _smooth_noise(rng, shape, 5 * k) + 0.5 * _smooth_noise(rng, shape, 2.5 * k)
    lo, hi = np.quantile(relief[mountain], [0.06, 0.995])
    relief = np.clip((relief - lo) / (hi - lo), 0.0, None)  # 6 % of the mountain at the basin floor
    inside = ndimage.distance_transform_edt(mountain)
    rim = np.exp(-inside / (4.0 * k))
    mountain_alt = 2700.0 + 6500.0 * relief ** 1.6 + 1000.0 * rim * relief
    alt = np.where(mountain, mountain_alt, np.where(terrain == int(Terrain.DESERT), desert_alt, forest_alt))
    alt = ndimage.gaussian_filter(alt, 1.2 * k, mode="nearest")
    alt = CH3_ALT_MIN + _unit(alt) * (CH3_ALT_MAX - CH3_ALT_MIN)  # feet scale -> metres

    # --- roads
    w = h = CH3_WIDTH
    pairs = [("W", "E"), ("S", "N"), ("S", "E"), ("W", "N"), ("S", "N"), ("N", "E"), ("W", "S")]
    chosen = rng.permutation(len(pairs))[:_N_ROADS_CH3]
    roads = []
    for idx in sorted(chosen):
        a, b = pairs[idx]
        p0 = _boundary_point(a, rng.uniform(0.15, 0.85), w, h)
        p1 = _boundary_point(b, rng.uniform(0.15, 0.85), w, h)
        roads.append(_curved_road(rng, p0, p1, w, h))

    return World(terrain=terrain, altitude=alt, cell_size=CH3_WIDTH / cells, roads=tuple(roads), name="ch3")


def threat_sites_ch3(world: World, n: int = 6, *, spacing: float = 8.0 * NMI,
                     start_clearance: float = 10.0 * NMI, smooth_cells: float = 2.0) -> np.ndarray:
    """SAM sites in the low-lying, target-rich mountain parts of ``world``.

    The seed placed its threats "in the low lying areas to encourage the UAVs
    to search elsewhere". Deterministic rule: smooth the altitude with a
    Gaussian of ``smooth_cells`` cells, take the mountain cells whose 8
    neighbours are also mountain, farther than ``start_clearance`` from every
    start in :data:`CH3_STARTS`, and pick greedily in order of increasing
    smoothed altitude (ties by flat cell index) every cell centre at least
    ``spacing`` from all sites already picked.

    Parameters
    ----------
    world : the map (any world with mountain cells).
    n : number of sites.
    spacing : minimum distance between two sites, metres (default 8 nmi).
    start_clearance : minimum distance from each UAV start, metres (10 nmi).
    smooth_cells : smoothing width, cells.

    Returns
    -------
    (n, 2) array of site centres, metres.

    Raises
    ------
    ValueError if ``n`` is negative or fewer than ``n`` sites fit.
    """
    if int(n) != n or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    n = int(n)
    mountain = world.terrain == int(Terrain.MOUNTAIN)
    core = ndimage.binary_erosion(mountain, structure=np.ones((3, 3), dtype=bool), border_value=1)
    centres = world.cell_centres().reshape(-1, 2)
    ok = core.ravel().copy()
    for sx, sy, _ in CH3_STARTS:
        ok &= np.hypot(centres[:, 0] - sx, centres[:, 1] - sy) >= start_clearance
    smooth = ndimage.gaussian_filter(np.asarray(world.altitude, dtype=float), smooth_cells, mode="nearest").ravel()
    cand = np.nonzero(ok)[0]
    cand = cand[np.lexsort((cand, smooth[cand]))]
    sites: list[np.ndarray] = []
    for c in cand:
        if len(sites) == n:
            break
        p = centres[c]
        if all(np.hypot(*(p - q)) >= spacing for q in sites):
            sites.append(p)
    if len(sites) < n:
        raise ValueError(
            f"only {len(sites)} threat sites fit in the mountain cells of map {world.name!r} "
            f"with spacing {spacing:g} m and start clearance {start_clearance:g} m; n={n} requested"
        )
    return np.array(sites, dtype=float).reshape(n, 2)


# ---------------------------------------------------------------------- Chapter 5
def _grid_graph(cost: np.ndarray) -> sparse.csr_matrix:
    """8-connected graph over the cells; edge weight = step length x mean cell cost.

    Cells with infinite cost have no edges.
    """
    h, w = cost.shape
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, vals = [], [], []
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        i0, i1 = max(0, -di), h - max(0, di)
        j0, j1 = max(0, -dj), w - max(0, dj)
        a = idx[i0:i1, j0:j1]
        b = idx[i0 + di:i1 + di, j0 + dj:j1 + dj]
        ca = cost[i0:i1, j0:j1]
        cb = cost[i0 + di:i1 + di, j0 + dj:j1 + dj]
        wgt = math.hypot(di, dj) * 0.5 * (ca + cb)
        good = np.isfinite(wgt)
        rows.append(a[good])
        cols.append(b[good])
        vals.append(wgt[good])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    v = np.concatenate(vals)
    g = sparse.coo_matrix((np.concatenate([v, v]), (np.concatenate([r, c]), np.concatenate([c, r]))),
                          shape=(h * w, h * w))
    return g.tocsr()


def _trace(pred: np.ndarray, src: int, dst: int) -> list[int]:
    path = [dst]
    while path[-1] != src:
        p = int(pred[path[-1]])
        if p < 0:
            raise ValueError(f"no trail route from cell {src} to cell {dst}")
        path.append(p)
    return path[::-1]


def _smooth_path(pts: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian-smooth a polyline's interior vertices, keeping both end points."""
    if len(pts) < 3 or sigma <= 0:
        return pts.copy()
    out = np.column_stack([ndimage.gaussian_filter1d(pts[:, d], sigma, mode="nearest") for d in range(2)])
    out[0], out[-1] = pts[0], pts[-1]
    return out


def generate_park_map(seed: int = 5, *, cells: int = 120) -> World:
    """The Chapter 5 lost-hiker park (deterministic in ``seed``).

    A square :data:`PARK_WIDTH` (60 statute miles) wide with ``cells x cells``
    cells (0.5 mile at the default 120).

    * **Forest** everywhere not otherwise marked.
    * **Water**: two lakes (smooth-noise blobs a few miles across) and a
      meandering river from the boundary into the larger lake.
    * **Open** meadows: a few patches where smooth noise is high.
    * **Campsites**: eight clusters of 1 to 4 cells: the main campsite /
      trailhead at :data:`PARK_MAIN_CAMP` (fixed, so :data:`PARK_STARTS` fits
      any seed) and seven more at least 12 miles apart (best-candidate
      sampling), clear of the water.
    * **Trails** (the road network): least-cost routes over a smooth random
      cost field between the campsites, a viewpoint on each lake shore and a
      trailhead on each side of the boundary -- a minimum spanning tree of
      their Delaunay graph, then the cheapest remaining Delaunay edges until
      the total reaches about 280 miles. Routes join existing trails at
      junctions (no trail is doubled), are smoothed, and never enter a lake
      or the cell next to one (rivers may be crossed, at a cost). Every
      campsite is on one connected network.
    * **Altitude**: plausible rolling terrain of about 1,000-2,500 m (not used
      by the Chapter 5 sensor); water sits at the low end.

    Parameters
    ----------
    seed : seed of ``numpy.random.default_rng``.
    cells : cells per side.

    Returns
    -------
    World named ``"park"`` with cell size ``PARK_WIDTH / cells`` metres.
    """
    if int(cells) != cells or cells < 40:
        raise ValueError(f"cells must be an integer >= 40, got {cells!r}")
    cells = int(cells)
    rng = np.random.default_rng(seed)
    shape = (cells, cells)
    cs = PARK_WIDTH / cells
    k = cells / 120.0
    centres = (np.arange(cells) + 0.5) * cs
    gx, gy = np.meshgrid(centres, centres)

    # --- lakes: noisy blobs around seeded centres away from the main campsite
    lake = np.zeros(shape, dtype=bool)
    lake_centres = []
    radii = (4.5 * MILE, 3.0 * MILE)
    for radius in radii:
        for _ in range(1000):
            c = rng.uniform(12 * MILE, PARK_WIDTH - 12 * MILE, size=2)
            far_camp = np.hypot(*(c - PARK_MAIN_CAMP)) > 14 * MILE
            far_lakes = all(np.hypot(*(c - q)) > 20 * MILE for q in lake_centres)
            if far_camp and far_lakes:
                break
        lake_centres.append(c)
        d = np.hypot(gx - c[0], gy - c[1]) / radius + 0.35 * _smooth_noise(rng, shape, 3 * k)
        lake |= _largest_component(d < 1.0)
    lake = ndimage.binary_fill_holes(lake)

    # --- river: from the boundary side nearest the big lake into it
    lc = lake_centres[0]
    side_dist = {"W": lc[0], "E": PARK_WIDTH - lc[0], "N": PARK_WIDTH - lc[1]}  # not the south (camp)
    side = min(side_dist, key=side_dist.get)
    t = float(np.clip((lc[1] if side in "WE" else lc[0]) / PARK_WIDTH + rng.uniform(-0.15, 0.15), 0.1, 0.9))
    src = _boundary_point(side, t, PARK_WIDTH, PARK_WIDTH)
    river_line = _curved_road(rng, src, lc, PARK_WIDTH, PARK_WIDTH, bend=0.2)
    river = rasterize_polylines([river_line], shape, cs) & ~lake
    water = lake | river

    # --- open meadows
    meadow = _smooth_noise(rng, shape, 4 * k) > 2.0
    meadow &= ~ndimage.binary_dilation(water, iterations=2)

    # --- campsites: best-candidate sampling (each new site is the farthest of
    # 40 random admissible candidates from the sites already placed)
    near_water = ndimage.distance_transform_edt(~lake) * cs < 2.0 * MILE
    near_water |= ndimage.binary_dilation(river, iterations=2)
    camps = [np.array(PARK_MAIN_CAMP, dtype=float)]
    n_camps = 8
    while len(camps) < n_camps:
        best, best_d = None, -1.0
        for _ in range(40):
            c = rng.uniform(5 * MILE, PARK_WIDTH - 5 * MILE, size=2)
            if near_water[int(c[1] // cs), int(c[0] // cs)]:
                continue
            d = min(float(np.hypot(*(c - q))) for q in camps)
            if d > best_d:
                best, best_d = c, d
        if best is None or best_d < 12 * MILE:
            raise ValueError(f"could only place {len(camps)} of {n_camps} campsites in the park (seed {seed})")
        camps.append(best)
    camp_cells = [(int(c[1] // cs), int(c[0] // cs)) for c in camps]
    camp_mask = np.zeros(shape, dtype=bool)
    for m, (i, j) in enumerate(camp_cells):
        size = 4 if m == 0 else int(rng.integers(1, 5))
        cluster = [(i, j)]
        while len(cluster) < size:
            ci, cj = cluster[int(rng.integers(len(cluster)))]
            di, dj = [(0, 1), (1, 0), (0, -1), (-1, 0)][int(rng.integers(4))]
            cand = (ci + di, cj + dj)
            if cand not in cluster and 0 <= cand[0] < cells and 0 <= cand[1] < cells and not water[cand]:
                cluster.append(cand)
        for cell in cluster:
            camp_mask[cell] = True

    terrain = np.full(shape, int(Terrain.FOREST), dtype=np.int8)
    terrain[meadow] = int(Terrain.OPEN)
    terrain[water] = int(Terrain.WATER)
    terrain[camp_mask] = int(Terrain.CAMPSITE)

    # --- trails: least-cost routes between campsites. A route may join and
    # leave trails already laid (they are cheap to follow); only its new
    # stretches become polylines, so the network has junctions and no
    # doubled trail.
    base_cost = 1.0 + 5.0 * _unit(_smooth_noise(rng, shape, 4.0 * k)) ** 2
    base_cost[river] = 8.0
    base_cost[ndimage.binary_dilation(lake, iterations=1)] = np.inf
    # trail ends besides the campsites: one viewpoint on each lake shore and
    # a trailhead on each side of the boundary
    passable = np.isfinite(base_cost)
    ends = []
    shore = ndimage.binary_dilation(lake, iterations=2) & ~ndimage.binary_dilation(lake, iterations=1)
    lab, _ = ndimage.label(ndimage.binary_dilation(lake, iterations=1))
    for m in range(1, int(lab.max()) + 1):
        ring = np.argwhere(shore & ndimage.binary_dilation(lab == m, iterations=1))
        if len(ring):
            ends.append(tuple(ring[int(rng.integers(len(ring)))]))
    lo_, hi_ = int(0.25 * cells), int(0.75 * cells)
    for col in (0, cells - 1):
        rows = np.nonzero(passable[lo_:hi_, col])[0] + lo_
        ends.append((int(rng.choice(rows)), col))
    for row in (0, cells - 1):
        cols = np.nonzero(passable[row, lo_:hi_])[0] + lo_
        ends.append((row, int(rng.choice(cols))))
    all_cells = camp_cells + ends
    nodes = np.array([i * cells + j for i, j in all_cells])
    dist0 = csgraph.dijkstra(_grid_graph(base_cost), directed=False, indices=nodes)
    pts = np.array([((j + 0.5) * cs, (i + 0.5) * cs) for i, j in all_cells])
    edges = set()
    for simplex in Delaunay(pts).simplices:
        for e in range(3):
            p, q = sorted((int(simplex[e]), int(simplex[(e + 1) % 3])))
            edges.add((p, q))
    edges = sorted(edges, key=lambda e: (dist0[e[0], nodes[e[1]]], e))
    parent = list(range(len(all_cells)))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    tree, rest = [], []
    for p, q in edges:  # Kruskal: spanning tree first, the other edges after
        rp, rq = find(p), find(q)
        if rp != rq:
            parent[rp] = rq
            tree.append((p, q))
        else:
            rest.append((p, q))

    on_trail = camp_mask.copy()
    trails: list[np.ndarray] = []
    total = 0.0
    for n_edge, (p, q) in enumerate(tree + rest):
        if n_edge >= len(tree) and total >= _PARK_TRAIL_TARGET:
            break
        cost = base_cost.copy()
        cost[on_trail] = 0.7 if n_edge < len(tree) else 1.0
        _, pred = csgraph.dijkstra(_grid_graph(cost), directed=False, indices=int(nodes[p]),
                                   return_predecessors=True)
        path = np.array(_trace(pred, int(nodes[p]), int(nodes[q])))
        old = on_trail.ravel()[path]
        # maximal runs of new cells, each extended by one cell into the network
        k0 = 0
        while k0 < len(path):
            if old[k0]:
                k0 += 1
                continue
            k1 = k0
            while k1 < len(path) and not old[k1]:
                k1 += 1
            run = path[max(0, k0 - 1):min(len(path), k1 + 1)]
            if len(run) >= 2:
                line = np.column_stack([(run % cells + 0.5) * cs, (run // cells + 0.5) * cs])
                line = _smooth_path(line, 1.5 * k)
                if len(line) > 4:
                    line = line[np.r_[0:len(line) - 1:2, len(line) - 1]]
                trails.append(line)
                total += float(np.hypot(*np.diff(line, axis=0).T).sum())
            k0 = k1
        on_trail.ravel()[path] = True

    # --- altitude: rolling hills, water low
    hills = _unit(_smooth_noise(rng, shape, 10 * k) + 0.3 * _smooth_noise(rng, shape, 3 * k))
    valley = np.exp(-ndimage.distance_transform_edt(~water) * cs / (4.0 * MILE))
    alt = 1000.0 + 1500.0 * _unit(hills * (1.0 - 0.8 * valley))
    if lake.any():
        alt[lake] = float(alt[lake].min())  # flat lake surfaces
    alt = ndimage.gaussian_filter(alt, 1.0, mode="nearest")

    return World(terrain=terrain, altitude=alt, cell_size=cs, roads=tuple(trails), name="park")


# ---------------------------------------------------------------------- shipped maps
_GENERATORS = {"ch3": generate_ch3_map, "park": generate_park_map}


@functools.lru_cache(maxsize=None)
def builtin_map(name: str) -> World:
    """A map shipped with the package: ``"ch3"`` (Chapter 3) or ``"park"`` (Chapter 5).

    Reads ``trajopt_sat/data/{name}_map.npz`` (written by
    ``python -m trajopt_sat.maps --write``); the result is cached, which is
    safe because :class:`World` is immutable.
    """
    if name not in BUILTIN_MAPS:
        raise ValueError(f"unknown built-in map {name!r}; known maps: {', '.join(BUILTIN_MAPS)}")
    res = importlib.resources.files("trajopt_sat") / "data" / f"{name}_map.npz"
    with importlib.resources.as_file(res) as path:
        return World.load(path)


def write_builtin_maps(directory: str | Path | None = None) -> list[Path]:
    """Generate the built-in maps with their default seeds and write them.

    ``directory`` defaults to the package's ``data`` folder. Returns the paths
    written.
    """
    out = Path(directory) if directory is not None else Path(__file__).resolve().parent / "data"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, gen in _GENERATORS.items():
        written.append(gen().save(out / f"{name}_map.npz"))
    builtin_map.cache_clear()
    return written


def _summary(world: World, unit: float, unit_name: str) -> str:
    codes, counts = np.unique(world.terrain, return_counts=True)
    shares = ", ".join(f"{Terrain(c).name.lower()} {n / world.terrain.size:.1%}" for c, n in zip(codes, counts))
    return (f"{world.name}: {world.shape[0]}x{world.shape[1]} cells of {world.cell_size:.1f} m; {shares}; "
            f"altitude {world.altitude.min():.1f}-{world.altitude.max():.1f} m; "
            f"{len(world.roads)} roads, {world.road_lengths.sum() / unit:.1f} {unit_name}")


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python -m trajopt_sat.maps [--write] [--out DIR]``."""
    ap = argparse.ArgumentParser(prog="python -m trajopt_sat.maps", description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="regenerate the shipped map files")
    ap.add_argument("--out", default=None, help="directory to write to (default: the package data folder)")
    args = ap.parse_args(argv)
    if args.write:
        for p in write_builtin_maps(args.out):
            print(f"wrote {p} ({p.stat().st_size / 1024:.0f} KiB)")
    print(_summary(generate_ch3_map(), NMI, "nmi"))
    print(_summary(generate_park_map(), MILE, "mi"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
