"""Scripted receding-horizon missions: plan, fly, detect, replan with the Poisson horizon.

A mission file describes a search-and-track mission; :func:`run_mission`
simulates it end to end (the loop is described in
:mod:`trajopt_sat.mission.loop`, the truth and tracks in
:mod:`trajopt_sat.mission.truth`, the belief in :mod:`trajopt_sat.mission.belief`,
the outputs in :mod:`trajopt_sat.mission.output`)::

    trajopt-sat mission check FILE
    trajopt-sat mission run FILE --out DIR [--seed S]

Mission file format
-------------------
Every key with its type, unit, default and limits: ``docs/reference/mission-files.md``
(:data:`trajopt_sat.mission.spec.KEYS` lists the keys per table). TOML. Units: times in seconds, speeds in m/s, altitudes in metres, angles
and turn rates in degrees (and degrees/s), positions and radii in
``mission.length_unit``. Unknown tables or keys are errors.

``[mission]`` (required)
    ``duration`` (s, required; a whole number of ``dt``), ``dt`` (s, default
    10: the simulation step; every sample is a look), ``seed`` (int >= 0,
    default 0; ``--seed`` overrides it), ``name`` (default: the file name),
    ``length_unit`` (m, km, nmi, mi, ft; default nmi, mi for the park).
``[scenario]`` (required)
    ``name``: a registered scenario (``ch3``, ``ch3-threats``, ``park``, or
    one a package registers) giving map, team, sensor, prior, target motion
    and threats, or ``file``: a scenario file (``docs/reference/scenario-files.md``,
    relative to the mission file) giving them; ``map``: a map file
    (``.npz``, :meth:`trajopt_sat.world.World.save`, a GeoTIFF elevation
    with ``landcover``, ``roads``, ``trails``, ``classes``, ``crs``, or
    ``builtin:NAME``; relative to the mission file) replacing the named
    scenario's map; ``keep_threats`` (default true): keep the scenario's own
    threats.
``[[vehicles]]`` (optional, one table per vehicle, in order)
    Overrides of the scenario's i-th vehicle: ``name``, ``speed``,
    ``turn_rate``, ``altitude``, ``start = [x, y]``, ``heading`` (degrees
    from east, counter-clockwise). An entry beyond the scenario's team adds
    a vehicle (then speed, turn_rate, altitude and start are required).
``[sensor]`` (optional)
    Camera (ch3): ``half_angle`` (deg), ``period``, ``sigma0`` (m),
    ``sigma_slope`` (m per m), ``pd_by_terrain`` (terrain -> [P_D, road
    bonus]). Disk (park): ``radius`` (length unit), ``pd``, ``sigma`` (m),
    ``period``. ``kind`` (``camera`` or ``disk``) other than the scenario
    sensor's replaces it with that kind's default and these parameters.
``[prior]`` (optional)
    Replaces the scenario's prior: ``shares`` per class (terrain names,
    ``road``) or ``raster`` (a ``.npy`` or GeoTIFF of weights per cell).
``[motion]`` (optional)
    Replaces the scenario's target motion: ``kind`` (``stationary`` or
    ``moving``) and, moving, ``speeds`` (m/s per class, default Table 3.3).
``[[threats]]`` (optional)
    ``position = [x, y]``, ``radius``, ``cost`` (G_m, default 20,000),
    ``appears_at`` (s, default 0 = known from the start; a pop-up threat is
    unknown to the planner until then and must appear inside ``[0, duration)``).
``[objective]`` (optional)
    ``importance``: ``constant`` (α = 1) or ``decaying`` (α = η^d);
    ``eta`` (default 0.01^0.1); ``time_factor`` λ (a constant, default 1).
``[planner]`` (required)
    ``name`` (one of :func:`trajopt_sat.planning.available_planners`), ``options``
    (a table of planner options, checked by constructing the planner),
    ``samples_per_hour`` of the planning grid (default: the mission grid; the
    planning step must be a whole number of ``dt``), ``targets`` per planning
    set (default 300), ``guide_sets`` (default 1), ``score_sets`` (default
    2), ``track_weight`` (default 1; see :mod:`trajopt_sat.mission.loop`).
``[horizon]`` (required)
    ``policy``: ``poisson`` (τ = ρ/λ̂; ``rho`` defaults to
    :func:`trajopt_sat.horizon.optimal_horizon_factor`), ``fixed`` (``tau``
    seconds, required), ``greedy`` (``steps`` planning steps, default 2, at least 2) or
    ``none`` (one plan over the whole mission); ``min_steps`` (default 3, at least 2):
    the poisson and fixed windows are at least this many planning steps;
    ``extra_rate`` (1/s, default 0): the rate of other replanning events,
    added to λ̂.
``[events]`` (optional)
    ``replan_on``: event types that end a window early, from
    ``detection`` (a target seen for the first time), ``threat_appears``,
    ``uav_lost`` (default: all three).
``[targets]`` (required)
    The true targets, drawn from the scenario's prior with the mission seed:
    exactly one of ``count`` (a fixed number) and ``mean`` (a Poisson
    number). The planner sees only the prior, the negative information of
    its looks, and its tracks.

Limits, checked by ``mission check`` as well as ``mission run`` (before
anything is allocated): the mission grid has at most 1,000,000 samples; the
true targets, the planning sets and the planner's population (``particles``
or ``restarts``) over the longest window must fit in the available memory
(or ``TRAJOPT_SAT_MAX_MEMORY``); each vehicle needs room to turn back inside
the region, ``2 * (turn radius + speed * step) <= the region's smaller side``
on the mission grid and on the planning grid; its altitude must be above the
highest terrain within ``speed * duration`` of its start, and its sensor must
see something from there and measure with a noise of at most 10^6 m.

Errors name the file, the line and the field:
``FILE:LINE: field: message`` (lines of values are found by scanning the
text, see :mod:`trajopt_sat.mission.spec`). Nothing is written to the output
folder unless the whole file is valid.

Examples: ``studies/horizon_policies/missions/ch3_popup.toml`` and ``park.toml``.
"""

from __future__ import annotations

from pathlib import Path

from .loop import EVENT_TYPES, MissionResult, PlanningSettings, ProgressFn
from .loop import run_mission as _run_scenario
from .policies import POLICIES, FixedHorizon, GreedyHorizon, HorizonPolicy, NoHorizon, PoissonHorizon
from .setup import run_spec
from .spec import MissionFileError, MissionSpec, parse_mission, read_mission


def run_mission(scenario, planner=None, policy=None, *, progress: ProgressFn | None = None, **kwargs) -> MissionResult:
    """Run a mission: from Python (``run_mission(scenario, planner, policy, targets=..., ...)``,
    :func:`trajopt_sat.mission.loop.run_mission`) or from a mission file (``run_mission(load_mission(FILE))``)."""
    if isinstance(scenario, MissionSpec):
        if planner is not None or policy is not None or kwargs:
            raise TypeError("run_mission(spec) takes everything from the spec; give a Scenario to set arguments")
        return run_spec(scenario, progress=progress)
    return _run_scenario(scenario, planner, policy, progress=progress, **kwargs)


def load_mission(path: str | Path, *, seed: int | None = None) -> MissionSpec:
    """Read, validate and check a mission file (also that its scenario can be built).

    Raises :class:`MissionFileError` naming the line and field.
    """
    spec = read_mission(path)
    if seed is not None:
        if seed < 0:
            raise MissionFileError(str(path), 0, "--seed", f"must be >= 0, got {seed}")
        spec = spec.with_seed(seed)
    check_spec(spec)
    return spec


def check_spec(spec: MissionSpec) -> None:
    """Check everything :func:`run_mission` would refuse, without running it.

    Builds the mission scenario (vehicle starts inside the region, altitudes
    the sensor sees from, speeds and turn rates the mission grid and the
    region can represent, prior present on the map) and its planning grid,
    constructs the planner, and checks the mission's size
    (:func:`trajopt_sat.mission.loop.mission_limits`: samples and memory).
    Raises :class:`MissionFileError` naming the field of the file at fault.
    """
    from .spec import _Lines
    from .loop import MissionLimitError, mission_limits
    from .setup import mission_arguments
    from ..vehicles import VehicleError

    text = Path(spec.path).read_text() if Path(spec.path).exists() else ""
    lines = _Lines(text)

    def fail(table: str, key: str | None, msg: str, index: int | None = None) -> MissionFileError:
        where = table if index is None else f"{table}[{index}]"
        line = lines.table(table, index) if key is None else lines.key(table, key, index)
        return MissionFileError(spec.path, line, where if key is None else f"{where}.{key}", msg)

    stage = "mission"
    try:
        args = mission_arguments(spec)
        sc = args["scenario"]
        stage = "planning"
        rate = args["planning"].samples_per_hour
        if rate is not None and sc.n_steps - 1 >= 2 * round(3600.0 / rate / sc.dt):
            for v in sc.vehicles:  # the planning grid: each speed's step on it must fit the region
                v.check_kinematics(sc.bounds, 3600.0 / rate)
        mission_limits(sc, args["planner"], args["planning"], targets=args["targets"],
                       target_mean=args["target_mean"])
    except MissionFileError:  # a scenario file the mission names: its own file, line and field
        raise
    except MissionLimitError as exc:
        table, _, key = exc.field.rpartition(".")
        raise fail(table, key or None, str(exc)) from None
    except VehicleError as exc:
        raise _vehicle_error(spec, exc, stage, fail) from None
    except ValueError as exc:
        msg = str(exc)
        if "vehicle" in msg:
            err = fail("vehicles", None, msg, 0)
            for v in spec.vehicles:
                if v.name and repr(v.name) in msg or f"vehicles[{v.index}]" in msg:
                    err = fail("vehicles", None, msg, v.index)
            raise err from None
        if "prior" in msg and spec.prior is not None:
            raise fail("prior", "raster" if type(spec.prior).__name__ == "RasterPrior" else "shares", msg) from None
        if "prior" in msg or "map" in msg:
            raise fail("scenario", "map" if spec.scenario.map_file else ("file" if spec.scenario.file else "name"),
                       msg) from None
        raise fail("scenario", None, msg) from None


def _vehicle_error(spec: MissionSpec, exc, stage: str, fail) -> MissionFileError:
    """The file field behind a :class:`~trajopt_sat.vehicles.VehicleError` (the vehicle's entry, else the grid)."""
    from ..scenario import get_scenario

    names = [v.name for v in get_scenario(spec.scenario.name).vehicles]
    for v in spec.vehicles:
        if v.index < len(names):
            names[v.index] = v.name if v.name is not None else names[v.index]
        else:
            names.append(v.name if v.name is not None else f"uav{v.index + 1}")
    idx = names.index(exc.vehicle) if exc.vehicle in names else None
    entry = next((v for v in spec.vehicles if v.index == idx), None)
    msg = str(exc)
    grid = ("mission", "dt") if stage == "mission" else ("planner", "samples_per_hour")
    given = (lambda key: entry is not None and getattr(entry, key) is not None)
    if exc.quantity == "grid":
        return fail("vehicles", "speed", msg, idx) if given("speed") else fail(*grid, msg)
    if exc.quantity == "max_turn_rate":
        for key, file_key in (("turn_rate", "turn_rate"), ("speed", "speed")):
            if given(key):
                return fail("vehicles", file_key, msg, idx)
        return fail("vehicles", None, msg, idx) if entry is not None else fail("scenario", "name", msg)
    noisy = exc.quantity == "sensor" or (exc.quantity == "altitude" and "noise" in msg and not given("altitude"))
    if noisy:
        return fail("sensor", None, msg) if isinstance(spec.sensor, dict) and spec.sensor else fail("scenario", "name", msg)
    if exc.quantity in ("altitude", "start") and given(exc.quantity):
        return fail("vehicles", exc.quantity, msg, idx)
    if exc.quantity == "altitude":
        return fail("scenario", "map" if spec.scenario.map_file else ("file" if spec.scenario.file else "name"), msg)
    return fail("vehicles", None, msg, idx) if entry is not None else fail("scenario", "name", msg)


__all__ = ["MissionFileError", "MissionSpec", "MissionResult", "PlanningSettings", "EVENT_TYPES", "HorizonPolicy",
           "PoissonHorizon", "FixedHorizon", "GreedyHorizon", "NoHorizon", "POLICIES", "load_mission",
           "parse_mission", "read_mission", "run_mission", "run_spec", "check_spec"]
