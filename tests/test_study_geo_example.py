"""The geo example (quick): a UTM GeoTIFF planned with mpso and nlp-refine, exported, read back, a mission run."""

from __future__ import annotations

import json
import shutil

import pytest

pytest.importorskip("rasterio")

from studies.geo_example.run import HERE, run  # noqa: E402
from trajopt_sat import cli  # noqa: E402


def test_geo_example_quick(tmp_path):
    r = run(tmp_path, quick=True, seed=0)
    assert r["area"]["raster"]["crs"] == "EPSG:32633" and r["area"]["raster"]["cell_m"] == [30.0, 30.0]
    assert r["area"]["world_shape"] == [60, 90] and r["area"]["roads"] >= 2
    assert all(p["flyable"] for p in r["plans"].values()) and set(r["plans"]) == {"mpso", "nlp-refine"}
    back = r["export"]["read_back"]
    assert set(back) == {"geojson", "qgc", "wpl", "kml"}
    for rows in back.values():
        for row in rows:
            assert row["max_error_m"] < 1e-3  # each exported waypoint is a sample of the plan's track
    assert r["export"]["cli_exit_code"] == 0
    assert r["mission"]["cli_exit_code"] == 0 and r["mission"]["metrics"]["flyable"]
    assert json.loads((tmp_path / "results.json").read_text())["quick"] is True


def test_mission_file_with_bad_geotiff_exit_2(tmp_path, capsys):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "elevation.tif").write_text("not a raster")
    for name in ("landcover.tif", "roads.geojson", "trails.geojson"):
        (tmp_path / "data" / name).write_text("x")
    shutil.copy(HERE / "mission.toml", tmp_path / "mission.toml")
    rc = cli.main(["mission", "check", str(tmp_path / "mission.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "scenario.map" in err and "elevation.tif" in err and "not a raster" in err
