"""The html export: a self-contained page (nothing fetched), the routes' own coordinates, a mission run's
detections and tracks, bad run folders; and headless Chromium drawing it (routes and overlay in the pixels).

The Chromium tests skip only where Chromium is missing outside CI; in CI (``CI=true``) a missing Chromium
fails them (``.ci/run`` installs Debian's package).
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyproj")
pytest.importorskip("shapely")
pytest.importorskip("js_lib_leaflet")

from PIL import Image  # noqa: E402

from trajopt_sat import cli  # noqa: E402
from trajopt_sat.export import DEFAULT_TOLERANCE, chord_factor, export_plan  # noqa: E402
from trajopt_sat.paths import resample_path  # noqa: E402
from trajopt_sat.geo import georeference, to_lonlat  # noqa: E402
from trajopt_sat.planfile import save_plan  # noqa: E402
from trajopt_sat.planning import PlanningProblem, get_planner  # noqa: E402
from trajopt_sat.plotting import TERRAIN_COLOURS  # noqa: E402
from trajopt_sat.scenario import builtin_scenario  # noqa: E402
from trajopt_sat.webmap import ROUTE_COLOURS, TERRAIN_OPACITY, MapLayers  # noqa: E402
from trajopt_sat.world import Terrain  # noqa: E402
from test_mission import SHORT_CH3  # noqa: E402

CRS, ORIGIN = "EPSG:32633", (450_000.0, 5_050_000.0)
PAGE_BG = (0xF4, 0xF4, 0xF0)  # the map container's background (webmap._PAGE_STYLE)
WINDOW = (1000, 800)

# the short Chapter 3 mission of the mission tests, 15 minutes, greedy windows, 200 true targets (detections)
MISSION = (SHORT_CH3.replace("duration = 2400.0", "duration = 900.0")
           .replace('policy = "poisson"', 'policy = "greedy"\nsteps = 2').replace("mean = 40.0", "count = 200"))


@pytest.fixture(scope="module")
def park_page(tmp_path_factory):
    """The park's trail plan (the built-in planner) exported as html, with the prior and the park's threats."""
    d = tmp_path_factory.mktemp("html")
    sc = builtin_scenario("park")
    problem = PlanningProblem.sample(sc, n_targets=10, n_guide=0, n_score=1)
    plan = get_planner("trail").plan(problem, rng=0).plan
    (f,) = export_plan(plan, sc.world, sc.vehicles, "html", d / "park.html", crs=CRS, origin=ORIGIN,
                       layers=MapLayers(prior=sc.density(), threats=sc.threats))
    return f, plan, sc


@pytest.fixture(scope="module")
def mission_page(tmp_path_factory):
    """A short ch3 mission run (detections and tracks) exported from its run folder by the CLI."""
    d = tmp_path_factory.mktemp("run")
    mfile = d / "m.toml"
    mfile.write_text(MISSION)
    assert cli.main(["mission", "run", str(mfile), "--out", str(d / "run")]) == 0
    out = d / "run_map.html"
    assert cli.main(["export", str(d / "run"), "--mission", str(mfile), "--crs", CRS, "--origin", *map(str, ORIGIN),
                     "--format", "html", "--out", str(out)]) == 0
    return out, d / "run", mfile


def _data(page: Path) -> dict:
    m = re.search(r'<script type="application/json" id="map-data">(.*?)</script>', page.read_text(), flags=re.S)
    assert m, "no map data block"
    return json.loads(m.group(1))


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


# these two strings are in Leaflet's own code and name no resource the page loads: the SVG namespace, and
# the project's address in its licence comment and default attribution prefix (the page sets the prefix to
# plain text, see the assertion below)
HARMLESS_URLS = {"http://www.w3.org/2000/svg", "https://leafletjs.com"}


def test_page_is_self_contained(park_page):
    page, _, _ = park_page
    text = page.read_text()
    p = _Tags()
    p.feed(text)
    names = [t for t, _ in p.tags]
    assert names.count("script") == 3 and "link" not in names and "img" not in names and "iframe" not in names
    for tag, attrs in p.tags:
        for key in ("src", "href", "srcset", "data", "action"):
            assert key not in attrs, f"<{tag} {key}=...>"
    # every CSS url() is inline data (or IE's VML behaviour, never loaded by a browser of today)
    urls = re.findall(r"url\(([^)]*)\)", text)
    assert urls and all(u.strip("'\"").startswith("data:") or u == "#default#VML" for u in urls), \
        sorted({u[:40] for u in urls})
    found = set(re.findall(r"https?://[A-Za-z0-9./_-]+", text))
    assert found <= HARMLESS_URLS, found - HARMLESS_URLS
    assert "setPrefix('Leaflet')" in text
    assert not re.search(r"""(src|href)\s*=\s*["']?//""", text)  # no protocol-relative references


def test_page_holds_the_routes_coordinates(park_page):
    page, plan, sc = park_page
    d = _data(page)
    world = georeference(sc.world, CRS, ORIGIN)
    assert [r["name"] for r in d["routes"]] == list(plan.names)
    for r, path, v in zip(d["routes"], plan.paths, sc.vehicles):
        lon, lat = to_lonlat(world, path.positions)
        got = np.asarray(r["line"])
        assert got.shape == (len(path), 2)
        np.testing.assert_allclose(got, np.stack([lat, lon], axis=1), atol=2e-7)  # every plan sample, lat/lon
        # the thinned waypoints: samples of the plan's track (resampled as the thinning does) at their times,
        # from the first to the last, far fewer
        fine = resample_path(path, v, chord_factor(path, DEFAULT_TOLERANCE))
        wp = np.asarray(r["waypoints"])
        idx = np.rint((wp[:, 2] - fine.times[0]) / fine.dt).astype(int)
        np.testing.assert_allclose(fine.times[idx], wp[:, 2], atol=1e-3)
        assert idx[0] == 0 and idx[-1] == len(fine) - 1 and np.all(np.diff(idx) > 0) and len(idx) < len(path) / 2
        lon, lat = to_lonlat(world, fine.positions[idx])
        np.testing.assert_allclose(wp[:, :2], np.stack([lat, lon], axis=1), atol=2e-7)
    (s, w), (n, e) = d["bounds"]
    corners = to_lonlat(world, np.array([[0, 0], [world.width, 0], [0, world.height], [world.width, world.height]]))
    assert w <= corners[0].min() and e >= corners[0].max() and s <= corners[1].min() and n >= corners[1].max()
    for key in ("terrain", "prior"):
        assert d[key].startswith("data:image/png;base64,")
        img = np.asarray(Image.open(io.BytesIO(base64.b64decode(d[key].split(",", 1)[1]))).convert("RGBA"))
        opaque = (img[..., 3] > 0).mean()
        assert 0.9 < opaque <= 1.0, (key, opaque)  # the map fills its bounds (a UTM square, nearly north-up)
    assert len(d["roads"]) == len(sc.world.roads) and d["threats"] == [] and d["mission"] is False


def test_mission_page_has_detections_and_tracks(mission_page):
    page, run, mfile = mission_page
    d = _data(page)
    events = [json.loads(x) for x in (run / "events.jsonl").read_text().splitlines()]
    dets = [e for e in events if e["type"] == "detection"]
    assert dets and len(d["detections"]) == len(dets)
    tracks = json.loads((run / "tracks.json").read_text())["tracks"]
    assert len(d["tracks"]) == len(tracks) == len(dets)
    from trajopt_sat.mission import load_mission
    from trajopt_sat.mission.setup import mission_scenario

    world = georeference(mission_scenario(load_mission(mfile)).world, CRS, ORIGIN)
    lon, lat = to_lonlat(world, np.array([e["z"] for e in dets]))
    np.testing.assert_allclose([[x["lat"], x["lon"]] for x in d["detections"]], np.stack([lat, lon], 1), atol=2e-7)
    t0 = tracks[0]
    lon, lat = to_lonlat(world, np.stack([t0["x"], t0["y"]], 1))
    np.testing.assert_allclose(d["tracks"][0]["line"], np.stack([lat, lon], 1), atol=2e-7)
    assert [t["appears_at"] for t in d["threats"]] == [600.0] and d["mission"] is True
    assert [r["name"] for r in d["routes"]] == ["uav1", "uav2"]


def test_bad_run_folders(mission_page, tmp_path, capsys):
    _, run, mfile = mission_page
    bad = tmp_path / "bad"
    shutil.copytree(run, bad)
    args = ["--mission", str(mfile), "--crs", CRS, "--origin", *map(str, ORIGIN), "--format", "html",
            "--tolerance", "0"]  # every sample a waypoint: no thinning, quick
    t = json.loads((bad / "tracks.json").read_text())
    t["tracks"][0]["x"][1] = None
    (bad / "tracks.json").write_text(json.dumps(t))
    assert cli.main(["export", str(bad), *args, "--out", str(tmp_path / "a.html")]) == 2
    assert "tracks.json: tracks[0].x must be a non-empty list of finite numbers" in capsys.readouterr().err
    (bad / "tracks.json").unlink()  # a folder from before tracks.json: no tracks, said on the page
    assert cli.main(["export", str(bad), *args, "--out", str(tmp_path / "b.html")]) == 0
    capsys.readouterr()
    d = _data(tmp_path / "b.html")
    assert d["tracks"] == [] and d["detections"] and "no tracks.json" in d["notes"][0]
    # a UAV lost to a threat: its route ends there (the loiter after it left out), marked on the page
    events = (bad / "events.jsonl").read_text()
    with open(bad / "events.jsonl", "a") as f:
        f.write(json.dumps({"t": 450.0, "step": 45, "type": "uav_lost", "uav": "uav2", "threat": 0}) + "\n")
    assert cli.main(["export", str(bad), *args, "--out", str(tmp_path / "l.html")]) == 0
    capsys.readouterr()
    r1, r2 = _data(tmp_path / "l.html")["routes"]
    assert len(r1["line"]) == 91 and r1["lost"] is None
    assert len(r2["line"]) == 46 and r2["lost"] == 450.0 and "lost at t = 450 s" in r2["info"]
    assert len(r2["waypoints"]) == 46 and r2["waypoints"][-1][2] == 450.0
    (bad / "events.jsonl").write_text(events + json.dumps({"t": 450.0, "type": "uav_lost", "uav": "uav9",
                                                           "threat": 0}) + "\n")
    assert cli.main(["export", str(bad), *args, "--out", str(tmp_path / "c.html")]) == 2
    assert "uav_lost names uav 'uav9', not one of the flown plan's uav1, uav2" in capsys.readouterr().err
    (bad / "events.jsonl").write_text(events)
    with open(bad / "events.jsonl", "a") as f:
        f.write(json.dumps({"t": 5.0, "type": "detection", "target": 1, "uav": "uav1", "z": [1.0, "x"]}) + "\n")
    assert cli.main(["export", str(bad), *args, "--out", str(tmp_path / "c.html")]) == 2
    assert "z must be two finite numbers [x, y] (m), got [1.0, 'x']" in capsys.readouterr().err
    (bad / "events.jsonl").unlink()
    assert cli.main(["export", str(bad), *args, "--out", str(tmp_path / "c.html")]) == 2
    assert "has no events.jsonl" in capsys.readouterr().err
    assert cli.main(["export", str(tmp_path), *args, "--out", str(tmp_path / "c.html")]) == 2
    assert "is a folder without flown_plan.json" in capsys.readouterr().err
    assert cli.main(["export", str(run), *args, "--scenario", "ch3", "--out", str(tmp_path / "c.html")]) == 2
    assert "give one of --scenario, --map and --mission, not --scenario and --mission" in capsys.readouterr().err
    assert cli.main(["export", str(run), *args, "--out", str(run / "tracks.json")]) == 2
    assert "is also an input of this command" in capsys.readouterr().err
    assert not (tmp_path / "c.html").exists()


def test_no_route_within_tolerance_still_draws_the_track(park_page, tmp_path, monkeypatch):
    """No thinned route found (as for a path that circles a point): the track is drawn without waypoints and
    the page says why."""
    from trajopt_sat import export

    _, plan, sc = park_page

    def no_route(path, vehicle, tolerance, *, name=None, **kw):
        raise ValueError(f"vehicle {name!r}: no thinned route within tolerance {tolerance:g} m found; "
                         "raise the tolerance")

    monkeypatch.setattr(export, "thin_path", no_route)
    (f,) = export_plan(plan, sc.world, sc.vehicles, "html", tmp_path / "p.html", crs=CRS, origin=ORIGIN)
    for r in _data(f)["routes"]:
        assert r["waypoints"] == [] and len(r["line"]) == len(plan.times)
        assert "no waypoints shown" in r["info"] and "raise the tolerance" in r["info"]
    monkeypatch.undo()
    with pytest.raises(ValueError, match=r"tolerance must be a number of metres >= 0, got -1"):
        export_plan(plan, sc.world, sc.vehicles, "html", tmp_path / "p.html", crs=CRS, origin=ORIGIN, tolerance=-1)


def test_plan_file_cli_html(park_page, tmp_path, capsys):
    _, plan, _ = park_page
    pf = save_plan(plan, tmp_path / "park.json")
    out = tmp_path / "park.html"
    assert cli.main(["export", str(pf), "--scenario", "park", "--crs", CRS, "--origin", *map(str, ORIGIN),
                     "--format", "html", "--out", str(out), "--tolerance", "0"]) == 0
    assert "html" in capsys.readouterr().out
    d = _data(out)
    assert d["title"] == "park" and d["prior"] and len(d["routes"]) == 2
    assert len(d["routes"][0]["waypoints"]) == len(plan.times)  # tolerance 0 keeps every sample


# --------------------------------------------------------------------------- headless Chromium

def _chromium() -> str:
    exe = os.environ.get("TRAJOPT_SAT_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail("Chromium is not installed: CI must run the browser test (.ci/run installs Debian's "
                        "chromium package)")
        pytest.skip("Chromium is not installed (apt-get install chromium)")
    return exe


def _browse(page: Path, *extra: str) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
               "--disable-background-networking", "--disable-component-update", "--disable-sync",
               "--disable-extensions", f"--user-data-dir={profile}", f"--window-size={WINDOW[0]},{WINDOW[1]}",
               "--virtual-time-budget=5000", *extra, page.resolve().as_uri()]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def screenshot(page: Path, png: Path) -> np.ndarray:
    """The page as headless Chromium draws it: an (H, W, 3) uint8 array (also written to ``png``)."""
    r = _browse(page, f"--screenshot={png}")
    assert r.returncode == 0 and png.exists(), r.stderr[-2000:]
    return np.asarray(Image.open(png).convert("RGB"))


def _near(img: np.ndarray, colour, tol: int = 10) -> np.ndarray:
    return (np.abs(img.astype(int) - np.asarray(colour, dtype=int)) <= tol).all(axis=-1)


def _rgb(hex_colour: str) -> tuple[int, int, int]:
    return tuple(int(hex_colour[k:k + 2], 16) for k in (1, 3, 5))


def _blend(colour, alpha: float = TERRAIN_OPACITY):
    return tuple(round(alpha * c + (1 - alpha) * b) for c, b in zip(colour, PAGE_BG))


def test_chromium_runs_the_page_script(park_page):
    page, _, _ = park_page
    r = _browse(page, "--dump-dom")
    assert r.returncode == 0, r.stderr[-2000:]
    assert 'data-drawn="yes"' in r.stdout  # the page's script ran to its end (Leaflet loaded, data drawn)
    assert "leaflet-image-layer" in r.stdout and r.stdout.count("leaflet-interactive") > 10


def test_chromium_draws_routes_and_overlay(park_page, tmp_path):
    page, plan, sc = park_page
    img = screenshot(page, tmp_path / "park.png")
    assert img.shape[:2] == (WINDOW[1], WINDOW[0])
    # the terrain overlay: the park is mostly forest and open ground, drawn at the overlay's opacity
    terrain = _near(img, _blend(_rgb(TERRAIN_COLOURS[int(Terrain.FOREST)])), 4) | \
        _near(img, _blend(_rgb(TERRAIN_COLOURS[int(Terrain.OPEN)])), 4)
    assert terrain.mean() > 0.2, terrain.mean()
    ys, xs = np.nonzero(terrain)
    box = (xs.min(), xs.max(), ys.min(), ys.max())
    for k, name in enumerate(plan.names):
        route = _near(img, _rgb(ROUTE_COLOURS[k]))
        assert route.sum() > 1500, (name, int(route.sum()))  # a 3 px line hundreds of px long
        ry, rx = np.nonzero(route)
        # on the map: inside the overlay's box
        assert box[0] <= np.median(rx) <= box[1] and box[2] <= np.median(ry) <= box[3]
    # the same page without the routes: those colours are gone (what was counted was the routes)
    text = page.read_text()
    d = _data(page)
    bare = tmp_path / "bare.html"
    bare.write_text(text.replace(json.dumps(d, separators=(",", ":")).replace("</", "<\\/"),
                                 json.dumps({**d, "routes": []}, separators=(",", ":")).replace("</", "<\\/")))
    assert bare.read_text() != text
    img2 = screenshot(bare, tmp_path / "bare.png")
    for k in range(len(plan.names)):
        assert _near(img2, _rgb(ROUTE_COLOURS[k])).sum() < 50


def test_chromium_draws_the_mission(mission_page, tmp_path):
    page, _, _ = mission_page
    img = screenshot(page, tmp_path / "mission.png")
    d = _data(page)
    assert _near(img, (255, 255, 0), 8).sum() > 20 * len(d["detections"]) // 2  # yellow detection dots
    assert _near(img, (0, 0, 0), 40).sum() > 200  # black track estimates
    for k in range(2):
        assert _near(img, _rgb(ROUTE_COLOURS[k])).sum() > 300


def test_layers_are_optional(park_page, tmp_path):
    _, plan, sc = park_page
    (f,) = export_plan(plan, sc.world, sc.vehicles, "html", tmp_path / "p.html", crs=CRS, origin=ORIGIN,
                       tolerance=0.0)
    d = _data(f)
    assert d["prior"] is None and d["threats"] == [] and len(d["routes"]) == 2
    with pytest.raises(ValueError, match=r"prior must be an array of the map's shape \(120, 120\), got shape \(3,\)"):
        export_plan(plan, sc.world, sc.vehicles, "html", tmp_path / "q.html", crs=CRS, origin=ORIGIN,
                    layers=replace(MapLayers(), prior=np.ones(3)))
    assert not (tmp_path / "q.html").exists()
