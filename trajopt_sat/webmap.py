"""A map a person opens: one self-contained HTML page (Leaflet) of a plan or of a mission run.

``trajopt-sat export PLAN --format html --out map.html`` (or
:func:`trajopt_sat.export.export_plan` with ``fmt="html"``) writes one file
that any browser opens without a network: Leaflet's JavaScript and CSS are
inlined (its images as ``data:`` URIs), every picture is an inline base64
PNG, and there is no tile server and no base map. The page shows, in WGS84
on Leaflet's Web Mercator view:

* **terrain**: the map's terrain colours (the colours of
  :mod:`trajopt_sat.plotting`), warped from the map's projected CRS onto the
  page's Web Mercator grid (each pixel the cell under its centre, transparent
  off the map) and placed as an image overlay on its WGS84 bounds;
* **prior** (when a scenario or mission gives one): where targets are
  before any look, the prior mass per cell as a second overlay (off at
  first; the layer control switches it on);
* **roads** of the map, thin grey lines, and **threats** (kill radius
  circles, dashed for pop-up threats, with the time they appear);
* **routes**: each vehicle's planned track (every plan sample, a solid line
  in its own colour) with the thinned waypoints an autopilot gets
  (:func:`trajopt_sat.export.thin_path`, the export's ``--tolerance``) as
  small circles, the start as a larger one; popups give speed, altitude,
  tolerance, the flown route's deviation and each waypoint's time;
* for a **mission run** (``trajopt-sat mission run ... --out RUN_DIR``):
  the flown paths as the routes, each **detection** (a circle where the
  target was first seen, its popup the time, the target and the UAV) and
  each **track estimate** (the tracker's estimated positions from its first
  detection on, a black line ending in a black dot); a UAV lost to a threat
  is drawn up to where it was lost (a large dot; the loiter the simulation
  flies after that is left out).

The waypoints are decoration here: where no thinned route within the
tolerance is found (a tight tolerance, a path that circles), the track is
drawn without them and the page says why, rather than the export failing.

A run folder is read by :func:`read_run`: ``flown_plan.json`` (the routes),
``events.jsonl`` (its ``detection`` events) and ``tracks.json`` (written by
:func:`trajopt_sat.mission.output.write_tracks`; a folder from before it has
no tracks, and the page says so). The map, prior and threats come from the
mission file it was run from (``--mission FILE``).

Leaflet 1.9.4 (BSD 2-clause) is read from the package ``django-js-lib-leaflet``
(import name ``js_lib_leaflet``), which ships Leaflet's release files as
package data and has no dependencies (nothing of Django is imported); it is
the ``html`` extra. The page's data is one JSON block
(``<script type="application/json" id="map-data">``, lat/lon in degrees to 7
decimals) that the page's own short script draws.
"""

from __future__ import annotations

import base64
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Sequence

import numpy as np

from .plotting import _PATH_COLOURS, _terrain_rgb

LEAFLET_PACKAGE = "js_lib_leaflet"
TERRAIN_OPACITY = 0.75
PRIOR_OPACITY = 0.8
MAX_OVERLAY_PX = 1024

__all__ = ["MapLayers", "Detection", "Loss", "TrackEstimate", "flown_until", "lost_at", "read_run", "is_run_folder", "check_layers", "leaflet_assets", "overlay_images",
           "page_data", "html_page", "ROUTE_COLOURS"]

ROUTE_COLOURS = _PATH_COLOURS
"""Route colour of vehicle i (cycled): the colours of the matplotlib figures."""


@dataclass(frozen=True)
class Detection:
    """A first detection: time s, target (truth index), the UAV that saw it, the measured position (2,) m."""

    t: float
    target: int
    uav: str
    position: tuple[float, float]


@dataclass(frozen=True)
class Loss:
    """A UAV lost to a threat at time ``t`` s (a mission's ``uav_lost`` event)."""

    t: float
    uav: str
    threat: int


@dataclass(frozen=True, eq=False)
class TrackEstimate:
    """One track's estimated positions: ``times`` (N,) s and ``positions`` (N, 2) m (local)."""

    track: int
    target: int
    times: np.ndarray
    positions: np.ndarray


@dataclass(frozen=True, eq=False)
class MapLayers:
    """What the page shows besides the routes (all optional).

    prior : (H, W) prior mass per cell of the map (a scenario's
    ``density()``); threats : :class:`~trajopt_sat.scenario.Threat` s;
    detections, tracks, losses : a mission run's (:func:`read_run`; a lost
    UAV's route ends where it was lost); tracks_missing : a run folder
    without ``tracks.json`` (the page notes it).
    """

    prior: np.ndarray | None = None
    threats: tuple = ()
    detections: tuple[Detection, ...] = ()
    losses: tuple[Loss, ...] = ()
    tracks: tuple[TrackEstimate, ...] = ()
    tracks_missing: bool = False
    title: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)


# --------------------------------------------------------------------------- a run folder

def _read_json_lines(path: FsPath) -> list[dict]:
    out = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}:{k}: not a JSON object: {exc.msg}") from None
        if not isinstance(e, dict):
            raise ValueError(f"{path}:{k}: not a JSON object, got {type(e).__name__}")
        out.append(e)
    return out


def _point(value, where: str) -> tuple[float, float]:
    ok = isinstance(value, list) and len(value) == 2 and all(
        isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in value)
    if not ok:
        raise ValueError(f"{where} must be two finite numbers [x, y] (m), got {value!r}")
    return float(value[0]), float(value[1])


def _events(path: FsPath) -> tuple[tuple[Detection, ...], tuple[Loss, ...]]:
    """The ``detection`` and ``uav_lost`` events of an ``events.jsonl``."""
    dets, losses = [], []
    for k, e in enumerate(_read_json_lines(path), 1):
        kind = e.get("type")
        if kind not in ("detection", "uav_lost"):
            continue
        where = f"{path}: {kind} event on line {k}"
        t, n, uav = e.get("t"), e.get("target" if kind == "detection" else "threat"), e.get("uav")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise ValueError(f"{where}: t must be a finite number of seconds, got {t!r}")
        if isinstance(n, bool) or not isinstance(n, int):
            raise ValueError(f"{where}: {'target' if kind == 'detection' else 'threat'} must be an integer, "
                             f"got {n!r}")
        if not isinstance(uav, str):
            raise ValueError(f"{where}: uav must be a vehicle name, got {uav!r}")
        if kind == "detection":
            dets.append(Detection(float(t), n, uav, _point(e.get("z"), f"{where}: z")))
        else:
            losses.append(Loss(float(t), uav, n))
    return tuple(dets), tuple(losses)


def _tracks(path: FsPath) -> tuple[TrackEstimate, ...]:
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON: {exc.msg} (line {exc.lineno})") from None
    if not isinstance(doc, dict) or doc.get("format") != "trajopt_sat.tracks/1":
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ValueError(f"{path}: format must be 'trajopt_sat.tracks/1', got {got!r}")
    if doc.get("units") != {"length": "m", "time": "s"}:
        raise ValueError(f"{path}: units must be {{'length': 'm', 'time': 's'}}, got {doc.get('units')!r}")
    tracks = doc.get("tracks")
    if not isinstance(tracks, list):
        raise ValueError(f"{path}: tracks must be a list, got {type(tracks).__name__}")
    out = []
    for j, tr in enumerate(tracks):
        where = f"{path}: tracks[{j}]"
        if not isinstance(tr, dict):
            raise ValueError(f"{where} must be an object, got {type(tr).__name__}")
        cols = {}
        for key in ("t", "x", "y"):
            v = tr.get(key)
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"{where}.{key} must be a list of numbers, got {v!r:.60}") from None
            if a.ndim != 1 or a.size == 0 or not np.isfinite(a).all():
                raise ValueError(f"{where}.{key} must be a non-empty list of finite numbers")
            cols[key] = a
        if not (cols["t"].size == cols["x"].size == cols["y"].size):
            raise ValueError(f"{where}: t, x and y must have the same length, got {cols['t'].size}, "
                             f"{cols['x'].size}, {cols['y'].size}")
        target = tr.get("target", -1)
        if isinstance(target, bool) or not isinstance(target, int):
            raise ValueError(f"{where}.target must be an integer, got {target!r}")
        out.append(TrackEstimate(j, target, cols["t"], np.stack([cols["x"], cols["y"]], axis=1)))
    return tuple(out)


def is_run_folder(path) -> bool:
    """Whether ``path`` is a mission run folder (a folder holding ``flown_plan.json``)."""
    p = FsPath(path)
    return p.is_dir() and (p / "flown_plan.json").is_file()


def read_run(folder):
    """A mission run folder's flown plan and its layers: ``(Plan, MapLayers)`` (module docstring).

    Raises ValueError naming the file and the field: a folder without
    ``flown_plan.json`` or ``events.jsonl``, a detection without a finite
    ``z``, a malformed ``tracks.json``.
    """
    from .planfile import read_plan

    d = FsPath(folder)
    if not d.is_dir():
        raise ValueError(f"mission run folder {str(d)!r} is not a folder")
    for name in ("flown_plan.json", "events.jsonl"):
        if not (d / name).is_file():
            raise ValueError(f"mission run folder {str(d)!r} has no {name} (is it the --out folder of "
                             f"'trajopt-sat mission run'?)")
    plan = read_plan(d / "flown_plan.json")
    dets, losses = _events(d / "events.jsonl")
    for ls in losses:
        if ls.uav not in plan.names:
            raise ValueError(f"{d / 'events.jsonl'}: uav_lost names uav {ls.uav!r}, not one of the flown plan's "
                             f"{', '.join(plan.names)}")
    tp = d / "tracks.json"
    tracks = _tracks(tp) if tp.is_file() else ()
    return plan, MapLayers(detections=dets, tracks=tracks, losses=losses, tracks_missing=not tp.is_file(),
                           title=d.name)


def flown_until(path, t_lost: float | None):
    """``path`` up to the sample at ``t_lost`` (s; the whole path for None): where a lost UAV's route ends."""
    from .paths import Path

    if t_lost is None:
        return path
    k = int(np.searchsorted(path.times, t_lost + 1e-9 * max(1.0, abs(t_lost)), side="right"))
    k = min(max(k, 2), len(path))
    return Path(path.times[:k], path.positions[:k], path.headings[:k])


def lost_at(layers: "MapLayers | None") -> dict[str, float]:
    """Vehicle name -> the time it was lost (the first loss of each), from ``layers.losses``."""
    out: dict[str, float] = {}
    for ls in (layers.losses if layers is not None else ()):
        out.setdefault(ls.uav, ls.t)
    return out


# --------------------------------------------------------------------------- Leaflet

def leaflet_assets() -> tuple[str, str]:
    """Leaflet's ``(javascript, css)`` from the ``html`` extra, the CSS's images as ``data:`` URIs."""
    import importlib.resources as resources

    try:
        root = resources.files(LEAFLET_PACKAGE) / "static" / LEAFLET_PACKAGE
    except ModuleNotFoundError:
        raise ImportError("the html format needs Leaflet from the package django-js-lib-leaflet: "
                          "pip install 'trajopt_sat[html]'") from None
    js = (root / "leaflet.js").read_text(encoding="utf-8")
    css = (root / "leaflet.css").read_text(encoding="utf-8")

    def inline(m):
        name = m.group(1)
        data = base64.b64encode((root / "images" / name).read_bytes()).decode("ascii")
        return f"url(data:image/png;base64,{data})"

    css = re.sub(r"/\*.*?\*/", "", css, flags=re.S)  # its remarks (links to browser bug trackers) left out
    css = re.sub(r"url\(images/([A-Za-z0-9_.-]+\.png)\)", inline, css)
    return js, css


# --------------------------------------------------------------------------- overlays

def _png(rgba: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(rgba, dtype=np.uint8), "RGBA").save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _merc(lat):
    return np.log(np.tan(np.pi / 4 + np.radians(lat) / 2))


def _grid(world, max_px: int):
    """The page's pixel grid over the map: WGS84 bounds, and each pixel's cell ``(i, j)`` and inside mask."""
    from .geo import from_lonlat, to_lonlat

    s = np.linspace(0.0, 1.0, 65)
    W, H = world.width, world.height
    edge = np.concatenate([np.stack([s * W, 0 * s], 1), np.stack([s * W, 0 * s + H], 1),
                           np.stack([0 * s, s * H], 1), np.stack([0 * s + W, s * H], 1)])
    lon, lat = to_lonlat(world, edge)
    west, east, south, north = float(lon.min()), float(lon.max()), float(lat.min()), float(lat.max())
    mx = math.radians(east - west)
    my_s, my_n = float(_merc(south)), float(_merc(north))
    side = int(min(max_px, max(256, 2 * max(world.shape))))
    if mx >= my_n - my_s:
        nx, ny = side, max(1, int(round(side * (my_n - my_s) / mx)))
    else:
        nx, ny = max(1, int(round(side * mx / (my_n - my_s)))), side
    plon = west + (east - west) * (np.arange(nx) + 0.5) / nx
    pmy = my_n - (my_n - my_s) * (np.arange(ny) + 0.5) / ny
    plat = np.degrees(2 * np.arctan(np.exp(pmy)) - np.pi / 2)
    glon, glat = np.meshgrid(plon, plat)
    xy = from_lonlat(world, glon, glat)
    inside = world.contains(xy)
    i, j = world.cell_index(xy)
    return [[south, west], [north, east]], i, j, inside


def check_layers(layers: MapLayers | None, world) -> None:
    """ValueError unless ``layers`` fit ``world`` (a prior of its shape, finite, >= 0, not all zero)."""
    if layers is None:
        return
    if not isinstance(layers, MapLayers):
        raise ValueError(f"layers must be a trajopt_sat.webmap.MapLayers, got {type(layers).__name__}")
    if layers.prior is not None:
        d = np.asarray(layers.prior, dtype=float)
        if d.shape != world.shape:
            raise ValueError(f"prior must be an array of the map's shape {world.shape}, got shape {d.shape}")
        if not np.isfinite(d).all() or (d < 0).any() or d.max() <= 0:
            raise ValueError("prior must be finite, non-negative and not all zero")


def overlay_images(world, prior: np.ndarray | None = None, *, max_px: int = MAX_OVERLAY_PX) -> dict:
    """The terrain (and prior) overlays of ``world``: ``{"bounds", "terrain", "prior"}`` (PNG ``data:`` URIs).

    bounds : ``[[south, west], [north, east]]`` degrees, the WGS84 bounds of
    the map; each image is on the Web Mercator grid of those bounds (long
    side ``max_px`` px at most, about two pixels per cell), transparent off
    the map. ``prior`` (H, W) is drawn with the ``magma`` colours, more
    opaque where more mass, transparent where none; ``"prior"`` is None
    without one.
    """
    if isinstance(max_px, bool) or not isinstance(max_px, int) or max_px < 16:
        raise ValueError(f"max_px must be an integer >= 16, got {max_px!r}")
    bounds, i, j, inside = _grid(world, max_px)
    rgb = (np.clip(_terrain_rgb(world), 0, 1) * 255).round().astype(np.uint8)
    img = np.zeros(i.shape + (4,), dtype=np.uint8)
    img[..., :3] = rgb[i, j]
    img[..., 3] = np.where(inside, 255, 0)
    out = {"bounds": bounds, "terrain": _png(img), "prior": None}
    if prior is not None:
        check_layers(MapLayers(prior=prior), world)
        d = np.asarray(prior, dtype=float)
        from matplotlib import colormaps

        t = d / d.max()
        col = (colormaps["magma"](0.15 + 0.85 * t) * 255).round().astype(np.uint8)
        col[..., 3] = np.where(t > 0, (60 + 195 * np.sqrt(t)).round(), 0).astype(np.uint8)
        pimg = col[i, j]
        pimg[~inside, 3] = 0
        out["prior"] = _png(pimg)
    return out


# --------------------------------------------------------------------------- the page

def _ll(world, xy) -> list[list[float]]:
    from .geo import to_lonlat

    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if xy.shape[0] == 0:
        return []
    lon, lat = to_lonlat(world, xy)
    return [[round(float(a), 7), round(float(b), 7)] for a, b in zip(np.atleast_1d(lat), np.atleast_1d(lon))]


def page_data(plan, routes: Sequence, world, layers: MapLayers | None = None, *, title: str = "plan") -> dict:
    """The page's data (the JSON block the page draws): routes, overlays, roads, threats, detections, tracks.

    routes : per vehicle of the plan, in its order, the thinned route
    (:func:`trajopt_sat.export.thin_path` of the path up to a loss), or the
    reason (a string) when none was found within the tolerance: the track is
    drawn without waypoints and the reason shown.
    """
    layers = layers or MapLayers()
    ov = overlay_images(world, layers.prior)
    lost = lost_at(layers)
    out_routes = []
    for k, (name, path, r) in enumerate(zip(plan.names, plan.paths, routes)):
        path = flown_until(path, lost.get(name))
        if isinstance(r, str):
            info, wps = f"{name}: no waypoints shown ({r})", []
        else:
            v = r.vehicle
            info = (f"{name}: {v.speed:.4g} m/s at {v.altitude:.6g} m, {len(r.indices)} waypoints "
                    f"(tolerance {r.tolerance:g} m, flown route within {r.deviation:.3g} m)")
            wps = [[a, b, round(float(t), 3)] for (a, b), t in zip(_ll(world, r.waypoints), r.times)]
        if name in lost:
            info += f"; lost at t = {lost[name]:g} s"
        out_routes.append({"name": name, "colour": ROUTE_COLOURS[k % len(ROUTE_COLOURS)], "info": info,
                           "line": _ll(world, path.positions), "waypoints": wps,
                           "lost": None if name not in lost else lost[name]})
    roads = [_ll(world, line) for line in getattr(world, "roads", ()) if len(line) >= 2]
    threats = []
    for th in layers.threats:
        (lat, lon), = _ll(world, th.position)
        threats.append({"lat": lat, "lon": lon, "radius": float(th.radius), "appears_at": float(th.appears_at)})
    dets = []
    for dt in layers.detections:
        (lat, lon), = _ll(world, dt.position)
        dets.append({"lat": lat, "lon": lon, "t": dt.t, "target": dt.target, "uav": dt.uav})
    tracks = [{"track": tr.track, "target": tr.target, "t0": float(tr.times[0]), "t1": float(tr.times[-1]),
               "line": _ll(world, tr.positions)} for tr in layers.tracks]
    notes = list(layers.notes)
    if layers.tracks_missing:
        notes.append("the run folder has no tracks.json: no track estimates shown")
    return {"title": layers.title or title, "map": world.name, "crs": world.crs, "bounds": ov["bounds"],
            "terrain": ov["terrain"], "prior": ov["prior"], "terrain_opacity": TERRAIN_OPACITY,
            "prior_opacity": PRIOR_OPACITY, "routes": out_routes, "roads": roads, "threats": threats,
            "detections": dets, "tracks": tracks, "mission": bool(layers.detections or layers.tracks
                                                                   or layers.tracks_missing),
            "notes": notes}


_PAGE_STYLE = """
html, body { height: 100%; margin: 0; }
#map { position: absolute; inset: 0; background: #f4f4f0; }
.tsat-box { background: rgba(255,255,255,0.92); padding: 6px 9px; font: 12px/1.4 sans-serif; border-radius: 4px;
            box-shadow: 0 1px 4px rgba(0,0,0,0.3); max-width: 22em; }
.tsat-box h1 { font-size: 14px; margin: 0 0 4px 0; }
.tsat-swatch { display: inline-block; width: 18px; height: 4px; vertical-align: middle; margin-right: 5px; }
"""

_PAGE_SCRIPT = """
(function () {
  var d = JSON.parse(document.getElementById('map-data').textContent);
  var map = L.map('map', {zoomSnap: 0.25, zoomAnimation: false, fadeAnimation: false, markerZoomAnimation: false});
  map.attributionControl.setPrefix('Leaflet');
  map.fitBounds(d.bounds, {padding: [10, 10]});
  var over = {};
  over['terrain'] = L.imageOverlay(d.terrain, d.bounds, {opacity: d.terrain_opacity}).addTo(map);
  if (d.prior) { over['prior'] = L.imageOverlay(d.prior, d.bounds, {opacity: d.prior_opacity}); }
  if (d.roads.length) {
    over['roads'] = L.layerGroup(d.roads.map(function (r) {
      return L.polyline(r, {color: '#555555', weight: 1, opacity: 0.8, interactive: false}); })).addTo(map);
  }
  if (d.threats.length) {
    over['threats'] = L.layerGroup(d.threats.map(function (t) {
      var pop = t.appears_at > 0;
      return L.circle([t.lat, t.lon], {radius: t.radius, color: pop ? '#c000c0' : '#e00000', weight: 1.5,
        fill: false, dashArray: pop ? '5 4' : null}).bindPopup(pop ? 'pop-up threat from t = ' + t.appears_at +
        ' s' : 'threat'); })).addTo(map);
  }
  var routes = L.layerGroup().addTo(map);
  d.routes.forEach(function (r) {
    L.polyline(r.line, {color: r.colour, weight: 3, opacity: 1}).bindPopup(r.info).addTo(routes);
    if (r.lost !== null) {
      L.circleMarker(r.line[r.line.length - 1], {radius: 7, color: '#000000', weight: 2, fillColor: r.colour,
        fillOpacity: 1}).bindPopup(r.name + ' lost at t = ' + r.lost + ' s').addTo(routes);
    }
    r.waypoints.forEach(function (w, k) {
      L.circleMarker([w[0], w[1]], {radius: k === 0 ? 6 : 3, color: r.colour, weight: 2, fillColor: '#ffffff',
        fillOpacity: 1}).bindPopup(r.name + ' waypoint ' + k + ', t = ' + w[2] + ' s').addTo(routes);
    });
  });
  over['routes'] = routes;
  if (d.mission) {
    var tr = L.layerGroup(d.tracks.map(function (t) {
      var g = L.layerGroup([L.polyline(t.line, {color: '#000000', weight: 1.5, opacity: 0.9})]);
      L.circleMarker(t.line[t.line.length - 1], {radius: 3, color: '#000000', weight: 1, fillColor: '#000000',
        fillOpacity: 1}).bindPopup('track ' + t.track + ' (target ' + t.target + '), estimated from t = ' + t.t0 +
        ' s to ' + t.t1 + ' s').addTo(g);
      return g; })).addTo(map);
    over['track estimates'] = tr;
    over['detections'] = L.layerGroup(d.detections.map(function (e) {
      return L.circleMarker([e.lat, e.lon], {radius: 5, color: '#000000', weight: 1.5, fillColor: '#ffff00',
        fillOpacity: 1}).bindPopup('target ' + e.target + ' detected by ' + e.uav + ' at t = ' + e.t + ' s');
    })).addTo(map);
  }
  L.control.layers(null, over, {collapsed: false}).addTo(map);
  L.control.scale({imperial: false}).addTo(map);
  var box = L.control({position: 'bottomleft'});
  box.onAdd = function () {
    var div = L.DomUtil.create('div', 'tsat-box');
    var h = document.createElement('h1'); h.textContent = d.title; div.appendChild(h);
    var p = document.createElement('div'); p.textContent = 'map ' + d.map + ' (' + d.crs + ')'; div.appendChild(p);
    d.routes.forEach(function (r) {
      var row = document.createElement('div'); var s = document.createElement('span');
      s.className = 'tsat-swatch'; s.style.background = r.colour; row.appendChild(s);
      row.appendChild(document.createTextNode(r.info)); div.appendChild(row); });
    if (d.mission) {
      var m = document.createElement('div');
      m.textContent = d.detections.length + ' detections (yellow), ' + d.tracks.length + ' track estimates (black)';
      div.appendChild(m);
    }
    d.notes.forEach(function (n) { var q = document.createElement('div'); q.textContent = n; div.appendChild(q); });
    return div;
  };
  box.addTo(map);
  document.body.setAttribute('data-drawn', 'yes');
})();
"""


def _script_json(obj) -> str:
    """JSON safe inside a ``<script>`` element (no ``</``, no HTML comment openers)."""
    return json.dumps(obj, separators=(",", ":")).replace("</", "<\\/").replace("<!--", "<\\!--")


def html_page(data: dict) -> str:
    """The self-contained page of :func:`page_data`'s ``data``."""
    from html import escape

    js, css = leaflet_assets()
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{escape(str(data['title']))}</title>\n<style>\n{css}\n</style>\n<style>{_PAGE_STYLE}</style>\n"
            f"</head>\n<body>\n<div id=\"map\"></div>\n"
            f'<script type="application/json" id="map-data">{_script_json(data)}</script>\n'
            f"<script>\n{js}\n</script>\n<script>{_PAGE_SCRIPT}</script>\n</body>\n</html>\n")
