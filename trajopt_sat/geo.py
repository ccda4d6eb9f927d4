"""Geodata in: GeoTIFF rasters and GeoJSON lines on a projected CRS, and where a map lies on Earth.

A :class:`~trajopt_sat.world.World` works in local metres from its lower-left
corner. A world read from geodata also keeps its coordinate reference system
(``World.crs``, an ``"EPSG:xxxx"`` string or WKT) and ``World.origin``, the
lower-left corner in that CRS, so local ``(x, y)`` is ``(X - X0, Y - Y0)`` in
the CRS's coordinates and every plan made on it can be placed on Earth
(:func:`to_lonlat`, :mod:`trajopt_sat.export`).

:meth:`World.from_geotiff <trajopt_sat.world.World.from_geotiff>` (through :func:`read_geodata`) reads

* an **elevation** raster (GeoTIFF or anything rasterio opens) in a projected
  CRS; its grid becomes the map's grid (or, with ``crs=``/``cell_size=``, it
  is warped to a north-up grid of square cells in that CRS);
* an optional **land-cover** raster in any CRS, resampled to that grid by
  nearest neighbour, its values mapped to terrain codes by ``classes``
  (raster value -> terrain name or code; default: the raster holds the
  toolkit's own codes, :class:`~trajopt_sat.world.Terrain`);
* optional **roads** and **trails**: GeoJSON line strings (RFC 7946 lon/lat,
  or the CRS named by a GeoJSON ``"crs"`` member), transformed to the map's
  CRS, cut at the map's edge and otherwise never moved. Both become the
  world's road/trail network.

Bad files raise :class:`GeoDataError` (a ValueError) naming the file and the
problem: no CRS, a geographic CRS without a projection chosen, extents that do
not match, NaN or no-data elevations, land-cover values without a class.

rasterio, pyproj and shapely are the field's own libraries for this (GDAL's
raster I/O, PROJ's transformations, GEOS's geometry); they are the ``geo``
extra (``pip install "trajopt_sat[geo]"``) and are imported only here.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

#: ESA WorldCover class values -> terrain names (a starting point for that product; edit to taste)
WORLDCOVER_CLASSES: dict[int, str] = {
    10: "forest",  # tree cover
    20: "open",  # shrubland
    30: "open",  # grassland
    40: "open",  # cropland
    50: "open",  # built-up
    60: "desert",  # bare / sparse vegetation
    70: "mountain",  # snow and ice
    80: "water",  # permanent water bodies
    90: "open",  # herbaceous wetland
    95: "forest",  # mangroves
    100: "mountain",  # moss and lichen
}


class GeoDataError(ValueError):
    """A geodata file that cannot be used: ``str(err)`` is ``"FILE: problem"``."""

    def __init__(self, path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"geodata file {self.path!r}: {problem}")


def _need(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:  # pragma: no cover - the geo extra is part of dev
        raise ImportError(f"{module} is needed for geodata: pip install 'trajopt_sat[geo]'") from None


# --------------------------------------------------------------------------- CRS

def _pyproj_crs(crs, what: str):
    pyproj = _need("pyproj")
    try:
        return pyproj.CRS.from_user_input(crs)
    except Exception as exc:  # noqa: BLE001 - pyproj raises several types
        raise ValueError(f"{what} {crs!r} is not a coordinate reference system: {exc}") from None


def _crs_string(c) -> str:
    epsg = c.to_epsg(min_confidence=90)
    return f"EPSG:{epsg}" if epsg is not None else c.to_wkt()


def normalize_crs(crs, *, what: str = "crs") -> str:
    """``crs`` (EPSG code, ``"EPSG:xxxx"``, WKT, PROJ string) as ``"EPSG:xxxx"`` or WKT.

    Raises ValueError naming ``what`` and the value unless it is a projected
    CRS whose axes are in metres (the toolkit works in metres).
    """
    c = _pyproj_crs(crs, what)
    if not c.is_projected:
        raise ValueError(f"{what} {crs!r} is not a projected CRS ({c.name}); the toolkit works in metres: "
                         f"choose a projected CRS, e.g. the UTM zone of the area")
    unit = (c.axis_info[0].unit_name or "").lower() if c.axis_info else ""
    if unit not in ("metre", "meter", "m"):
        raise ValueError(f"{what} {crs!r} has axes in {unit or 'unknown units'}, not metres")
    return _crs_string(c)


def georeference(world, crs=None, origin=None):
    """``world`` placed on Earth: the same map with ``crs`` and ``origin`` set (None keeps the world's).

    A world without a CRS (the built-in synthetic maps) needs both. Returns a
    :class:`~trajopt_sat.world.World`.
    """
    from dataclasses import replace

    if crs is None and origin is None:
        if world.crs is None:
            raise ValueError(f"map {world.name!r} has no CRS: give a projected crs (e.g. 'EPSG:32633') and the "
                             f"origin (X, Y) of its lower-left corner in that CRS")
        return world
    if crs is None and world.crs is None:
        raise ValueError(f"map {world.name!r} has no CRS: an origin alone does not place it; give crs too")
    if origin is None:
        if world.crs is None:
            raise ValueError(f"map {world.name!r} has no CRS: give the origin (X, Y) of its lower-left corner "
                             f"in crs {crs!r} too")
        origin = world.origin
    o = tuple(float(v) for v in origin)
    if len(o) != 2 or not all(math.isfinite(v) for v in o):
        raise ValueError(f"origin must be two finite coordinates in metres, got {origin!r}")
    return replace(world, crs=crs if crs is not None else world.crs, origin=o, _road_cache={})


def _transformer(src, dst):
    pyproj = _need("pyproj")
    return pyproj.Transformer.from_crs(pyproj.CRS.from_user_input(src), pyproj.CRS.from_user_input(dst),
                                       always_xy=True)


def to_lonlat(world, xy) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 longitude and latitude (degrees) of local points ``xy`` (..., 2) m on ``world`` (which has a CRS)."""
    if world.crs is None:
        raise ValueError(f"map {world.name!r} has no CRS: it is not placed on Earth (see trajopt_sat.geo.georeference)")
    xy = np.asarray(xy, dtype=float)
    t = _transformer(world.crs, "EPSG:4326")
    lon, lat = t.transform(xy[..., 0] + world.origin[0], xy[..., 1] + world.origin[1])
    return np.asarray(lon), np.asarray(lat)


def from_lonlat(world, lon, lat) -> np.ndarray:
    """Local ``(..., 2)`` metres on ``world`` of WGS84 longitudes and latitudes (degrees)."""
    if world.crs is None:
        raise ValueError(f"map {world.name!r} has no CRS: it is not placed on Earth (see trajopt_sat.geo.georeference)")
    t = _transformer("EPSG:4326", world.crs)
    X, Y = t.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
    return np.stack([np.asarray(X) - world.origin[0], np.asarray(Y) - world.origin[1]], axis=-1)


# --------------------------------------------------------------------------- lines

def clip_lines(lines: Sequence, bounds: tuple[float, float, float, float]) -> tuple[np.ndarray, ...]:
    """Polylines ``(M, 2)`` cut at the rectangle ``bounds = (xmin, xmax, ymin, ymax)``.

    Vertices inside are kept exactly; a line leaving the rectangle ends at the
    edge (a new vertex on it), and one that comes back starts a new polyline.
    Parts outside are dropped. Returns the pieces (each with >= 2 vertices).
    """
    shapely = _need("shapely")
    xmin, xmax, ymin, ymax = (float(b) for b in bounds)
    box = shapely.box(xmin, ymin, xmax, ymax)
    out = []
    for line in lines:
        a = np.asarray(line, dtype=float)
        if len(a) < 2:
            continue
        for piece in _line_parts(shapely.LineString(a).intersection(box)):
            c = np.asarray(piece.coords, dtype=float)[:, :2]
            c[:, 0] = np.clip(c[:, 0], xmin, xmax)
            c[:, 1] = np.clip(c[:, 1], ymin, ymax)
            out.append(c)
    return tuple(out)


def _line_parts(geom) -> list:
    if geom.is_empty:
        return []
    if geom.geom_type == "LineString":
        return [geom] if geom.length > 0 else []
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in _line_parts(g)]
    return []  # points where a line touches the edge


def read_lines(path, crs) -> list[np.ndarray]:
    """The line strings of a GeoJSON file as ``(M, 2)`` arrays in ``crs`` coordinates (metres).

    Coordinates are RFC 7946 WGS84 lon/lat unless the file has a ``"crs"``
    member naming another CRS (the older GeoJSON convention). LineString and
    MultiLineString geometries are read (in a FeatureCollection, a Feature or
    bare); any other geometry type is an error naming the feature.
    """
    shapely = _need("shapely")
    p = Path(path)
    if p.suffix.lower() not in (".geojson", ".json"):
        raise GeoDataError(p, f"is not GeoJSON (.geojson or .json); convert other vector formats first, e.g. "
                              f"'ogr2ogr -f GeoJSON out.geojson {p.name}'")
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise GeoDataError(p, "does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise GeoDataError(p, f"is not readable GeoJSON: {exc}") from None
    src_crs = "EPSG:4326"
    if isinstance(data, dict) and isinstance(data.get("crs"), dict):
        name = (data["crs"].get("properties") or {}).get("name")
        if name:
            try:
                _pyproj_crs(name, "crs")
            except ValueError as exc:
                raise GeoDataError(p, str(exc)) from None
            src_crs = name
    if not isinstance(data, dict) or "type" not in data:
        raise GeoDataError(p, "has no GeoJSON 'type'")
    if data["type"] == "FeatureCollection":
        geoms = [(i, f.get("geometry")) for i, f in enumerate(data.get("features", []))]
    elif data["type"] == "Feature":
        geoms = [(0, data.get("geometry"))]
    else:
        geoms = [(0, data)]
    t = _transformer(src_crs, crs)
    out = []
    for i, g in geoms:
        if g is None:
            continue
        try:
            geom = shapely.geometry.shape(g)
        except Exception as exc:  # noqa: BLE001
            raise GeoDataError(p, f"feature {i} has an unreadable geometry: {exc}") from None
        if geom.geom_type not in ("LineString", "MultiLineString"):
            raise GeoDataError(p, f"feature {i} is a {geom.geom_type}; roads and trails must be LineString or "
                                  f"MultiLineString")
        for part in _line_parts(geom):
            c = np.asarray(part.coords, dtype=float)[:, :2]
            if not np.all(np.isfinite(c)):
                raise GeoDataError(p, f"feature {i} has a non-finite coordinate")
            X, Y = t.transform(c[:, 0], c[:, 1])
            xy = np.stack([np.asarray(X), np.asarray(Y)], axis=1)
            if not np.all(np.isfinite(xy)):
                raise GeoDataError(p, f"feature {i} cannot be transformed from {src_crs} to the map's CRS")
            out.append(xy)
    return out


# --------------------------------------------------------------------------- rasters

def _open(path):
    rasterio = _need("rasterio")
    p = Path(path)
    if not p.exists():
        raise GeoDataError(p, "does not exist")
    try:
        return rasterio.open(p)
    except Exception as exc:  # noqa: BLE001 - rasterio.errors.RasterioIOError and friends
        raise GeoDataError(p, f"is not a raster rasterio can read: {exc}") from None


def _is_north_up_square(t) -> bool:
    return t.b == 0 and t.d == 0 and t.a > 0 and t.e < 0 and abs(t.a + t.e) <= 1e-9 * t.a


def read_geodata(elevation, landcover=None, roads=None, trails=None, classes: Mapping | None = None,
                 crs=None, *, cell_size: float | None = None, default_terrain: str | int = "open",
                 name: str | None = None, terrain_code=None) -> dict:
    """The arguments of a :class:`~trajopt_sat.world.World` read from geodata files (module docstring).

    :meth:`World.from_geotiff <trajopt_sat.world.World.from_geotiff>` is the
    way to call it; ``terrain_code`` maps a terrain name or code to its code
    (:func:`trajopt_sat.world.terrain_code`).

    elevation : path of the elevation raster (band 1, metres above sea level).
    landcover : path of a land-cover raster (band 1), or None (every cell is
        ``default_terrain``).
    roads, trails : paths of GeoJSON files of line strings, or None.
    classes : land-cover raster value -> terrain name or code; None: the
        raster holds terrain codes (0 mountain, 1 desert, 2 forest, 3 water,
        4 campsite, 5 open). :data:`WORLDCOVER_CLASSES` maps ESA WorldCover.
    crs : the projected CRS of the map; None keeps the elevation's (which
        must then be projected). Given, the elevation is warped to it.
    cell_size : metres; None keeps the elevation's cells (their smaller side
        when they are not square, which warps the raster to square cells).
    name : the map's name (default: the elevation file's stem).

    The grid is the elevation's: land cover is resampled onto it by nearest
    neighbour, elevations (when warped) bilinearly. Row order is flipped so
    that the world's row 0 is the southernmost. ``World.origin`` is the
    lower-left corner of the grid in the CRS. Raises :class:`GeoDataError`.
    """
    _need("rasterio")
    from rasterio.crs import CRS as RioCRS
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, reproject, transform_bounds

    epath = Path(elevation)
    with _open(epath) as src:
        if src.crs is None:
            raise GeoDataError(epath, "has no CRS (coordinate reference system); assign one, e.g. "
                                      "'gdal_edit.py -a_srs EPSG:32633 FILE'")
        if crs is None:
            if not src.crs.is_projected:
                raise GeoDataError(epath, f"has a geographic CRS ({src.crs.to_string()}, degrees) and no projection "
                                          f"was chosen: pass crs='EPSG:...' (a projected CRS in metres, e.g. the "
                                          f"area's UTM zone) to warp it")
            try:
                dst = normalize_crs(src.crs.to_wkt(), what="its CRS")
            except ValueError as exc:
                raise GeoDataError(epath, str(exc)) from None
        else:
            dst = normalize_crs(crs, what="crs")
        dst_rio = RioCRS.from_user_input(dst)
        t = src.transform
        same_crs = _pyproj_crs(src.crs.to_wkt(), "crs").equals(_pyproj_crs(dst, "crs"))
        band = src.read(1, masked=True)
        vals = np.ma.filled(band.astype(float), np.nan)
        bad = ~np.isfinite(vals)
        if bad.any():
            r, c = (int(v) for v in np.argwhere(bad)[0])
            raise GeoDataError(epath, f"{int(bad.sum())} of {bad.size} elevation cells are no-data "
                                      f"(nodata = {src.nodata!r}) or NaN, the first at row {r}, column {c}; "
                                      f"fill them or crop the map to the area with data")
        if same_crs and _is_north_up_square(t) and (cell_size is None or abs(cell_size - t.a) <= 1e-9 * t.a):
            cs = float(t.a)
            transform = t
            height, width = src.height, src.width
            alt = vals
        else:
            if cell_size is None:
                if not src.crs.is_projected or not same_crs:
                    raise GeoDataError(epath, f"must be warped to {dst}: give cell_size (metres) for the new grid")
                cs = float(min(math.hypot(t.a, t.d), math.hypot(t.b, t.e)))
            else:
                cs = float(cell_size)
                if not (math.isfinite(cs) and cs > 0):
                    raise ValueError(f"cell_size must be a positive number of metres, got {cell_size!r}")
            left, bottom, right, top = transform_bounds(src.crs, dst_rio, *src.bounds)
            width = max(2, int(math.floor((right - left) / cs)))
            height = max(2, int(math.floor((top - bottom) / cs)))
            transform = from_origin(left, top, cs, cs)
            alt = np.full((height, width), np.nan)
            reproject(vals, alt, src_transform=t, src_crs=src.crs, src_nodata=np.nan, dst_transform=transform,
                      dst_crs=dst_rio, dst_nodata=np.nan, resampling=Resampling.bilinear)
            bad = ~np.isfinite(alt)
            if bad.any():
                raise GeoDataError(epath, f"warped to {dst}, {int(bad.sum())} of {bad.size} cells of the "
                                          f"rectangle have no data (the source does not cover it); crop the "
                                          f"source to the area first")
    x0 = float(transform.c)
    y_top = float(transform.f)
    y0 = y_top - height * cs
    grid_bounds = (x0, y0, x0 + width * cs, y_top)

    if landcover is None:
        terrain = np.full((height, width), terrain_code(default_terrain), dtype=np.int16)
    else:
        terrain = _landcover(Path(landcover), classes, dst_rio, transform, (height, width), grid_bounds,
                             Resampling, reproject, transform_bounds, terrain_code)

    lines: list[np.ndarray] = []
    for f in (roads, trails):
        if f is None:
            continue
        local = [ln - np.array([x0, y0]) for ln in read_lines(f, dst)]
        lines.extend(clip_lines(local, (0.0, width * cs, 0.0, height * cs)))
    return {"terrain": np.flipud(terrain), "altitude": np.flipud(alt), "cell_size": cs, "roads": tuple(lines),
            "name": name if name is not None else epath.stem, "crs": dst, "origin": (x0, y0)}


def _landcover(lpath: Path, classes, dst_rio, transform, shape, grid_bounds, Resampling, reproject, transform_bounds,
               terrain_code):
    with _open(lpath) as src:
        if src.crs is None:
            raise GeoDataError(lpath, "has no CRS (coordinate reference system); assign one first")
        lb = transform_bounds(src.crs, dst_rio, *src.bounds)
        gx0, gy0, gx1, gy1 = grid_bounds
        px = max(abs(src.transform.a), abs(src.transform.e))
        slack = 0.5 * px if src.crs.is_projected else 1e-6 * max(abs(gx1 - gx0), abs(gy1 - gy0))
        if lb[0] > gx0 + slack or lb[1] > gy0 + slack or lb[2] < gx1 - slack or lb[3] < gy1 - slack:
            raise GeoDataError(lpath, f"mismatched extents: the land cover covers x {lb[0]:.1f}..{lb[2]:.1f}, "
                                      f"y {lb[1]:.1f}..{lb[3]:.1f} in the map's CRS, the elevation grid "
                                      f"x {gx0:.1f}..{gx1:.1f}, y {gy0:.1f}..{gy1:.1f}")
        raw = src.read(1)
        fill = np.iinfo(np.int64).min
        dst = np.full(shape, fill, dtype=np.int64)
        src_nodata = src.nodata
        reproject(raw.astype(np.int64) if raw.dtype.kind in "iub" else raw, dst, src_transform=src.transform,
                  src_crs=src.crs, src_nodata=src_nodata, dst_transform=transform, dst_crs=dst_rio,
                  dst_nodata=fill, resampling=Resampling.nearest)
    missing = dst == fill
    if missing.any():
        raise GeoDataError(lpath, f"{int(missing.sum())} of {missing.size} cells of the elevation grid get no "
                                  f"land cover (no-data = {src_nodata!r}, or outside the raster)")
    values = np.unique(dst)
    if classes is None:
        table = {}
        for v in values:
            try:
                table[int(v)] = terrain_code(int(v))
            except ValueError:
                pass
        unknown = [int(v) for v in values if int(v) not in table]
        if unknown:
            raise GeoDataError(lpath, f"values {unknown[:10]} are not terrain codes (0-5); pass classes= "
                                      f"(raster value -> terrain name)")
    else:
        table = {}
        for k, v in dict(classes).items():
            try:
                key = int(k)
            except (TypeError, ValueError):
                raise ValueError(f"classes: raster value {k!r} is not an integer") from None
            table[key] = terrain_code(v)
        unknown = [int(v) for v in values if int(v) not in table]
        if unknown:
            raise GeoDataError(lpath, f"raster values {unknown[:10]} have no class in classes "
                                      f"(it maps {sorted(table)})")
    out = np.empty(shape, dtype=np.int16)
    for v in values:
        out[dst == v] = table[int(v)]
    return out


# --------------------------------------------------------------------------- files

def read_weights(path, world) -> np.ndarray:
    """A raster of prior weights on ``world``'s grid, (H, W) with row 0 the southernmost (a prior's raster).

    When both the raster and the map have a CRS, the raster is resampled
    onto the map's cells by area average (a weight is a density, so a cell
    gets the mean of the raster under it) in any CRS and cell size; cells
    it does not cover, and its no-data cells, get weight 0. Otherwise it
    must have the map's shape (its first row the northernmost, as a
    GeoTIFF's). Raises :class:`GeoDataError`.
    """
    _need("rasterio")
    from rasterio.crs import CRS
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, reproject

    with _open(path) as src:
        raw = src.read(1).astype(float)
        if src.nodata is not None:
            raw[raw == src.nodata] = np.nan
        if world.crs is None or src.crs is None:
            if raw.shape != world.shape:
                raise GeoDataError(path, f"has {raw.shape[0]} x {raw.shape[1]} cells, the map {world.shape[0]} x "
                                         f"{world.shape[1]}: without a CRS on both it must be on the map's grid")
            dst = raw
        else:
            dst = np.full(world.shape, np.nan)
            x0, y0 = world.origin
            reproject(raw, dst, src_transform=src.transform, src_crs=src.crs, src_nodata=np.nan,
                      dst_transform=from_origin(x0, y0 + world.height, world.cell_size, world.cell_size),
                      dst_crs=CRS.from_user_input(world.crs), dst_nodata=np.nan, resampling=Resampling.average)
    return np.where(np.isnan(dst), 0.0, dst)[::-1].copy()


def write_demo_area(folder, *, shape: tuple[int, int] = (200, 300), cell_size: float = 30.0,
                    crs: str = "EPSG:32633", origin: tuple[float, float] = (500_010.0, 5_100_000.0),
                    seed: int = 0) -> dict[str, Path]:
    """Write a small synthetic area as real geodata files (nothing downloaded).

    An elevation GeoTIFF of ``shape = (rows, columns)`` cells of ``cell_size``
    metres in ``crs`` (default UTM zone 33N near 46 N 15 E) whose lower-left
    corner is ``origin``; a land-cover GeoTIFF at half the cell size with ESA
    WorldCover class values (:data:`WORLDCOVER_CLASSES`) on a slightly larger
    extent; and a GeoJSON (WGS84) road that runs past the map's edge and a
    trail. Returns the paths ``{"elevation", "landcover", "roads", "trails"}``.
    """
    _need("rasterio")
    import rasterio
    from rasterio.transform import from_origin

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    h, w = shape
    x0, y0 = (float(c) for c in origin)
    top = y0 + h * cell_size
    # elevation: a few smooth hills on a tilted plain, metres above sea level
    yy, xx = np.mgrid[0:h, 0:w]
    xs = (xx + 0.5) / w
    ys = 1.0 - (yy + 0.5) / h  # row 0 is north
    elev = 300.0 + 150.0 * xs
    for _ in range(6):
        cx, cy, s, a = rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9), rng.uniform(0.06, 0.18), rng.uniform(150, 600)
        elev += a * np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2 * s * s))
    files = {"elevation": folder / "elevation.tif", "landcover": folder / "landcover.tif",
             "roads": folder / "roads.geojson", "trails": folder / "trails.geojson"}
    with rasterio.open(files["elevation"], "w", driver="GTiff", height=h, width=w, count=1, dtype="float32",
                       crs=crs, transform=from_origin(x0, top, cell_size, cell_size), nodata=-9999.0) as dst:
        dst.write(elev.astype(np.float32), 1)
    # land cover at half the cells, one margin cell of 15 m beyond the map on every side
    lc_cs = cell_size / 2
    lh, lw = 2 * h + 2, 2 * w + 2
    ly, lx = np.mgrid[0:lh, 0:lw]
    X = x0 - lc_cs + (lx + 0.5) * lc_cs
    Y = top + lc_cs - (ly + 0.5) * lc_cs
    from scipy.ndimage import map_coordinates

    e = map_coordinates(elev, [np.clip((top - Y) / cell_size - 0.5, 0, h - 1),
                               np.clip((X - x0) / cell_size - 0.5, 0, w - 1)], order=1)
    noise = rng.normal(size=(lh // 8 + 2, lw // 8 + 2))
    n = map_coordinates(noise, [ly / 8.0, lx / 8.0], order=1)
    lc = np.full((lh, lw), 30, dtype=np.uint8)  # grassland -> open
    hi = np.quantile(e, 0.75)
    lc[e > hi] = 100  # high ground -> mountain
    lc[(e <= hi) & (n > 0.5)] = 10  # patches of tree cover -> forest
    lc[(e < np.quantile(e, 0.15)) & (n < -0.3)] = 60  # bare low ground -> desert
    with rasterio.open(files["landcover"], "w", driver="GTiff", height=lh, width=lw, count=1, dtype="uint8",
                       crs=crs, transform=from_origin(x0 - lc_cs, top + lc_cs, lc_cs, lc_cs), nodata=0) as dst:
        dst.write(lc, 1)
    t = _transformer(crs, "EPSG:4326")
    W, H = w * cell_size, h * cell_size

    def lonlat(pts):
        lon, lat = t.transform(x0 + pts[:, 0], y0 + pts[:, 1])
        return [[float(a), float(b)] for a, b in zip(lon, lat)]

    road = np.array([[-0.1 * W, 0.3 * H], [0.25 * W, 0.35 * H], [0.5 * W, 0.55 * H], [0.8 * W, 0.6 * H],
                     [1.1 * W, 0.75 * H]])
    trail = np.array([[0.5 * W, 0.55 * H], [0.45 * W, 0.75 * H], [0.3 * W, 0.9 * H]])
    for key, line in (("roads", road), ("trails", trail)):
        fc = {"type": "FeatureCollection",
              "features": [{"type": "Feature", "properties": {"kind": key[:-1]},
                            "geometry": {"type": "LineString", "coordinates": lonlat(line)}}]}
        files[key].write_text(json.dumps(fc))
    return files


__all__ = ["GeoDataError", "WORLDCOVER_CLASSES", "normalize_crs", "georeference", "to_lonlat", "from_lonlat",
           "clip_lines", "read_lines", "read_geodata", "write_demo_area"]
