"""Mission files: TOML reading and validation into a :class:`MissionSpec`.

The file format is documented in :mod:`trajopt_sat.mission`. This module
turns a file into an immutable :class:`MissionSpec` (all SI) or raises
:class:`MissionFileError` naming the file, the line and the field.

Line numbers are found by scanning the text (:mod:`trajopt_sat.tomlfile`).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Mapping
from typing import Any

from .. import units
from ..sensors import CameraSensor, DiskSensor
from ..tomlfile import (_NUM, MissionFileError, _finite, _Lines, _pair, _positive, _Reader,  # noqa: F401
                        _toml_error_line, _type_name, check_tables, load_toml, read_text)
from ..scenario_file import (MAP_KEYS, MOTION_KEYS, PRIOR_KEYS, SENSOR_KEYS, THREAT_KEYS, VEHICLE_KEYS, length_unit,
                             load_world, map_table, motion_table, prior_table, read_scenario, sensor_values,
                             threat_entries, vehicle_entries)
from ..targets import Motion, Prior
from ..tracking import ETA_DEFAULT
from .policies import POLICIES

# --------------------------------------------------------------------------- the spec

EVENT_TYPES = ("detection", "threat_appears", "uav_lost")

#: the most samples a mission grid may have: a sample costs a few milliseconds of simulation
#: (looks, tracks, belief) before any planning, so 10^6 samples are already an hour or more
MAX_MISSION_SAMPLES = 1_000_000


@dataclass(frozen=True)
class VehicleSpec:
    """Overrides of one vehicle (None = keep the scenario's). SI units."""

    index: int
    name: str | None = None
    speed: float | None = None  # m/s
    turn_rate: float | None = None  # rad/s
    altitude: float | None = None  # m
    start: tuple[float, float] | None = None  # m
    heading: float | None = None  # rad


@dataclass(frozen=True)
class ThreatSpec:
    position: tuple[float, float]  # m
    radius: float  # m
    cost: float
    appears_at: float  # s


@dataclass(frozen=True)
class MissionTable:
    """``[mission]``: name, the mission grid (``duration``, ``dt``, s), seed, the file's length unit, planning latency.

    ``latency``: ``"none"``, ``"budget"``, ``"measured"`` or seconds
    (:mod:`trajopt_sat.mission.latency`); ``latency_scale`` multiplies
    measured wall time; ``max_planning``: seconds one replan may be expected
    to take (``mission check`` refuses a file whose estimate exceeds it
    without a ``[planner] budget``).
    """

    name: str
    duration: float  # s
    dt: float  # s
    seed: int
    length_unit: str
    latency: str | float = "none"
    latency_scale: float = 1.0
    max_planning: float = 600.0  # s


@dataclass(frozen=True)
class ScenarioTable:
    """``[scenario]``: a named scenario or a scenario file, an optional map file replacing its map, whether its threats stay.

    ``name`` is what :func:`trajopt_sat.scenario.get_scenario` is given: a
    registered scenario, or (``file = ...`` in the mission file) the
    scenario file's resolved path, which ``file`` also holds. The map is an
    ``.npz`` map, ``builtin:NAME``, or a GeoTIFF elevation with, optionally, a
    land-cover raster, its ``classes`` (raster value -> terrain name), GeoJSON
    roads and trails and a projected ``crs`` (:func:`trajopt_sat.world.load_map`).
    """

    name: str
    map_file: str | None = None
    keep_threats: bool = True
    landcover: str | None = None
    roads: str | None = None
    trails: str | None = None
    classes: tuple[tuple[int, str], ...] | None = None
    crs: str | None = None
    file: str | None = None

    def load_map(self):
        """The map this table names (a :class:`~trajopt_sat.world.World`), or None."""
        if self.map_file is None:
            return None
        geo = {"landcover": self.landcover, "roads": self.roads, "trails": self.trails,
               "classes": None if self.classes is None else dict(self.classes), "crs": self.crs}
        return load_world(self.map_file, {k: v for k, v in geo.items() if v is not None})


@dataclass(frozen=True)
class ObjectiveTable:
    """``[objective]``: G's importance (``constant`` or ``decaying``), η and the time factor λ."""

    importance: str = "constant"
    eta: float = ETA_DEFAULT
    time_factor: float = 1.0


@dataclass(frozen=True)
class PlannerTable:
    """``[planner]``: the planner's name and options and how each window is planned."""

    name: str
    options: dict = field(default_factory=dict)
    samples_per_hour: float = 360.0  # of the planning grid
    targets: int = 300
    guide_sets: int = 1
    score_sets: int = 2
    track_weight: float = 1.0
    budget: float | None = None  # s of wall time per replan


@dataclass(frozen=True)
class HorizonTable:
    """``[horizon]``: the policy and its parameters (``rho`` poisson, ``tau`` fixed, ``steps`` greedy)."""

    policy: str
    rho: float = 1.1462
    tau: float | None = None  # s
    steps: int = 2
    min_steps: int = 3
    extra_rate: float = 0.0  # 1/s


@dataclass(frozen=True)
class EventsTable:
    """``[events]``: the event types that end a window early."""

    replan_on: tuple[str, ...] = EVENT_TYPES


@dataclass(frozen=True)
class TargetsTable:
    """``[targets]``: exactly one of ``count`` (a fixed number) and ``mean`` (a Poisson mean)."""

    count: int | None = None
    mean: float | None = None


#: the nested tables of a spec, by TOML table name
TABLES = {"mission": MissionTable, "scenario": ScenarioTable, "objective": ObjectiveTable, "planner": PlannerTable,
          "horizon": HorizonTable, "events": EventsTable, "targets": TargetsTable}


@dataclass(frozen=True)
class MissionSpec:
    """A validated mission file (immutable, SI units), one attribute per TOML table.

    See :mod:`trajopt_sat.mission` for the file format. ``vehicles``,
    ``threats`` are tuples of :class:`VehicleSpec` / :class:`ThreatSpec`;
    ``sensor`` the ``[sensor]`` overrides as given (converted by
    :func:`trajopt_sat.mission.setup.mission_scenario`).
    """

    path: str
    mission: MissionTable
    scenario: ScenarioTable
    vehicles: tuple[VehicleSpec, ...]
    sensor: dict  # the file's [sensor] parameters, or (from Python) a Sensor object replacing the scenario's
    threats: tuple[ThreatSpec, ...]
    objective: ObjectiveTable
    planner: PlannerTable
    horizon: HorizonTable
    events: EventsTable
    targets: TargetsTable
    prior: Prior | None = None  # the file's [prior], replacing the scenario's
    motion: Motion | None = None  # the file's [motion], replacing the scenario's
    sources: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def name(self) -> str:
        return self.mission.name

    @property
    def seed(self) -> int:
        return self.mission.seed

    def with_seed(self, seed: int) -> "MissionSpec":
        return self.replace(mission={"seed": int(seed)})

    def replace(self, **changes) -> "MissionSpec":
        """A copy with some tables changed: ``spec.replace(horizon={"policy": "fixed", "tau": 600.0})``.

        Each keyword is a table name with a dict of its fields to change
        (or a whole table object); ``vehicles`` and ``threats`` take tuples.
        An unknown table or field raises ValueError naming it.
        """
        from dataclasses import fields as _fields
        from dataclasses import replace as _replace

        new = {}
        for key, value in changes.items():
            if key in ("vehicles", "threats"):
                new[key] = tuple(value)
                continue
            if key in ("prior", "motion"):  # a Prior / Motion, a dict of shares / speeds, or None
                new[key] = value if value is None or isinstance(value, (Prior, Motion)) else (
                    Prior(dict(value)) if key == "prior" else Motion(dict(value)))
                continue
            if key == "sensor":  # the [sensor] parameters, or a Sensor object replacing the scenario's
                new[key] = dict(value) if isinstance(value, Mapping) else value
                continue
            if key not in TABLES:
                raise ValueError(f"unknown mission table {key!r}; tables: "
                                 f"{sorted(TABLES) + ['motion', 'prior', 'sensor', 'threats', 'vehicles']}")
            if isinstance(value, TABLES[key]):
                new[key] = value
                continue
            known = {f.name for f in _fields(TABLES[key])}
            bad = sorted(set(value) - known)
            if bad:
                raise ValueError(f"unknown field(s) {bad} of table [{key}]; fields: {sorted(known)}")
            current = getattr(self, key)
            for name, val in value.items():
                _check_replacement(key, name, getattr(current, name), val)
            new[key] = _replace(current, **value)
        return _replace(self, **new)


#: fields that may be None (absent from the file)
_OPTIONAL = {("scenario", "map_file"), ("horizon", "tau"), ("targets", "count"), ("targets", "mean"),
             ("planner", "budget")}


def _check_replacement(table: str, name: str, old, value) -> None:
    """A replaced field keeps its kind: a number stays a finite number, a string a string, a flag a flag."""
    where = f"{table}.{name}"
    if (table, name) == ("mission", "latency"):  # a mode's name or seconds
        from .latency import Latency

        try:
            Latency.parse(value, budget=math.inf)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
        return
    if value is None:
        if (table, name) not in _OPTIONAL:
            raise ValueError(f"{where} cannot be None")
        return
    if old is None:
        return
    if isinstance(old, bool):
        ok = isinstance(value, bool)
    elif isinstance(old, (int, float)):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if isinstance(old, int) and not isinstance(old, bool) and isinstance(value, float):
            ok = False
    elif isinstance(old, str):
        ok = isinstance(value, str)
    elif isinstance(old, tuple):
        ok = isinstance(value, (tuple, list))
    elif isinstance(old, dict):
        ok = isinstance(value, Mapping)
    else:
        ok = True
    if not ok:
        raise ValueError(f"{where} must be {_type_name(type(old))} like {old!r}, got {type(value).__name__} {value!r}")


# --------------------------------------------------------------------------- the schema

# table -> key -> (types, required)
_SCHEMA: dict[str, dict[str, tuple[Any, bool]]] = {
    "mission": {"name": (str, False), "duration": (_NUM, True), "dt": (_NUM, False), "seed": (int, False),
                "length_unit": (str, False), "latency": ((str, int, float), False), "latency_scale": (_NUM, False),
                "max_planning": (_NUM, False)},
    "scenario": {"name": (str, False), "file": (str, False), **MAP_KEYS, "keep_threats": (bool, False)},
    "vehicles": VEHICLE_KEYS,
    "sensor": SENSOR_KEYS,
    "prior": PRIOR_KEYS,
    "motion": MOTION_KEYS,
    "threats": THREAT_KEYS,
    "objective": {"importance": (str, False), "eta": (_NUM, False), "time_factor": (_NUM, False)},
    "planner": {"name": (str, True), "options": (dict, False), "samples_per_hour": (_NUM, False),
                "targets": (int, False), "guide_sets": (int, False), "score_sets": (int, False),
                "track_weight": (_NUM, False), "budget": (_NUM, False)},
    "horizon": {"policy": (str, True), "rho": (_NUM, False), "tau": (_NUM, False), "steps": (int, False),
                "min_steps": (int, False), "extra_rate": (_NUM, False)},
    "events": {"replan_on": (list, False)},
    "targets": {"count": (int, False), "mean": (_NUM, False)},
}
_REQUIRED_TABLES = ("mission", "scenario", "planner", "horizon", "targets")
_ARRAY_TABLES = ("vehicles", "threats")
#: the keys each table of a mission file accepts
KEYS: dict[str, frozenset] = {t: frozenset(k) for t, k in _SCHEMA.items()}


def read_mission(path: str | Path) -> MissionSpec:
    """Read and validate a mission file; raises :class:`MissionFileError`."""
    text = read_text(path)
    return parse_mission(text, str(path), base_dir=Path(path).resolve().parent)


def parse_mission(text: str, source: str = "<mission>", *, base_dir: Path | None = None) -> MissionSpec:
    """Validate mission TOML ``text`` (``source`` names it in errors; map files are relative to ``base_dir``)."""
    data = load_toml(text, source)
    r = _Reader(source, text, _SCHEMA)
    check_tables(data, r, _REQUIRED_TABLES, _ARRAY_TABLES)
    return _build(data, r, source, base_dir)


def _latency(r: _Reader, m: dict, budget: float | None) -> dict:
    """``[mission]`` latency, latency_scale and max_planning, checked against the planner's budget."""
    from .latency import Latency

    scale = _positive(r, "mission", "latency_scale", m.get("latency_scale", 1.0))
    value = m.get("latency", "none")
    try:
        lat = Latency.parse(value, scale=scale, budget=budget)
    except ValueError as exc:
        raise r.fail("mission", "latency", str(exc)) from None
    value = lat.seconds if lat.mode == "fixed" else lat.mode
    cap = _positive(r, "mission", "max_planning", m.get("max_planning", 600.0))
    return {"latency": value, "latency_scale": scale, "max_planning": cap}


def _scenario_table(r: _Reader, sc: dict, base_dir: Path | None) -> tuple[ScenarioTable, str, str]:
    """``[scenario]``: the table, the kind of the scenario's sensor and its default length unit.

    With ``file``, the scenario file is read here (its errors name its own
    file and line) and nothing else but ``keep_threats`` may be given.
    """
    keep = bool(sc.get("keep_threats", True))
    if "file" in sc:
        other = sorted(set(sc) - {"file", "keep_threats"})
        if other:
            raise r.fail("scenario", other[0], "the scenario file names the scenario and its map: give file or "
                                               "name (and map keys), not both")
        from ..scenario_file import resolve

        path = resolve(sc["file"], base_dir)
        if not path.exists():
            raise r.fail("scenario", "file", f"scenario file {str(path)!r} does not exist")
        parts = read_scenario(path)
        return (ScenarioTable(name=str(path), file=str(path), keep_threats=keep), parts.kwargs["sensor"].kind,
                parts.kwargs["length_unit"])
    from ..scenario import available_scenarios

    if "name" not in sc:
        raise r.fail("scenario", "name", "missing required key (or give file, a scenario file)")
    names = available_scenarios()
    if sc["name"] not in names:
        raise r.fail("scenario", "name", f"unknown scenario {sc['name']!r}; available: {', '.join(names)}")
    map_file, geo = (map_table(r, sc, base_dir)[:2]) if "map" in sc or set(sc) & set(MAP_KEYS) else (None, {})
    table = ScenarioTable(name=sc["name"], map_file=map_file, keep_threats=keep, **geo)
    return table, "disk" if sc["name"] == "park" else "camera", {"park": "mi"}.get(sc["name"], "nmi")


def _prior(r: _Reader, data: dict, table: ScenarioTable, base_dir: Path | None) -> Prior | None:
    """The file's ``[prior]`` (None without one); a raster is read onto the mission's map."""
    if "prior" not in data:
        return None
    world = None
    if "raster" in data["prior"]:
        from ..scenario import get_scenario

        world = table.load_map() if table.map_file else get_scenario(table.name).world
    return prior_table(r, data["prior"], base_dir, world)


def _build(data: dict, r: _Reader, source: str, base_dir: Path | None) -> MissionSpec:
    m = data["mission"]
    table, base_kind, default_unit = _scenario_table(r, data["scenario"], base_dir)
    lu = m.get("length_unit", default_unit)
    f = length_unit(r, "mission", lu)
    duration = _positive(r, "mission", "duration", m["duration"])
    dt = _positive(r, "mission", "dt", m.get("dt", 10.0))
    if not duration / dt < MAX_MISSION_SAMPLES:
        raise r.fail("mission", "duration", f"the mission grid would have {duration / dt + 1:.6g} samples (duration "
                                            f"{duration:g} s / dt {dt:g} s); at most {MAX_MISSION_SAMPLES:,} (each "
                                            f"sample costs milliseconds of simulation before any planning): shorten "
                                            f"the mission or use a longer dt")
    if abs(duration / dt - round(duration / dt)) > 1e-6 or round(duration / dt) < 2:
        raise r.fail("mission", "dt", f"duration {duration:g} s must be a whole number (>= 2) of dt = {dt:g} s")
    seed = int(m.get("seed", 0))
    if seed < 0:
        raise r.fail("mission", "seed", f"must be >= 0, got {seed}")
    vehicles = [VehicleSpec(index=i, **kw) for i, kw in enumerate(vehicle_entries(r, data, f))]
    sensor = dict(data.get("sensor", {}))
    sensor_values(r, sensor, base_kind)
    threats = [ThreatSpec(**t) for t in threat_entries(r, data, f, duration)]
    prior = _prior(r, data, table, base_dir)
    motion = motion_table(r, data["motion"]) if "motion" in data else None

    ob = data.get("objective", {})
    importance = ob.get("importance", "constant")
    if importance not in ("constant", "decaying"):
        raise r.fail("objective", "importance", f"must be 'constant' or 'decaying', got {importance!r}")
    eta = float(ob.get("eta", ETA_DEFAULT))
    if not (0 < eta <= 1):
        raise r.fail("objective", "eta", f"must lie in (0, 1], got {eta!r}")
    tf = _positive(r, "objective", "time_factor", ob.get("time_factor", 1.0))

    pl = data["planner"]
    from ..planning import UnknownOptionError, available_planners, get_planner

    names = available_planners()
    if pl["name"] not in names:
        raise r.fail("planner", "name", f"unknown planner {pl['name']!r}; available: {', '.join(names)}")
    options = dict(pl.get("options", {}))
    try:
        get_planner(pl["name"], **options)
    except UnknownOptionError as exc:
        bad = re.findall(r"'([A-Za-z0-9_]+)'", str(exc).split("unknown option", 1)[-1])
        key = bad[0] if bad else None
        raise MissionFileError(source, r.lines.key("planner.options", key) if key else r.lines.key("planner", "options"),
                               f"planner.options.{key}" if key else "planner.options", str(exc)) from None
    except (TypeError, ValueError) as exc:
        raise MissionFileError(source, r.lines.key("planner", "options"), "planner.options", str(exc)) from None
    rate = _positive(r, "planner", "samples_per_hour", pl.get("samples_per_hour", units.HOUR / dt))
    pdt = units.HOUR / rate
    ratio = pdt / dt
    if not ratio < MAX_MISSION_SAMPLES or abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise r.fail("planner", "samples_per_hour",
                     f"the planning step {pdt:g} s must be a whole multiple of the mission dt = {dt:g} s")
    ints = {}
    for key, default, lo in (("targets", 300, 1), ("guide_sets", 1, 0), ("score_sets", 2, 1)):
        val = int(pl.get(key, default))
        if val < lo:
            raise r.fail("planner", key, f"must be >= {lo}, got {val}")
        ints[key] = val
    track_weight = _positive(r, "planner", "track_weight", pl.get("track_weight", 1.0), allow_zero=True)
    budget = _positive(r, "planner", "budget", pl["budget"]) if "budget" in pl else None
    latency = _latency(r, m, budget)

    hz = data["horizon"]
    policy = hz["policy"]
    if policy not in POLICIES:
        raise r.fail("horizon", "policy", f"must be one of {', '.join(POLICIES)}, got {policy!r}")
    from ..horizon import optimal_horizon_factor

    rho = _positive(r, "horizon", "rho", hz.get("rho", optimal_horizon_factor()))
    tau = None
    if policy == "fixed":
        if "tau" not in hz:
            raise r.fail("horizon", "tau", "missing required key (policy 'fixed' needs tau in seconds)")
        tau = _positive(r, "horizon", "tau", hz["tau"])
    for key in ("tau", "rho", "steps"):
        needs = {"tau": "fixed", "rho": "poisson", "steps": "greedy"}[key]
        if key in hz and policy != needs:
            raise r.fail("horizon", key, f"only used by policy {needs!r} (this file's policy is {policy!r})")
    greedy_steps = int(hz.get("steps", 2))
    min_steps = int(hz.get("min_steps", 3))
    for key, val in (("steps", greedy_steps), ("min_steps", min_steps)):
        if val < 2:
            raise r.fail("horizon", key, f"must be >= 2 planning steps, got {val}")
    extra = _positive(r, "horizon", "extra_rate", hz.get("extra_rate", 0.0), allow_zero=True)

    ev = data.get("events", {})
    replan_on = tuple(ev.get("replan_on", list(EVENT_TYPES)))
    for e in replan_on:
        if e not in EVENT_TYPES:
            raise r.fail("events", "replan_on", f"unknown event type {e!r}; one of {', '.join(EVENT_TYPES)}")

    tg = data["targets"]
    if ("count" in tg) == ("mean" in tg):
        raise r.fail("targets", "count" if "count" not in tg else "mean",
                     "give exactly one of count (a fixed number) and mean (Poisson)")
    count = mean = None
    if "count" in tg:
        count = int(tg["count"])
        if count < 0:
            raise r.fail("targets", "count", f"must be >= 0, got {count}")
    else:
        mean = _positive(r, "targets", "mean", tg["mean"])

    return MissionSpec(
        path=source,
        mission=MissionTable(name=m.get("name", Path(source).stem), duration=duration, dt=dt, seed=seed,
                             length_unit=lu, **latency),
        scenario=table, vehicles=tuple(vehicles), sensor=sensor, threats=tuple(threats), prior=prior, motion=motion,
        objective=ObjectiveTable(importance=importance, eta=eta, time_factor=tf),
        planner=PlannerTable(name=pl["name"], options=options, samples_per_hour=rate, targets=ints["targets"],
                             guide_sets=ints["guide_sets"], score_sets=ints["score_sets"], track_weight=track_weight,
                             budget=budget),
        horizon=HorizonTable(policy=policy, rho=rho, tau=tau, steps=greedy_steps, min_steps=min_steps,
                             extra_rate=extra),
        events=EventsTable(replan_on=replan_on),
        targets=TargetsTable(count=count, mean=mean),
    )


__all__ = ["KEYS", "MissionFileError", "MissionSpec", "MissionTable", "ScenarioTable", "ObjectiveTable", "PlannerTable",
           "HorizonTable", "EventsTable", "TargetsTable", "TABLES", "VehicleSpec", "ThreatSpec", "read_mission",
           "parse_mission", "POLICIES", "EVENT_TYPES"]
