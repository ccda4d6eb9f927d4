"""Targets: the prior (Table 3.2), sampling, and motion (Table 3.3).

The prior assigns a share of the targets to each class (a terrain type, or
``"road"`` for targets on the road/trail network) and spreads each share
uniformly over the cells of its class (Section 3.6.5), so the density over the
grid sums to 1. Road targets lie exactly on the road polylines; the other
targets are uniform within the cells of their terrain.

Motion on a uniform time grid (Section 3.6.5, Table 3.3):

* road targets drive along their road at the road speed; at the end of a
  road (the region's edge) the target leaves and is replaced by one entering
  there heading the other way, so the count stays constant;
* off-road targets move straight at their terrain's speed and turn to a
  uniformly random heading whenever the next step would leave the region or
  their terrain type (so they stay in their terrain);
* a speed of 0 gives stationary targets (the lost hiker of Chapter 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import units
from .world import TERRAIN_NAMES, World

ROAD = "road"
_ALIASES = {"trail": ROAD, "trails": ROAD, "roads": ROAD}

#: Table 3.2 -- shares of targets per class
TABLE_3_2: dict[str, float] = {"mountain": 0.90, "desert": 0.07, "forest": 0.02, ROAD: 0.01}
#: Table 3.3 -- target speeds, m/s
TABLE_3_3: dict[str, float] = {
    ROAD: 35.0 * units.KNOT,
    "desert": 33.25 * units.KNOT,
    "mountain": 8.75 * units.KNOT,
    "forest": 3.5 * units.KNOT,
}
#: Section 5.4 -- the lost hiker
HIKER_PRIOR: dict[str, float] = {ROAD: 0.85, "forest": 0.11, "campsite": 0.04}


def _class_name(name: str) -> str:
    n = str(name).lower()
    n = _ALIASES.get(n, n)
    if n != ROAD and n not in TERRAIN_NAMES:
        raise ValueError(f"target class {name!r} is not 'road' or a terrain ({sorted(TERRAIN_NAMES)})")
    return n


@dataclass(frozen=True)
class Prior:
    """Shares of targets per class (terrain name or ``"road"``); normalised to sum 1."""

    shares: dict = field(default_factory=lambda: dict(TABLE_3_2))

    def __post_init__(self) -> None:
        s: dict[str, float] = {}
        for k, v in dict(self.shares).items():
            v = float(v)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"prior share for {k!r} must be a non-negative number, got {v!r}")
            s[_class_name(k)] = s.get(_class_name(k), 0.0) + v
        total = sum(s.values())
        if total <= 0:
            raise ValueError("prior shares sum to zero")
        object.__setattr__(self, "shares", {k: v / total for k, v in s.items()})

    def class_masks(self, world: World) -> dict[str, np.ndarray]:
        out = {}
        for k in self.shares:
            out[k] = world.road_mask if k == ROAD else (world.terrain == TERRAIN_NAMES[k])
        return out

    def effective_shares(self, world: World) -> dict[str, float]:
        """Shares renormalised over the classes present on ``world``."""
        masks = self.class_masks(world)
        present = {k: v for k, v in self.shares.items() if v > 0 and (masks[k].any() if k != ROAD else bool(world.roads))}
        total = sum(present.values())
        if total <= 0:
            raise ValueError(f"no class of the prior {self.shares} is present on map {world.name!r}")
        return {k: v / total for k, v in present.items()}

    def cell_weights(self, world: World, cls: str) -> np.ndarray | None:
        """Relative weights of the cells of class ``cls`` (in ``np.flatnonzero`` order of its mask); None: uniform."""
        return None

    def class_mass(self, world: World) -> dict[str, np.ndarray]:
        """(H, W) probability mass of each class present on ``world`` (each summing to its effective share)."""
        masks = self.class_masks(world)
        out = {}
        for k, share in self.effective_shares(world).items():
            m = masks[k]
            d = np.zeros(world.shape)
            w = self.cell_weights(world, k)
            if w is None:
                d[m] = share / m.sum()
            else:
                d.ravel()[np.flatnonzero(m.ravel())] = share * w / w.sum()
            out[k] = d
        return out

    def density(self, world: World) -> np.ndarray:
        """(H, W) probability mass per cell, summing to 1 (uniform within each class, or by the cell weights)."""
        d = np.zeros(world.shape)
        for mass in self.class_mass(world).values():
            d += mass
        return d


@dataclass(frozen=True, eq=False)
class RasterPrior(Prior):
    """Targets placed by a raster of weights: a cell's chance is its weight over the map's total.

    ``weights`` : (H, W) non-negative finite numbers on the map's grid (row 0
    the southernmost, as :meth:`World.from_arrays`), not all zero. A target
    lies uniformly within its cell and its class is the cell's terrain (so a
    moving target keeps to that terrain, at the terrain's speed); there are
    no road targets (the road network is lines, not cells). ``shares`` is
    empty: the shares per terrain depend on the map (:meth:`effective_shares`).
    """

    weights: np.ndarray | None = None

    def __post_init__(self) -> None:
        try:
            w = np.array(self.weights, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"prior weights must be a 2-D array of numbers, got {type(self.weights).__name__}") from None
        if w.ndim != 2 or min(w.shape) < 1:
            raise ValueError(f"prior weights must be a 2-D array (H, W), got shape {w.shape}")
        bad = ~np.isfinite(w) | (w < 0)
        if bad.any():
            i, j = (int(c) for c in np.argwhere(bad)[0])
            raise ValueError(f"prior weights must be finite and >= 0, got {float(w[i, j])!r} at row {i}, column {j}")
        if not w.sum() > 0:
            raise ValueError("prior weights sum to zero")
        w.setflags(write=False)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "shares", {})

    def __eq__(self, other) -> bool:
        return isinstance(other, RasterPrior) and np.array_equal(self.weights, other.weights)

    __hash__ = None  # type: ignore[assignment]

    def _on(self, world: World) -> np.ndarray:
        if self.weights.shape != world.shape:
            raise ValueError(f"prior weights have shape {self.weights.shape}, map {world.name!r} has "
                             f"{world.shape} cells: the raster must be on the map's grid")
        return self.weights

    def class_masks(self, world: World) -> dict[str, np.ndarray]:
        w = self._on(world)
        names = {c: n for n, c in TERRAIN_NAMES.items()}
        return {names[int(c)]: (world.terrain == c) & (w > 0) for c in np.unique(world.terrain[w > 0])}

    def effective_shares(self, world: World) -> dict[str, float]:
        w = self._on(world)
        total = float(w.sum())
        return {k: float(w[m].sum()) / total for k, m in self.class_masks(world).items()}

    def cell_weights(self, world: World, cls: str) -> np.ndarray:
        return self._on(world).ravel()[np.flatnonzero(self.class_masks(world)[cls].ravel())]


@dataclass(frozen=True)
class Motion:
    """Target speed per class (m/s); 0 means stationary."""

    speeds: dict = field(default_factory=lambda: dict(TABLE_3_3))

    def __post_init__(self) -> None:
        s = {}
        for k, v in dict(self.speeds).items():
            v = float(v)
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"target speed for {k!r} must be >= 0 m/s, got {v!r}")
            s[_class_name(k)] = v
        object.__setattr__(self, "speeds", s)

    def speed(self, cls: str) -> float:
        return self.speeds.get(cls, 0.0)

    @property
    def max_speed(self) -> float:
        return max(self.speeds.values(), default=0.0)


STATIONARY = Motion({})


@dataclass(frozen=True, eq=False)
class TargetSet:
    """Sampled targets over a time grid.

    times : (K,) s; positions : (K, N, 2) m (float32: ~1 cm over 100 km);
    terrain : (K, N) int8 terrain code under each target at each step;
    on_road : (N,) bool, road targets; ids : (N,) int64 identifiers used for
    common random numbers in the evaluator (distinct within a set);
    speeds : (N,) m/s, each target's speed (bounds its motion per step).
    """

    times: np.ndarray
    positions: np.ndarray
    terrain: np.ndarray
    on_road: np.ndarray
    ids: np.ndarray
    speeds: np.ndarray
    classes: tuple[str, ...] = ()
    class_index: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions)
        if pos.ndim != 3 or pos.shape[-1] != 2:
            raise ValueError(f"target positions must have shape (K, N, 2), got {pos.shape}")
        times = np.asarray(self.times)
        if times.shape != (pos.shape[0],):
            raise ValueError(f"target times must have shape ({pos.shape[0]},) (one per step of positions), "
                             f"got {times.shape}")
        for name, a in (("times", times), ("positions", pos), ("speeds", np.asarray(self.speeds))):
            if not np.issubdtype(a.dtype, np.number):
                raise ValueError(f"target {name} must be numbers, got dtype {a.dtype}")
            if np.isfinite(a.sum()):
                continue  # a NaN or an infinity makes the sum non-finite (a finite sum is one pass, no mask)
            bad = ~np.isfinite(a)
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                raise ValueError(f"target {name} contain a non-finite value {a[idx]!r} at index {idx}"
                                 + (" (step, target, coordinate)" if name == "positions" else ""))

    @property
    def n(self) -> int:
        return int(self.positions.shape[1])

    @property
    def n_steps(self) -> int:
        return int(self.positions.shape[0])

    @property
    def on_road_steps(self) -> np.ndarray:
        """(K, N) on-road flags (a broadcast view)."""
        return np.broadcast_to(self.on_road, self.terrain.shape)

    def subset(self, idx) -> "TargetSet":
        idx = np.asarray(idx)
        return TargetSet(self.times, self.positions[:, idx], self.terrain[:, idx], self.on_road[idx],
                         self.ids[idx], self.speeds[idx], self.classes, None if self.class_index is None else self.class_index[idx])

    def split(self, runs: int) -> list["TargetSet"]:
        """Split into ``runs`` sets of (nearly) equal size, in order."""
        return [self.subset(i) for i in np.array_split(np.arange(self.n), runs)]


def _sample_in_cells(world: World, mask: np.ndarray, n: int, rng: np.random.Generator,
                     weights: np.ndarray | None = None) -> np.ndarray:
    cells = np.flatnonzero(mask.ravel())
    if weights is None:
        pick = cells[rng.integers(0, cells.size, size=n)]
    else:
        pick = cells[rng.choice(cells.size, size=n, p=weights / weights.sum())]
    i, j = np.divmod(pick, world.shape[1])
    u = rng.random((n, 2))
    return np.stack([(j + u[:, 0]) * world.cell_size, (i + u[:, 1]) * world.cell_size], axis=1)


def _road_point(world: World, road: np.ndarray, s: np.ndarray) -> np.ndarray:
    out = np.empty((s.size, 2))
    for r in np.unique(road):
        m = road == r
        S = world.road_arclength(int(r))
        line = world.roads[int(r)]
        out[m, 0] = np.interp(s[m], S, line[:, 0])
        out[m, 1] = np.interp(s[m], S, line[:, 1])
    return out


def sample_targets(
    world: World,
    n: int,
    times: np.ndarray,
    rng: np.random.Generator | int | None,
    *,
    prior: Prior | None = None,
    motion: Motion | None = None,
    id_offset: int = 0,
    max_retries: int = 8,
) -> TargetSet:
    """Draw ``n`` targets from ``prior`` and move them over ``times``.

    rng : a numpy Generator or an int seed (the same seed gives the same set).
    times : (K,) uniform grid, s. Returns a :class:`TargetSet`.
    """
    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"number of targets must be a positive integer, got {n!r}")
    n = int(n)
    rng = np.random.default_rng(rng)
    prior = prior or Prior()
    motion = motion or Motion()
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.size < 1:
        raise ValueError(f"times must be a 1-D array, got shape {times.shape}")
    from .files import check_memory

    # positions (float32, K x n x 2) plus the sampling's own work arrays, measured at ~10 bytes per target-step
    check_memory(10.0 * n * times.size, f"sampling {n:,} targets over {times.size} samples")
    dt = float(times[1] - times[0]) if times.size > 1 else 0.0
    shares = prior.effective_shares(world)
    classes = tuple(shares)
    cls = rng.choice(len(classes), size=n, p=np.array([shares[c] for c in classes]))
    pos = np.empty((n, 2))
    heading = rng.uniform(0, 2 * np.pi, size=n)
    is_road = np.zeros(n, dtype=bool)
    speed = np.zeros(n)
    home = np.full(n, -1, dtype=np.int64)  # terrain code an off-road target must stay in
    road_id = np.zeros(n, dtype=np.int64)
    road_s = np.zeros(n)
    road_dir = np.ones(n)
    masks = prior.class_masks(world)
    for c_i, c in enumerate(classes):
        m = cls == c_i
        cnt = int(m.sum())
        if cnt == 0:
            continue
        speed[m] = motion.speed(c)
        if c == ROAD:
            is_road[m] = True
            L = world.road_lengths
            road_id[m] = rng.choice(L.size, size=cnt, p=L / L.sum())
            road_s[m] = rng.random(cnt) * L[road_id[m]]
            road_dir[m] = np.where(rng.random(cnt) < 0.5, -1.0, 1.0)
            pos[m] = _road_point(world, road_id[m], road_s[m])
        else:
            home[m] = TERRAIN_NAMES[c]
            pos[m] = _sample_in_cells(world, masks[c], cnt, rng, prior.cell_weights(world, c))
    # order targets as [moving off-road | moving on-road | stationary] so every
    # per-step write below is a contiguous slice
    kind = np.where(speed == 0, 2, np.where(is_road, 1, 0))
    order = np.argsort(kind, kind="stable")
    cls, pos, heading, is_road, speed, home = cls[order], pos[order], heading[order], is_road[order], speed[order], home[order]
    road_id, road_s, road_dir = road_id[order], road_s[order], road_dir[order]
    n_off = int((kind == 0).sum())
    n_road = int((kind == 1).sum())
    K = times.size
    P = np.empty((K, n, 2), dtype=np.float32)
    P[:] = pos[None].astype(np.float32)
    T = np.empty((K, n), dtype=np.int8)
    T[:] = world.terrain_at(pos)[None]
    off = slice(0, n_off)
    road = slice(n_off, n_off + n_road)
    Lr = world.road_lengths
    xo, yo = pos[off, 0].copy(), pos[off, 1].copy()
    ho = heading[off]
    step_o = speed[off] * dt
    cos_o, sin_o = np.cos(ho), np.sin(ho)
    home_o = home[off]
    terrain_flat = world.terrain.ravel()
    H_, W = world.shape
    inv = 1.0 / world.cell_size
    xmax, ymax = world.width, world.height
    rs, rdir, rid = road_s[road], road_dir[road], road_id[road]
    rstep = speed[road] * dt

    def cell_of(x, y):
        i = (y * inv).astype(np.int64)
        j = (x * inv).astype(np.int64)
        np.clip(i, 0, H_ - 1, out=i)
        np.clip(j, 0, W - 1, out=j)
        return i * W + j

    def stays(x, y, home):
        """Whether points (x, y) lie in the region and on the terrain ``home``."""
        return (x >= 0) & (x < xmax) & (y >= 0) & (y < ymax) & (terrain_flat[cell_of(x, y)] == home)

    for k in range(1, K):
        if n_off:
            nx = xo + step_o * cos_o
            ny = yo + step_o * sin_o
            bad = np.flatnonzero(~stays(nx, ny, home_o))
            for _ in range(max_retries):
                if bad.size == 0:
                    break
                h = rng.uniform(0, 2 * np.pi, size=bad.size)
                cos_o[bad], sin_o[bad] = np.cos(h), np.sin(h)
                bx = xo[bad] + step_o[bad] * cos_o[bad]
                by = yo[bad] + step_o[bad] * sin_o[bad]
                good = stays(bx, by, home_o[bad])
                nx[bad[good]] = bx[good]
                ny[bad[good]] = by[good]
                bad = bad[~good]
            if bad.size:  # no valid heading found this step: stay put
                nx[bad] = xo[bad]
                ny[bad] = yo[bad]
            xo, yo = nx, ny
            P[k, off, 0] = xo
            P[k, off, 1] = yo
        if n_road:
            rs = rs + rdir * rstep
            L = Lr[rid]
            over = rs > L
            under = rs < 0
            rs = np.where(over, 2 * L - rs, np.where(under, -rs, rs))
            rdir = np.where(over | under, -rdir, rdir)
            rp = _road_point(world, rid, rs)
            P[k, road] = rp
            T[k, road] = terrain_flat[cell_of(rp[:, 0], rp[:, 1])]
    ids = np.arange(n, dtype=np.int64) + int(id_offset)
    return TargetSet(times=times, positions=P, terrain=T, on_road=is_road, ids=ids, speeds=speed,
                     classes=classes, class_index=cls.astype(np.int8))
