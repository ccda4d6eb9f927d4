"""The world: a terrain raster, an altitude raster and a road (or trail) network.

Coordinates are metres in a local frame whose origin is the lower-left corner
of the region; ``x`` grows east (columns), ``y`` grows north (rows). Cell
``(i, j)`` covers ``[j*c, (j+1)*c) x [i*c, (i+1)*c)`` for cell size ``c``.

Map file format (``.npz``, written by :meth:`World.save`):

============== ============ ===============================================
key            dtype/shape  meaning
============== ============ ===============================================
``terrain``    int8 (H, W)  :class:`Terrain` code per cell
``altitude``   float (H, W) terrain altitude above sea level, metres
``road_mask``  bool (H, W)  cells crossed by a road or trail
``road_xy``    float (P, 2) all road polyline vertices, metres, concatenated
``road_start`` int (R+1,)   polyline ``r`` is ``road_xy[road_start[r]:road_start[r+1]]``
``cell_size``  float ()     cell width, metres
``name``       str ()       map name
``crs``        str ()       coordinate reference system (``"EPSG:32633"`` or WKT), ``""`` for none
``origin``     float (2,)   the lower-left corner in the CRS's coordinates, metres
``format``     str ()       ``"trajopt_sat.map/1"``
============== ============ ===============================================

``crs`` and ``origin`` are optional (files without them load with
``crs=None`` and origin ``(0, 0)``). A world with a CRS knows where it is on
Earth: local ``(x, y)`` is ``(X - origin[0], Y - origin[1])`` in the CRS's
coordinates ``(X, Y)`` (a projected CRS in metres; see :mod:`trajopt_sat.geo`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

MAP_FORMAT = "trajopt_sat.map/1"


class Terrain(IntEnum):
    """Terrain codes stored in the terrain raster."""

    MOUNTAIN = 0
    DESERT = 1
    FOREST = 2
    WATER = 3
    CAMPSITE = 4
    OPEN = 5


TERRAIN_NAMES: dict[str, int] = {t.name.lower(): int(t) for t in Terrain}


def terrain_code(name: str | int) -> int:
    """The integer code of a terrain given by name (``"mountain"``) or code."""
    if isinstance(name, (int, np.integer)):
        if int(name) not in TERRAIN_NAMES.values():
            raise ValueError(f"terrain code {name!r} is not one of {sorted(TERRAIN_NAMES.values())}")
        return int(name)
    try:
        return TERRAIN_NAMES[str(name).lower()]
    except KeyError:
        raise ValueError(f"terrain {name!r} is not one of {sorted(TERRAIN_NAMES)}") from None


def _as_polylines(roads) -> tuple[np.ndarray, ...]:
    out = []
    for r, line in enumerate(roads or ()):
        a = np.asarray(line, dtype=float)
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
            raise ValueError(f"roads[{r}] must have shape (M>=2, 2), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"roads[{r}] contains a non-finite vertex")
        out.append(a)
    return tuple(out)


def rasterize_polylines(polylines, shape: tuple[int, int], cell_size: float) -> np.ndarray:
    """Boolean mask of the cells of a ``shape`` grid crossed by any polyline."""
    mask = np.zeros(shape, dtype=bool)
    step = cell_size / 4.0
    for line in polylines:
        seg = np.diff(line, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        for p0, d, length in zip(line[:-1], seg, lengths):
            n = max(2, int(np.ceil(length / step)) + 1)
            s = np.linspace(0.0, 1.0, n)[:, None]
            pts = p0 + s * d
            j = np.clip((pts[:, 0] // cell_size).astype(int), 0, shape[1] - 1)
            i = np.clip((pts[:, 1] // cell_size).astype(int), 0, shape[0] - 1)
            mask[i, j] = True
    return mask


@dataclass(frozen=True, eq=False)
class World:
    """A rectangular region described by rasters (immutable value).

    Every road vertex must lie in the region (a road leaving the map is cut
    at its edge first: :func:`trajopt_sat.geo.clip_lines`).

    Parameters
    ----------
    terrain : (H, W) int array of :class:`Terrain` codes.
    altitude : (H, W) float array, metres above sea level.
    cell_size : cell width in metres (square cells).
    roads : polylines, each an (M, 2) array of vertices in metres.
    road_mask : (H, W) bool; derived from ``roads`` when omitted.
    name : a label.
    crs : the projected coordinate reference system of the map (an
        ``"EPSG:xxxx"`` string or WKT), or None for a map not placed on
        Earth (the built-in synthetic maps).
    origin : ``(X, Y)`` of the lower-left corner in the CRS, metres.
    """

    terrain: np.ndarray
    altitude: np.ndarray
    cell_size: float
    roads: tuple[np.ndarray, ...] = ()
    road_mask: np.ndarray | None = None
    name: str = "map"
    crs: str | None = None
    origin: tuple[float, float] = (0.0, 0.0)
    _road_cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        terrain = np.asarray(self.terrain)
        if terrain.dtype == bool or not (np.issubdtype(terrain.dtype, np.integer)
                                         or np.issubdtype(terrain.dtype, np.floating)):
            raise ValueError(f"terrain must be a 2-D array of integer terrain codes {dict(TERRAIN_NAMES)}, got "
                             f"{type(self.terrain).__name__} of dtype {terrain.dtype} (terrain names are converted "
                             f"with trajopt_sat.world.terrain_code)")
        try:
            altitude = np.asarray(self.altitude, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"altitude must be a 2-D array of metres, got {type(self.altitude).__name__} "
                             f"of dtype {np.asarray(self.altitude).dtype}") from None
        if terrain.ndim != 2:
            raise ValueError(f"terrain must be a 2-D array, got shape {terrain.shape}")
        if altitude.shape != terrain.shape:
            raise ValueError(f"altitude has shape {altitude.shape}, terrain has shape {terrain.shape}: they must match")
        if min(terrain.shape) < 2:
            raise ValueError(f"terrain must be at least 2 x 2 cells, got shape {terrain.shape}")
        if not np.issubdtype(terrain.dtype, np.integer):
            if not np.all(np.mod(terrain, 1) == 0):
                raise ValueError("terrain must hold integer terrain codes")
        codes = np.unique(terrain)
        bad = set(int(c) for c in codes) - set(TERRAIN_NAMES.values())
        if bad:
            raise ValueError(f"terrain holds unknown codes {sorted(bad)}; known: {dict(TERRAIN_NAMES)}")
        if not np.all(np.isfinite(altitude)):
            raise ValueError("altitude contains NaN or infinite values")
        cs = float(self.cell_size)
        if not np.isfinite(cs) or cs <= 0:
            raise ValueError(f"cell_size must be a positive finite number of metres, got {self.cell_size!r}")
        roads = _as_polylines(self.roads)
        h, w = terrain.shape
        slack = 1e-9 * cs * max(h, w)
        for r, line in enumerate(roads):
            out = (line[:, 0] < -slack) | (line[:, 0] > w * cs + slack) | (line[:, 1] < -slack) | (line[:, 1] > h * cs + slack)
            if out.any():
                k = int(np.flatnonzero(out)[0])
                raise ValueError(f"roads[{r}] vertex {k} at {tuple(float(c) for c in line[k])} m lies outside the map "
                                 f"[0, {w * cs:g}] x [0, {h * cs:g}] m; cut roads at the map's edge first "
                                 f"(trajopt_sat.geo.clip_lines)")
        origin = tuple(float(c) for c in self.origin)
        if len(origin) != 2 or not all(np.isfinite(origin)):
            raise ValueError(f"origin must be two finite coordinates, got {self.origin!r}")
        crs = None
        if self.crs is not None:
            from .geo import normalize_crs

            crs = normalize_crs(self.crs, what="World crs")
        if self.road_mask is None:
            mask = rasterize_polylines(roads, terrain.shape, cs)
        else:
            mask = np.asarray(self.road_mask, dtype=bool)
            if mask.shape != terrain.shape:
                raise ValueError(f"road_mask has shape {mask.shape}, terrain has shape {terrain.shape}: they must match")
        terrain = terrain.astype(np.int8)
        for a in (terrain, altitude, mask):
            a.setflags(write=False)
        object.__setattr__(self, "terrain", terrain)
        object.__setattr__(self, "altitude", altitude)
        object.__setattr__(self, "road_mask", mask)
        object.__setattr__(self, "roads", roads)
        object.__setattr__(self, "cell_size", cs)
        object.__setattr__(self, "origin", origin)
        object.__setattr__(self, "crs", crs)

    # ------------------------------------------------------------------ geometry
    @property
    def shape(self) -> tuple[int, int]:
        return self.terrain.shape  # type: ignore[return-value]

    @property
    def width(self) -> float:
        """Extent in x, metres."""
        return self.terrain.shape[1] * self.cell_size

    @property
    def height(self) -> float:
        """Extent in y, metres."""
        return self.terrain.shape[0] * self.cell_size

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` in metres."""
        return (0.0, self.width, 0.0, self.height)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Boolean array: which points ``(..., 2)`` lie inside the region."""
        xy = np.asarray(xy)
        x, y = xy[..., 0], xy[..., 1]
        return (x >= 0) & (x <= self.width) & (y >= 0) & (y <= self.height)

    def cell_index(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column indices ``(i, j)`` of points ``(..., 2)``, clipped to the grid."""
        xy = np.asarray(xy)
        inv = 1.0 / self.cell_size
        # np.asarray: for a single point the products are numpy scalars, and
        # np.clip(..., out=scalar) fails
        j = np.asarray(xy[..., 0] * inv).astype(np.int64)
        i = np.asarray(xy[..., 1] * inv).astype(np.int64)
        np.clip(j, 0, self.terrain.shape[1] - 1, out=j)
        np.clip(i, 0, self.terrain.shape[0] - 1, out=i)
        return i, j

    def flat_index(self, xy: np.ndarray) -> np.ndarray:
        """Flat (row-major) cell index of points ``(..., 2)``, clipped to the grid."""
        i, j = self.cell_index(xy)
        return i * self.terrain.shape[1] + j

    def terrain_at(self, xy: np.ndarray) -> np.ndarray:
        return self.terrain.ravel()[self.flat_index(xy)]

    def altitude_at(self, xy: np.ndarray) -> np.ndarray:
        return self.altitude.ravel()[self.flat_index(xy)]

    def road_at(self, xy: np.ndarray) -> np.ndarray:
        return self.road_mask.ravel()[self.flat_index(xy)]

    def cell_centres(self) -> np.ndarray:
        """(H, W, 2) array of cell centre coordinates in metres."""
        h, w = self.terrain.shape
        xs = (np.arange(w) + 0.5) * self.cell_size
        ys = (np.arange(h) + 0.5) * self.cell_size
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx, gy], axis=-1)

    @property
    def road_lengths(self) -> np.ndarray:
        """Length of each road polyline, metres."""
        if "lengths" not in self._road_cache:
            self._road_cache["lengths"] = np.array(
                [np.hypot(*np.diff(r, axis=0).T).sum() for r in self.roads], dtype=float
            )
        return self._road_cache["lengths"]

    def road_arclength(self, r: int) -> np.ndarray:
        """Cumulative arclength at the vertices of road ``r``."""
        key = ("s", r)
        if key not in self._road_cache:
            seg = np.hypot(*np.diff(self.roads[r], axis=0).T)
            self._road_cache[key] = np.concatenate([[0.0], np.cumsum(seg)])
        return self._road_cache[key]

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | Path) -> Path:
        """Write the map as an ``.npz`` file (format in the module docstring)."""
        path = Path(path)
        if self.roads:
            road_xy = np.concatenate(self.roads, axis=0)
            starts = np.concatenate([[0], np.cumsum([len(r) for r in self.roads])])
        else:
            road_xy = np.zeros((0, 2))
            starts = np.zeros(1, dtype=np.int64)
        with open(path, "wb") as fh:
            np.savez_compressed(
                fh,
                terrain=self.terrain,
                altitude=self.altitude,
                road_mask=self.road_mask,
                road_xy=road_xy,
                road_start=starts.astype(np.int64),
                cell_size=np.float64(self.cell_size),
                name=np.str_(self.name),
                crs=np.str_(self.crs or ""),
                origin=np.asarray(self.origin, dtype=float),
                format=np.str_(MAP_FORMAT),
            )
        return path

    @classmethod
    def load(cls, path: str | Path) -> "World":
        """Read a map written by :meth:`save`. Raises ValueError on a bad file."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise ValueError(f"map file {str(path)!r} does not exist") from None
        except Exception as exc:  # noqa: BLE001 - any unreadable file is a ValueError
            raise ValueError(f"map file {str(path)!r} is not a readable .npz map: {exc}") from None
        fmt = str(data.get("format", ""))
        if fmt != MAP_FORMAT:
            raise ValueError(f"map file {str(path)!r} has format {fmt!r}, expected {MAP_FORMAT!r}")
        for key in ("terrain", "altitude", "cell_size"):
            if key not in data:
                raise ValueError(f"map file {str(path)!r} lacks the field {key!r}")
        starts = data.get("road_start", np.zeros(1, dtype=np.int64))
        road_xy = data.get("road_xy", np.zeros((0, 2)))
        roads = tuple(road_xy[starts[r]:starts[r + 1]] for r in range(len(starts) - 1))
        return cls(
            terrain=data["terrain"],
            altitude=data["altitude"],
            cell_size=float(data["cell_size"]),
            roads=roads,
            road_mask=data.get("road_mask"),
            name=str(data.get("name", path.stem)),
            crs=(str(data["crs"]) or None) if "crs" in data else None,
            origin=tuple(data["origin"]) if "origin" in data else (0.0, 0.0),
        )

    @classmethod
    def from_arrays(
        cls,
        terrain,
        altitude,
        cell_size: float,
        *,
        roads=(),
        road_mask=None,
        name: str = "map",
        crs: str | None = None,
        origin: tuple[float, float] = (0.0, 0.0),
    ) -> "World":
        """Build a world from plain numpy arrays (same validation as the constructor).

        Row ``i`` of the arrays is the ``i``-th row from the *south* (``y``
        grows with the row index), unlike a GeoTIFF's first row, which is the
        northernmost (:meth:`from_geotiff` flips it).
        """
        return cls(terrain=np.asarray(terrain), altitude=np.asarray(altitude), cell_size=cell_size,
                   roads=tuple(roads), road_mask=road_mask, name=name, crs=crs, origin=origin)

    @classmethod
    def from_geotiff(cls, elevation, landcover=None, roads=None, trails=None, classes=None, crs=None, *,
                     cell_size: float | None = None, default_terrain: str | int = "open",
                     name: str | None = None) -> "World":
        """A world from an elevation GeoTIFF, an optional land-cover raster and GeoJSON roads and trails.

        See :func:`trajopt_sat.geo.read_geodata` for the arguments (needs the
        ``geo`` extra: rasterio, pyproj, shapely). Raises
        :class:`trajopt_sat.geo.GeoDataError` (a ValueError) naming the file
        and the problem.
        """
        from .geo import read_geodata

        return cls(**read_geodata(elevation, landcover=landcover, roads=roads, trails=trails, classes=classes,
                                  crs=crs, cell_size=cell_size, default_terrain=default_terrain, name=name,
                                  terrain_code=terrain_code))


def load_map(path, *, landcover=None, roads=None, trails=None, classes=None, crs=None) -> World:
    """A map file: ``.npz`` (:meth:`World.load`) or a GeoTIFF elevation (:meth:`World.from_geotiff`)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix == ".npz":
        if any(v is not None for v in (landcover, roads, trails, classes, crs)):
            raise ValueError(f"map file {str(p)!r} is an .npz map: landcover, roads, trails, classes and crs "
                             f"belong to GeoTIFF maps")
        return World.load(p)
    if suffix in (".tif", ".tiff"):
        return World.from_geotiff(p, landcover=landcover, roads=roads, trails=trails, classes=classes, crs=crs)
    raise ValueError(f"map file {str(p)!r}: expected an .npz map or a GeoTIFF (.tif, .tiff)")
