"""Scenario files: a whole scenario -- map, team, sensor, prior, target motion, threats and clock -- in TOML.

The format (every key with its type, unit, default and limits) is in
``docs/reference/scenario-files.md``; :data:`KEYS` is the set of keys each
table accepts, built from the reader's own schema (:data:`SCHEMA`). A file
is read by :meth:`trajopt_sat.scenario.Scenario.from_toml` (and wherever a
scenario is named: :func:`trajopt_sat.scenario.get_scenario` takes a path
ending ``.toml``) and written by :meth:`~trajopt_sat.scenario.Scenario.to_toml`.

The reader is the mission files' (:mod:`trajopt_sat.tomlfile`): a bad value
raises :class:`ScenarioFileError` ``FILE:LINE: field: message``. The tables
``[sensor]``, ``[prior]``, ``[motion]``, ``[[threats]]`` and the map keys of
``[scenario]`` are shared with mission files, whose reader uses the
functions here. Relative paths in a file are relative to the file's folder.

Units are the mission files': times in s, speeds in m/s, altitudes in m
above sea level, angles in degrees (turn rates in degrees/s, headings from
east counter-clockwise), positions and radii in ``scenario.length_unit``.
This module builds the parts; :mod:`trajopt_sat.scenario` assembles them
(it never imports that module, which imports this one).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from . import units
from .sensors import CameraSensor, DiskSensor, default_camera
from .targets import ROAD, TABLE_3_3, Motion, Prior, RasterPrior
from .tomlfile import _NUM, MissionFileError, _finite, _pair, _positive, _Reader, check_tables, load_toml, read_text
from .vehicles import Vehicle, VehicleError, check_turn_margin
from .world import TERRAIN_NAMES, World


class ScenarioFileError(MissionFileError):
    """A bad scenario file: ``FILE:LINE: field: message`` (a :class:`MissionFileError`, so mission checks catch it)."""


#: how a file names a map shipped with the package: ``map = "builtin:ch3"`` or ``"builtin:park"``
BUILTIN_PREFIX = "builtin:"
#: the classes of targets a prior or a motion names: the terrain names and ``road`` (roads and trails)
CLASSES = tuple(TERRAIN_NAMES) + (ROAD,)
MOTION_KINDS = ("stationary", "moving")
SENSOR_KINDS = {"camera": CameraSensor, "disk": DiskSensor}

# table -> key -> (types, required); shared with mission files (trajopt_sat.mission.spec)
MAP_KEYS: dict[str, tuple[Any, bool]] = {"map": (str, False), "landcover": (str, False), "roads": (str, False),
                                         "trails": (str, False), "classes": (dict, False), "crs": (str, False)}
VEHICLE_KEYS = {"name": (str, False), "speed": (_NUM, False), "turn_rate": (_NUM, False), "altitude": (_NUM, False),
                "start": (list, False), "heading": (_NUM, False)}
SENSOR_KEYS = {"kind": (str, False), "half_angle": (_NUM, False), "period": (_NUM, False), "sigma0": (_NUM, False),
               "sigma_slope": (_NUM, False), "pd_by_terrain": (dict, False), "radius": (_NUM, False),
               "pd": (_NUM, False), "sigma": (_NUM, False)}
THREAT_KEYS = {"position": (list, True), "radius": (_NUM, True), "cost": (_NUM, False), "appears_at": (_NUM, False)}
PRIOR_KEYS = {"shares": (dict, False), "raster": (str, False)}
MOTION_KEYS = {"kind": (str, True), "speeds": (dict, False)}

SCHEMA: dict[str, dict[str, tuple[Any, bool]]] = {
    "scenario": {"name": (str, False), **MAP_KEYS, "map": (str, True), "duration": (_NUM, False),
                 "dt": (_NUM, False), "length_unit": (str, False), "turn_margin": (_NUM, False)},
    "vehicles": VEHICLE_KEYS,
    "sensor": SENSOR_KEYS,
    "prior": PRIOR_KEYS,
    "motion": MOTION_KEYS,
    "threats": THREAT_KEYS,
    "tracker": {"accel_var": (_NUM, False), "velocity_prior_std": (_NUM, False)},
}
#: the keys each table of a scenario file accepts
KEYS: dict[str, frozenset] = {t: frozenset(k) for t, k in SCHEMA.items()}
REQUIRED_TABLES = ("scenario", "vehicles")
ARRAY_TABLES = ("vehicles", "threats")


# --------------------------------------------------------------------------- tables shared with mission files

def resolve(path: str, base_dir: Path | None) -> Path:
    """``path`` relative to ``base_dir`` (the file's folder) unless absolute."""
    p = Path(path)
    return p if p.is_absolute() or base_dir is None else base_dir / p


def load_world(map_file: str, geo: dict) -> World:
    """The map ``map_file`` names: ``builtin:NAME`` or a file (:func:`trajopt_sat.world.load_map` with ``geo``)."""
    if map_file.startswith(BUILTIN_PREFIX):
        from .maps import builtin_map

        return builtin_map(map_file[len(BUILTIN_PREFIX):])
    from .world import load_map

    return load_map(map_file, **geo)


def map_table(r: _Reader, sc: dict, base_dir: Path | None, table: str = "scenario") -> tuple[str, dict, World]:
    """The map keys of ``sc``: ``(map, geodata keyword arguments, the World)``; paths resolved, the map loaded."""
    for key in ("landcover", "roads", "trails", "classes", "crs"):
        if key in sc and "map" not in sc:
            raise r.fail(table, key, "belongs to a GeoTIFF map: give map too")
        if key in sc and sc["map"].startswith(BUILTIN_PREFIX):
            raise r.fail(table, key, f"belongs to a GeoTIFF map, not to the built-in map {sc['map']!r}")
    files = {}
    for key in ("map", "landcover", "roads", "trails"):
        if key not in sc or (key == "map" and sc[key].startswith(BUILTIN_PREFIX)):
            continue
        p = resolve(sc[key], base_dir)
        if not p.exists():
            raise r.fail(table, key, f"{key} file {str(p)!r} does not exist")
        files[key] = str(p)
    geo: dict[str, Any] = {k: files[k] for k in ("landcover", "roads", "trails") if k in files}
    if "classes" in sc:
        geo["classes"] = _classes(r, sc["classes"], table)
    if "crs" in sc:
        geo["crs"] = sc["crs"]
    map_file = files.get("map", sc["map"])
    try:
        world = load_world(map_file, {k: dict(v) if k == "classes" else v for k, v in geo.items()})
    except ValueError as exc:
        raise r.fail(table, _map_error_key(exc, files, sc), str(exc)) from None
    return map_file, geo, world


def _classes(r: _Reader, value: dict, table: str) -> tuple[tuple[int, str], ...]:
    out = []
    for k, v in value.items():
        try:
            code = int(k)
        except ValueError:
            raise r.fail(table, "classes", f"key {k!r} is not a raster value (an integer)") from None
        if not isinstance(v, str):
            raise r.fail(table, "classes", f"value for {k!r} must be a terrain name, got {v!r}")
        out.append((code, v))
    return tuple(out)


def _map_error_key(exc: ValueError, files: dict, sc: dict) -> str:
    from .geo import GeoDataError

    if isinstance(exc, GeoDataError):
        return next((k for k in ("landcover", "roads", "trails") if files.get(k) == exc.path), "map")
    return "classes" if "classes" in sc and "terrain" in str(exc) else "map"


def length_unit(r: _Reader, table: str, value: str) -> float:
    """The factor (m per unit) of the length unit ``value`` of ``table.length_unit``."""
    if value not in units.LENGTH_UNITS:
        raise r.fail(table, "length_unit", f"unknown unit {value!r}; one of {', '.join(sorted(units.LENGTH_UNITS))}")
    return units.length_factor(value)


def vehicle_entries(r: _Reader, data: dict, f: float) -> list[dict]:
    """The ``[[vehicles]]`` entries in SI (``speed`` m/s, ``turn_rate`` rad/s, ``heading`` rad, ``start`` m)."""
    out = []
    for i, v in enumerate(data.get("vehicles", [])):
        kw: dict[str, Any] = {}
        if "name" in v:
            kw["name"] = v["name"]
        if "speed" in v:
            kw["speed"] = _positive(r, "vehicles", "speed", v["speed"], i)
        if "altitude" in v:
            kw["altitude"] = _finite(r, "vehicles", "altitude", v["altitude"], i)
        if "turn_rate" in v:
            kw["turn_rate"] = _positive(r, "vehicles", "turn_rate", v["turn_rate"], i) * units.DEG
        if "heading" in v:
            kw["heading"] = _finite(r, "vehicles", "heading", v["heading"], i) * units.DEG
        if "start" in v:
            kw["start"] = _pair(r, "vehicles", "start", v["start"], f, i)
        out.append(kw)
    return out


def threat_entries(r: _Reader, data: dict, f: float, duration: float) -> list[dict]:
    """The ``[[threats]]`` entries as :class:`~trajopt_sat.scenario.Threat` keyword arguments (SI)."""
    out = []
    for i, t in enumerate(data.get("threats", [])):
        at = float(t.get("appears_at", 0.0))
        if not math.isfinite(at) or at < 0 or at >= duration:
            raise r.fail("threats", "appears_at", f"pop-up time {at:g} s is outside the mission [0, {duration:g}) s", i)
        out.append({"position": _pair(r, "threats", "position", t["position"], f, i),
                    "radius": _positive(r, "threats", "radius", t["radius"], i) * f,
                    "cost": _positive(r, "threats", "cost", t.get("cost", 20_000.0), i, allow_zero=True),
                    "appears_at": at})
    return out


def sensor_values(r: _Reader, table: dict, base_kind: str | None) -> None:
    """Check ``[sensor]`` values and that each parameter belongs to the sensor's kind.

    ``base_kind`` is the kind of the sensor the table changes (None: no
    sensor yet, a new one is made: a camera unless ``kind`` says otherwise).
    """
    kind = table.get("kind", base_kind or "camera")
    if "kind" in table and kind not in SENSOR_KINDS:
        raise r.fail("sensor", "kind", f"must be one of {', '.join(SENSOR_KINDS)}, got {kind!r}")
    for k, val in table.items():
        if k == "pd" and not (0 <= float(val) <= 1):
            raise r.fail("sensor", k, f"must lie in [0, 1], got {val!r}")
        if k == "sigma_slope":
            _positive(r, "sensor", k, val, allow_zero=True)
        elif k not in ("kind", "pd", "pd_by_terrain"):
            _positive(r, "sensor", k, val)
        if k == "half_angle" and not float(val) < 90:
            raise r.fail("sensor", k, f"must be below 90 degrees, got {val!r}")
    if kind in SENSOR_KINDS:
        known = set(SENSOR_KINDS[kind].FILE_PARAMETERS) | {"kind"} | ({"pd_by_terrain"} if kind == "camera" else set())
        wrong = sorted(set(table) - known)
        if wrong:
            name = "definite-range (disk)" if kind == "disk" else "camera"
            raise r.fail("sensor", wrong[0], f"not a parameter of the {name} sensor; its keys: {', '.join(sorted(known))}")
    if kind == "disk" and base_kind != "disk" and "radius" not in table:
        raise r.fail("sensor", "radius", "missing required key (a new disk sensor needs its radius)")
    if "pd_by_terrain" in table:
        pd_table(r, table["pd_by_terrain"])


def pd_table(r: _Reader, value: dict) -> dict:
    """``sensor.pd_by_terrain``: terrain name -> ``[P_D, road bonus]``, both in [0, 1] and summing to at most 1."""
    out = {}
    for k, v in value.items():
        ok = isinstance(v, list) and len(v) == 2 and all(isinstance(c, _NUM) and not isinstance(c, bool) for c in v)
        if k not in TERRAIN_NAMES or not ok or not (0 <= v[0] <= 1 and 0 <= v[1] <= 1 and v[0] + v[1] <= 1):
            raise r.fail("sensor", "pd_by_terrain",
                         f"{k} = {v!r}: expected a terrain ({', '.join(TERRAIN_NAMES)}) = [P_D, road bonus] with "
                         f"P_D and P_D + bonus in [0, 1]")
        out[k] = (float(v[0]), float(v[1]))
    return out


def apply_sensor(table: dict, base, f: float, period: float):
    """The sensor of a checked ``[sensor]`` table: ``base`` with its parameters, or a new sensor of ``kind``.

    Without ``kind`` (or with ``base``'s kind) the parameters change
    ``base``; a ``kind`` other than ``base``'s starts from that kind's
    default (the default camera of :func:`~trajopt_sat.sensors.default_camera`,
    a disk of the given radius), taking a look every ``period`` s.
    ``pd_by_terrain`` replaces the camera's whole P_D table. Raises ValueError.
    """
    kind = table.get("kind")
    if base is None or (kind is not None and getattr(base, "kind", None) != kind):
        base = default_camera(period) if kind in (None, "camera") else DiskSensor(radius=float(table["radius"]) * f,
                                                                                  period=period)
    params = {k: v for k, v in table.items() if k not in ("kind", "pd_by_terrain")}
    sensor = base.with_parameters(params, length_factor=f) if params else base
    if "pd_by_terrain" in table:
        sensor = replace(sensor, pd={k: (float(p), float(b)) for k, (p, b) in table["pd_by_terrain"].items()})
    return sensor


def prior_table(r: _Reader, table: dict, base_dir: Path | None = None, world: World | None = None) -> Prior:
    """``[prior]``: ``shares`` of targets per class (terrain name or ``road``, normalised to sum 1), or a ``raster``.

    A raster of weights is a ``.npy`` array of the map's shape (row 0 the
    southernmost) or a GeoTIFF (:func:`trajopt_sat.geo.read_weights`, which
    needs ``world``), relative to ``base_dir``.
    """
    if ("shares" in table) == ("raster" in table):
        raise r.fail("prior", "shares", "give exactly one of shares (per class) and raster (a file of weights)")
    if "raster" in table:
        return _raster_prior(r, resolve(table["raster"], base_dir), world)
    shares = table["shares"]
    for k, v in shares.items():
        if k not in CLASSES:
            raise r.fail("prior", "shares", f"unknown class {k!r}; classes: {', '.join(CLASSES)}")
        if isinstance(v, bool) or not isinstance(v, _NUM) or not (math.isfinite(v) and v >= 0):
            raise r.fail("prior", "shares", f"{k} = {v!r}: a share must be a number >= 0")
    if not sum(shares.values()) > 0:
        raise r.fail("prior", "shares", f"the shares {shares} sum to zero")
    return Prior(dict(shares))


def _raster_prior(r: _Reader, path: Path, world: World | None) -> RasterPrior:
    if not path.exists():
        raise r.fail("prior", "raster", f"raster file {str(path)!r} does not exist")
    try:
        if path.suffix.lower() == ".npy":
            import numpy as np

            weights = np.load(path, allow_pickle=False)
        elif path.suffix.lower() in (".tif", ".tiff"):
            from .geo import read_weights

            weights = read_weights(path, world)
        else:
            raise ValueError(f"raster file {str(path)!r}: expected a .npy array or a GeoTIFF (.tif, .tiff)")
        prior = RasterPrior(weights=weights)
        if world is not None:
            prior.effective_shares(world)
    except ValueError as exc:
        raise r.fail("prior", "raster", str(exc)) from None
    return prior


def motion_table(r: _Reader, table: dict) -> Motion:
    """``[motion]``: ``kind = "stationary"``, or ``"moving"`` with ``speeds`` (m/s) per class (default Table 3.3)."""
    kind = table["kind"]
    if kind not in MOTION_KINDS:
        raise r.fail("motion", "kind", f"must be one of {', '.join(MOTION_KINDS)}, got {kind!r}")
    if kind == "stationary":
        if "speeds" in table:
            raise r.fail("motion", "speeds", "stationary targets have no speeds (use kind = \"moving\")")
        return Motion({})
    speeds = table.get("speeds", dict(TABLE_3_3))
    for k, v in speeds.items():
        if k not in CLASSES:
            raise r.fail("motion", "speeds", f"unknown class {k!r}; classes: {', '.join(CLASSES)}")
        if isinstance(v, bool) or not isinstance(v, _NUM) or not (math.isfinite(v) and v >= 0):
            raise r.fail("motion", "speeds", f"{k} = {v!r}: a speed must be a number of m/s >= 0")
    return Motion(dict(speeds))


# --------------------------------------------------------------------------- reading a scenario file

@dataclass(frozen=True)
class ScenarioParts:
    """A checked scenario file: :meth:`Scenario.build`'s keyword arguments and its threats' (SI units)."""

    source: str
    kwargs: dict
    threats: tuple[dict, ...]
    reader: _Reader = field(repr=False, compare=False)

    def build(self, scenario_cls, threat_cls):
        """The scenario, ``scenario_cls.build(**kwargs, threats=...)``; a refusal names the file's field."""
        threats = []
        for i, t in enumerate(self.threats):
            try:
                threats.append(threat_cls(**t))
            except ValueError as exc:
                raise self.reader.fail("threats", None, str(exc), i) from None
        try:
            return scenario_cls.build(**self.kwargs, threats=threats)
        except ValueError as exc:
            if "prior" in str(exc):
                key = "raster" if isinstance(self.kwargs.get("prior"), RasterPrior) else "shares"
                raise self.reader.fail("prior", key, str(exc)) from None
            raise self.reader.fail("scenario", None, str(exc)) from None


def is_scenario_file(name) -> bool:
    """Whether ``name`` names a scenario file (a path ending ``.toml``) rather than a registered scenario."""
    return isinstance(name, Path) or (isinstance(name, str) and name.lower().endswith(".toml") and "\n" not in name)


def read_scenario(path_or_text, *, base_dir: Path | None = None, samples_per_hour: float | None = None,
                  duration_h: float | None = None) -> ScenarioParts:
    """Read and check a scenario file (a path ending ``.toml``) or TOML text.

    Relative paths inside resolve against the file's folder (for text:
    ``base_dir``, default the working directory). ``samples_per_hour`` and
    ``duration_h`` replace the file's ``dt`` and ``duration`` (the keywords
    every scenario factory takes). Raises :class:`ScenarioFileError`.
    """
    if is_scenario_file(path_or_text):
        source = str(path_or_text)
        text = read_text(path_or_text, ScenarioFileError)
        base_dir = Path(path_or_text).resolve().parent
    else:
        source, text = "<scenario>", str(path_or_text)
        base_dir = None if base_dir is None else Path(base_dir)
    data = load_toml(text, source, ScenarioFileError)
    r = _Reader(source, text, SCHEMA, ScenarioFileError)
    check_tables(data, r, REQUIRED_TABLES, ARRAY_TABLES)
    return _parts(data, r, base_dir, samples_per_hour, duration_h)


def _parts(data: dict, r: _Reader, base_dir, samples_per_hour, duration_h) -> ScenarioParts:
    sc = data["scenario"]
    _, _, world = map_table(r, sc, base_dir)
    lu = sc.get("length_unit", "m")
    f = length_unit(r, "scenario", lu)
    duration, dt = _grid(r, sc, samples_per_hour, duration_h)
    sensor = _sensor(r, data.get("sensor"), f, dt)
    dt = float(sensor.period) if dt is None else dt
    if abs(duration / dt - round(duration / dt)) > 1e-6 or round(duration / dt) < 2:
        raise r.fail("scenario", "dt" if "dt" in sc else "duration",
                     f"duration {duration:g} s must be a whole number (>= 2) of dt = {dt:g} s")
    vehicles = _vehicles(r, vehicle_entries(r, data, f), world, sensor, duration, dt)
    tracker = data.get("tracker", {})
    kwargs = {"world": world, "vehicles": vehicles, "sensor": sensor, "duration": duration, "dt": dt,
              "prior": prior_table(r, data["prior"], base_dir, world) if "prior" in data else None,
              "motion": motion_table(r, data["motion"]) if "motion" in data else None,
              "name": sc.get("name", Path(r.path).stem if r.path != "<scenario>" else world.name),
              "length_unit": lu,
              **({"turn_margin": _turn_margin(r, sc["turn_margin"])} if "turn_margin" in sc else {}),
              **{k: _positive(r, "tracker", k, v, allow_zero=k == "accel_var") for k, v in tracker.items()}}
    return ScenarioParts(r.path, kwargs, tuple(threat_entries(r, data, f, duration)), r)


def _turn_margin(r: _Reader, value) -> float:
    try:
        return check_turn_margin(value)
    except ValueError as exc:
        raise r.fail("scenario", "turn_margin", str(exc)) from None


def _grid(r: _Reader, sc: dict, samples_per_hour, duration_h) -> tuple[float, float | None]:
    duration = _positive(r, "scenario", "duration", sc.get("duration", units.HOUR))
    dt = _positive(r, "scenario", "dt", sc["dt"]) if "dt" in sc else None
    if duration_h is not None:
        duration = float(duration_h) * units.HOUR
    if samples_per_hour is not None:
        dt = units.HOUR / float(samples_per_hour)
    return duration, dt


def _sensor(r: _Reader, table: dict | None, f: float, dt: float | None):
    if table is None:
        return default_camera(10.0 if dt is None else dt)
    sensor_values(r, table, None)
    try:
        return apply_sensor(table, None, f, 10.0 if dt is None else dt)
    except ValueError as exc:
        raise r.fail("sensor", None, str(exc)) from None


#: a vehicle check's quantity -> the vehicle key it names
_QUANTITY_KEY = {"altitude": "altitude", "start": "start", "grid": "speed", "max_turn_rate": "turn_rate",
                 "sensor": "altitude"}


def _vehicles(r: _Reader, entries: list[dict], world: World, sensor, duration: float, dt: float) -> tuple:
    out = []
    for i, kw in enumerate(entries):
        missing = [k for k in ("speed", "turn_rate", "altitude", "start") if k not in kw]
        if missing:
            raise r.fail("vehicles", missing[0], "missing required key", i)
        v = Vehicle(kw.get("name", f"uav{i + 1}"), kw["speed"], kw["turn_rate"], kw["altitude"], kw["start"],
                    kw.get("heading", math.pi / 2))
        try:
            v.check_start(world.bounds)
            v.check_altitude(world.altitude, sensor, cell_size=world.cell_size, reach=v.speed * duration)
            v.check_kinematics(world.bounds, dt)
        except VehicleError as exc:
            raise r.fail("vehicles", _QUANTITY_KEY.get(exc.quantity), str(exc), i) from None
        out.append(v)
    names = [v.name for v in out]
    dup = next((i for i, n in enumerate(names) if names.index(n) != i), None)
    if dup is not None:
        raise r.fail("vehicles", "name", f"vehicle name {names[dup]!r} is already taken", dup)
    return tuple(out)


# --------------------------------------------------------------------------- writing

def _value(v) -> str:
    """A TOML value: strings quoted, floats by ``repr`` (exact), lists and dicts inline."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (int, float)):
        return repr(float(v))
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    return "[" + ", ".join(_value(x) for x in v) + "]"


def _section(header: str, items: dict) -> str:
    return "\n".join([header] + [f"{k} = {_value(v)}" for k, v in items.items()]) + "\n"


def builtin_map_name(world: World) -> str | None:
    """``"builtin:NAME"`` when ``world`` is a map shipped with the package (the same object or the same rasters)."""
    import numpy as np

    from .maps import BUILTIN_MAPS, builtin_map

    if world.name not in BUILTIN_MAPS:
        return None
    b = builtin_map(world.name)
    same = b is world or (b.shape == world.shape and b.cell_size == world.cell_size
                          and np.array_equal(b.terrain, world.terrain) and np.array_equal(b.altitude, world.altitude)
                          and np.array_equal(b.road_mask, world.road_mask) and len(b.roads) == len(world.roads)
                          and all(np.array_equal(x, y) for x, y in zip(b.roads, world.roads)))
    return BUILTIN_PREFIX + world.name if same else None


def sensor_items(sensor, f: float) -> dict:
    """The ``[sensor]`` table of a built-in sensor (file units); ValueError for a sensor no file describes."""
    if isinstance(sensor, CameraSensor):
        return {"kind": "camera", "half_angle": sensor.half_angle / units.DEG, "period": sensor.period,
                "sigma0": sensor.sigma0, "sigma_slope": sensor.sigma_slope,
                "pd_by_terrain": {k: list(v) for k, v in sensor.pd.items()}}
    if isinstance(sensor, DiskSensor):
        return {"kind": "disk", "radius": sensor.radius / f, "pd": sensor.pd_value, "sigma": sensor.sigma_value,
                "period": sensor.period}
    raise ValueError(f"sensor {sensor!r} has no scenario-file form (only CameraSensor and DiskSensor)")


def _prior_items(prior, raster: str | None) -> dict:
    if isinstance(prior, RasterPrior):
        if raster is None:
            raise ValueError("the prior is a raster of weights: save it (numpy.save(path, scenario.prior.weights)) "
                             "and give prior_raster=path")
        return {"raster": str(raster)}
    return {"shares": dict(prior.shares)}


def scenario_to_toml(sc, map: str | dict | None = None, prior_raster: str | None = None) -> str:
    """The scenario file of ``sc`` (:meth:`Scenario.to_toml`): every part written out, nothing left to defaults.

    map : how the file names the map: a path (written as given: relative
        paths are read relative to the file's folder), or a dict of the map
        keys (``{"map": "elevation.tif", "landcover": ..., "classes": {...}}``).
        Default: ``builtin:NAME`` for a map shipped with the package; any
        other map needs it (save it with :meth:`World.save` and name the
        ``.npz``).
    prior_raster : for a :class:`~trajopt_sat.targets.RasterPrior`, the
        ``.npy`` file its weights are saved in (``numpy.save``).

    Raises ValueError.
    """
    ref = {"map": map} if isinstance(map, (str, Path)) else dict(map or {})
    if not ref:
        name = builtin_map_name(sc.world)
        if name is None:
            raise ValueError(f"map {sc.world.name!r} is not a built-in map: give map= (a path to the map file, e.g. "
                             f"one written by World.save)")
        ref = {"map": name}
    f = units.length_factor(sc.length_unit)
    head = {"name": sc.name, **{k: str(v) if isinstance(v, Path) else v for k, v in ref.items()},
            "duration": sc.duration, "dt": sc.dt, "length_unit": sc.length_unit, "turn_margin": sc.turn_margin}
    parts = [_section("[scenario]", head),
             _section("[tracker]", {"accel_var": sc.accel_var, "velocity_prior_std": sc.velocity_prior_std}),
             _section("[sensor]", sensor_items(sc.sensor, f)),
             _section("[prior]", _prior_items(sc.prior, prior_raster)),
             _section("[motion]", {"kind": "moving", "speeds": dict(sc.motion.speeds)} if sc.motion.speeds
                      else {"kind": "stationary"})]
    for v in sc.vehicles:
        parts.append(_section("[[vehicles]]", {"name": v.name, "speed": v.speed, "turn_rate": v.max_turn_rate / units.DEG,
                                               "altitude": v.altitude, "start": [c / f for c in v.start],
                                               "heading": v.heading / units.DEG}))
    for t in sc.threats:
        parts.append(_section("[[threats]]", {"position": [c / f for c in t.position], "radius": t.radius / f,
                                              "cost": t.cost, "appears_at": t.appears_at}))
    return "\n".join(parts)


# --------------------------------------------------------------------------- describing

def describe(sc) -> str:
    """``trajopt-sat scenario show``: map, team, prior shares as sampled, motion, sensor, clock and threats."""
    w, f, lu = sc.world, units.length_factor(sc.length_unit), sc.length_unit
    lines = [f"scenario {sc.name!r}",
             f"map {w.name!r}: {w.shape[1]} x {w.shape[0]} cells of {w.cell_size:g} m = {w.width:g} x {w.height:g} m, "
             f"{'' if lu == 'm' else f'({w.width / f:.4g} x {w.height / f:.4g} {lu}) '}CRS {w.crs or 'none (not placed on Earth)'}, "
             f"terrain {float(w.altitude.min()):.1f} to {float(w.altitude.max()):.1f} m above sea level, "
             f"{len(w.roads)} roads/trails"]
    for v in sc.vehicles:
        lines.append(f"vehicle {v.name}: {v.speed:g} m/s, turn rate <= {v.max_turn_rate / units.DEG:g} deg/s (radius "
                     f"{v.turn_radius:.0f} m), altitude {v.altitude:g} m, start ({v.start[0] / f:.4g}, "
                     f"{v.start[1] / f:.4g}) {lu}, heading {v.heading / units.DEG:g} deg")
    eff = sc.prior.effective_shares(w)
    lines.append("prior (shares as sampled, on this map): " + ", ".join(f"{k} {100 * s:.2f} %" for k, s in eff.items()))
    if isinstance(sc.prior, RasterPrior):
        lines[-1] += " (from a raster of weights per cell)"
    lost = sorted(set(sc.prior.shares) - set(eff))
    if lost:
        lines.append(f"  (classes of the prior absent from the map, their share spread over the others: {', '.join(lost)})")
    lines.append("motion: " + ("stationary" if not sc.motion.speeds else "moving, " + ", ".join(
        f"{k} {s:.4g} m/s" for k, s in sc.motion.speeds.items())))
    lines.append("sensor: " + ", ".join(f"{k} = {_value(v)}" for k, v in _sensor_shown(sc.sensor, f).items()))
    lines.append(f"time grid: {sc.n_steps} samples every {sc.dt:g} s ({units.HOUR / sc.dt:g} samples/h), duration "
                 f"{sc.duration:g} s ({sc.duration / units.HOUR:g} h)")
    lines.append(f"threats: {len(sc.threats)}")
    for t in sc.threats:
        lines.append(f"  at ({t.position[0] / f:.4g}, {t.position[1] / f:.4g}) {lu}, radius {t.radius / f:.4g} {lu}, "
                     f"cost {t.cost:g}, from t = {t.appears_at:g} s")
    return "\n".join(lines)


def _sensor_shown(sensor, f: float) -> dict:
    try:
        return sensor_items(sensor, f)
    except ValueError:
        return {"kind": type(sensor).__name__}


__all__ = ["ScenarioFileError", "ScenarioParts", "KEYS", "SCHEMA", "BUILTIN_PREFIX", "CLASSES", "read_scenario",
           "scenario_to_toml", "describe", "is_scenario_file", "apply_sensor", "sensor_values", "prior_table",
           "motion_table", "map_table", "load_world", "vehicle_entries", "threat_entries"]
