"""Geodata in: GeoTIFF elevation and land cover, GeoJSON roads, the CRS kept on the World; bad files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

rasterio = pytest.importorskip("rasterio")
pyproj = pytest.importorskip("pyproj")
from rasterio.transform import from_origin  # noqa: E402

from trajopt_sat import cli  # noqa: E402
from trajopt_sat.geo import (WORLDCOVER_CLASSES, GeoDataError, clip_lines, from_lonlat, georeference,  # noqa: E402
                             to_lonlat, write_demo_area)
from trajopt_sat.scenario import Scenario, builtin_scenario  # noqa: E402
from trajopt_sat.sensors import CameraSensor  # noqa: E402
from trajopt_sat.targets import STATIONARY  # noqa: E402
from trajopt_sat.planfile import save_plan  # noqa: E402
from trajopt_sat.vehicles import Vehicle  # noqa: E402
from trajopt_sat.world import TERRAIN_NAMES, World  # noqa: E402


@pytest.fixture(scope="module")
def area(tmp_path_factory):
    folder = tmp_path_factory.mktemp("area")
    files = write_demo_area(folder, shape=(40, 60), cell_size=30.0)
    world = World.from_geotiff(files["elevation"], landcover=files["landcover"], roads=files["roads"],
                               trails=files["trails"], classes=WORLDCOVER_CLASSES)
    return files, world


def _tif(path, data, *, crs="EPSG:32633", transform=None, nodata=None, dtype="float32"):
    h, w = data.shape
    transform = transform or from_origin(500_000.0, 5_101_200.0, 30.0, 30.0)
    kw = {"crs": crs} if crs else {}
    with rasterio.open(path, "w", driver="GTiff", height=h, width=w, count=1, dtype=dtype, transform=transform,
                       nodata=nodata, **kw) as dst:
        dst.write(data.astype(dtype), 1)
    return path


def test_world_from_geotiff_grid_crs_origin(area):
    files, world = area
    assert world.shape == (40, 60) and world.cell_size == 30.0
    assert world.crs == "EPSG:32633"
    assert world.origin == (500_010.0, 5_100_000.0)
    with rasterio.open(files["elevation"]) as src:
        raw = src.read(1)
    # row 0 of the world is the southernmost: the raster's last row
    np.testing.assert_allclose(world.altitude[0], raw[-1])
    np.testing.assert_allclose(world.altitude[-1], raw[0])
    # land cover (15 m cells, a larger extent) resampled onto the 30 m grid, classes mapped
    present = {n for n, c in TERRAIN_NAMES.items() if (world.terrain == c).any()}
    assert {"open", "mountain", "forest"} <= present


def test_roads_clipped_never_moved(area):
    files, world = area
    to_map = pyproj.Transformer.from_crs("EPSG:4326", world.crs, always_xy=True)
    src = json.loads(files["roads"].read_text())["features"][0]["geometry"]["coordinates"]
    X, Y = to_map.transform(*np.asarray(src).T)
    orig = np.stack([X - world.origin[0], Y - world.origin[1]], axis=1)
    road = world.roads[0]
    assert np.all((road >= -1e-9) & (road <= [world.width + 1e-9, world.height + 1e-9]))
    # the source starts and ends outside the map: the clipped road ends on the edge
    assert road[0, 0] == pytest.approx(0.0, abs=1e-6) and road[-1, 0] == pytest.approx(world.width, abs=1e-6)
    # every interior vertex is a source vertex, unchanged
    for v in road[1:-1]:
        assert np.min(np.hypot(*(orig - v).T)) < 1e-6
    assert world.road_mask.any()


def test_crs_saved_and_loaded(area, tmp_path):
    _, world = area
    back = World.load(world.save(tmp_path / "m.npz"))
    assert back.crs == world.crs and back.origin == world.origin
    ch3 = builtin_scenario("ch3").world
    assert ch3.crs is None and ch3.origin == (0.0, 0.0)
    assert World.load(ch3.save(tmp_path / "c.npz")).crs is None


def test_lonlat_round_trip(area):
    _, world = area
    xy = np.array([[0.0, 0.0], [900.0, 600.0], [1799.0, 1199.0]])
    lon, lat = to_lonlat(world, xy)
    assert 14.9 < lon.min() and lon.max() < 15.1 and 46.0 < lat.min() < lat.max() < 46.1
    np.testing.assert_allclose(from_lonlat(world, lon, lat), xy, atol=1e-6)
    with pytest.raises(ValueError, match="no CRS"):
        to_lonlat(builtin_scenario("park").world, xy)
    placed = georeference(builtin_scenario("park").world, "EPSG:32633", (450_000.0, 5_000_000.0))
    assert placed.crs == "EPSG:32633"


def test_roads_outside_the_map_are_an_error():
    t = np.zeros((10, 10), dtype=int)
    with pytest.raises(ValueError, match=r"roads\[0\] vertex 0 .* outside the map"):
        World.from_arrays(t, np.zeros((10, 10)), 100.0, roads=[np.array([[-50.0, 500.0], [500.0, 500.0]])])
    (cut,) = clip_lines([np.array([[-50.0, 500.0], [500.0, 500.0]])], (0.0, 1000.0, 0.0, 1000.0))
    np.testing.assert_allclose(cut, [[0.0, 500.0], [500.0, 500.0]])


def test_bad_geodata_names_file_and_problem(tmp_path, area):
    files, _ = area
    z = np.full((20, 30), 500.0)
    no_crs = _tif(tmp_path / "nocrs.tif", z, crs=None)
    with pytest.raises(GeoDataError, match=r"nocrs\.tif.*has no CRS"):
        World.from_geotiff(no_crs)
    geo = _tif(tmp_path / "geographic.tif", z, crs="EPSG:4326", transform=from_origin(15.0, 46.0, 0.001, 0.001))
    with pytest.raises(GeoDataError, match=r"geographic\.tif.*geographic CRS.*crs="):
        World.from_geotiff(geo)
    zn = z.copy()
    zn[3, 4] = np.nan
    nan = _tif(tmp_path / "nan.tif", zn)
    with pytest.raises(GeoDataError, match=r"nan\.tif.*1 of 600 elevation cells are no-data"):
        World.from_geotiff(nan)
    zd = z.copy()
    zd[0, 0] = -9999.0
    nodata = _tif(tmp_path / "nodata.tif", zd, nodata=-9999.0)
    with pytest.raises(GeoDataError, match=r"nodata\.tif.*no-data \(nodata = -9999"):
        World.from_geotiff(nodata)
    elev = _tif(tmp_path / "elev.tif", z)
    lc = _tif(tmp_path / "lc_shifted.tif", np.full((20, 30), 10), dtype="uint8",
              transform=from_origin(503_000.0, 5_101_200.0, 30.0, 30.0))
    with pytest.raises(GeoDataError, match=r"lc_shifted\.tif.*mismatched extents"):
        World.from_geotiff(elev, landcover=lc, classes=WORLDCOVER_CLASSES)
    lc_bad = _tif(tmp_path / "lc_values.tif", np.full((20, 30), 42), dtype="uint8")
    with pytest.raises(GeoDataError, match=r"lc_values\.tif.*raster values \[42\] have no class"):
        World.from_geotiff(elev, landcover=lc_bad, classes=WORLDCOVER_CLASSES)
    pts = tmp_path / "points.geojson"
    pts.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [15.0, 46.0]}}]}))
    with pytest.raises(GeoDataError, match=r"points\.geojson.*feature 0 is a Point"):
        World.from_geotiff(elev, roads=pts)
    with pytest.raises(GeoDataError, match=r"missing\.tif.*does not exist"):
        World.from_geotiff(tmp_path / "missing.tif")


def test_cli_bad_geodata_exit_2(tmp_path, capsys):
    plan = builtin_scenario("park")
    from solvers.patterns import ladder_plan

    f = save_plan(ladder_plan(plan), tmp_path / "plan.json")
    bad = _tif(tmp_path / "nocrs.tif", np.full((20, 30), 500.0), crs=None)
    rc = cli.main(["export", str(f), "--map", str(bad), "--altitude", "1500", "--format", "geojson", "--out",
                   str(tmp_path / "x.geojson")])
    err = capsys.readouterr().err
    assert rc == 2 and "nocrs.tif" in err and "has no CRS" in err and err.count("\n") == 1


def test_scenario_build_defaults_stated(area):
    _, world = area
    v = Vehicle("uav1", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0, start=(300.0, 300.0))
    sc = Scenario.build(world, vehicles=[v])
    assert sc.duration == 3600.0 and sc.dt == 10.0 and sc.motion == STATIONARY and sc.threats == ()
    assert isinstance(sc.sensor, CameraSensor) and sc.sensor.pd["open"] == (0.90, 0.05)
    assert sc.name == world.name and sc.length_unit == "m"
    # uniform over the cells: every cell has the same mass
    d = sc.density()
    assert d.sum() == pytest.approx(1.0) and np.ptp(d) < 1e-12
    sc2 = Scenario.build(world, vehicles=[v], prior={"forest": 1.0}, motion={"forest": 1.0}, duration=600.0)
    assert sc2.sample_targets(50, 0).positions.shape == (61, 50, 2)


@pytest.mark.parametrize("kwargs, match", [
    ({"duration": -5.0}, r"duration must be a positive number of seconds, got -5\.0"),
    ({"dt": 0}, r"dt must be a positive number of seconds, got 0"),
    ({"duration": 25.0, "dt": 10.0}, r"duration 25\.0 s must be a whole number"),
    ({"prior": "forest"}, r"prior must be a Prior or a dict .* got 'forest'"),
    ({"motion": 3}, r"motion must be a Motion .* got 3"),
    ({"sensor": "camera"}, r"sensor must be a CameraSensor or a DiskSensor, got 'camera'"),
    ({"length_unit": "league"}, r"length_unit must be one of .* got 'league'"),
    ({"prior": {"desert": 1.0, "water": 1.0}}, r"no class of the prior"),
])
def test_scenario_build_errors_name_argument_and_value(area, kwargs, match):
    _, world = area
    v = Vehicle("uav1", speed=25.0, max_turn_rate=math.radians(6), altitude=1500.0, start=(300.0, 300.0))
    if "desert" in kwargs.get("prior", {}) and (world.terrain == TERRAIN_NAMES["desert"]).any():
        kwargs = {"prior": {"water": 1.0, "campsite": 1.0}}
    with pytest.raises(ValueError, match=match):
        Scenario.build(world, vehicles=[v], **kwargs)


def test_scenario_build_vehicle_errors(area):
    _, world = area
    with pytest.raises(ValueError, match=r"vehicles must name at least one Vehicle"):
        Scenario.build(world, vehicles=[])
    low = Vehicle("low", speed=25.0, max_turn_rate=0.1, altitude=100.0, start=(300.0, 300.0))
    with pytest.raises(ValueError, match=r"vehicles\[0\] \('low'\) altitude 100 m is not above"):
        Scenario.build(world, vehicles=[low])
    with pytest.raises(ValueError, match=r"vehicles\[0\] must be a Vehicle, got str"):
        Scenario.build(world, vehicles=["uav"])
    out = Vehicle("out", speed=25.0, max_turn_rate=0.1, altitude=1500.0, start=(1e6, 300.0))
    with pytest.raises(ValueError, match=r"outside the region"):
        Scenario.build(world, vehicles=[out])
