"""Build the mission's :class:`~trajopt_sat.scenario.Scenario` and objective from a :class:`MissionSpec`."""

from __future__ import annotations

from dataclasses import replace

from .. import units
from ..evaluation import Objective
from .loop import MissionResult, PlanningSettings, ProgressFn, run_mission as _run
from .policies import FixedHorizon, GreedyHorizon, HorizonPolicy, NoHorizon, PoissonHorizon
from .spec import MissionSpec
from ..scenario import Scenario, Threat, get_scenario
from ..scenario_file import apply_sensor
from ..sensors import Sensor
from ..vehicles import Vehicle


def mission_scenario(spec: MissionSpec) -> Scenario:
    """The whole mission as one scenario: the mission grid (``dt``), team, sensor and every threat.

    ``spec.sensor`` is either the file's ``[sensor]`` parameters (applied with
    the scenario sensor's ``with_parameters``) or a
    :class:`~trajopt_sat.sensors.Sensor` object that replaces the scenario's
    sensor (``spec.replace(sensor=MySensor(...))``, for sensors no file
    describes); a ``kind`` other than the scenario sensor's starts a new
    sensor of that kind. The file's ``[prior]`` and ``[motion]`` replace the
    scenario's. Pop-up threats keep their ``appears_at``; the evaluator and the truth
    simulation only count a threat from that time on. Raises ValueError
    (e.g. a vehicle starting outside the region).
    """
    sc = get_scenario(spec.scenario.name, samples_per_hour=units.HOUR / spec.mission.dt, duration_h=spec.mission.duration / units.HOUR)
    sc = sc.replace(duration=spec.mission.duration, dt=spec.mission.dt)
    world = spec.scenario.load_map() if spec.scenario.map_file else sc.world
    vehicles = list(sc.vehicles)
    for v in spec.vehicles:
        if v.index < len(vehicles):
            base = vehicles[v.index]
        else:
            missing = [k for k in ("speed", "turn_rate", "altitude", "start") if getattr(v, k) is None]
            if missing:
                raise ValueError(f"vehicles[{v.index}] adds a vehicle to the team and needs {', '.join(missing)}")
            base = Vehicle(f"uav{v.index + 1}", 1.0, 1.0, 0.0, (0.0, 0.0))
        vehicles_kw = {
            "name": v.name if v.name is not None else base.name,
            "speed": v.speed if v.speed is not None else base.speed,
            "max_turn_rate": v.turn_rate if v.turn_rate is not None else base.max_turn_rate,
            "altitude": v.altitude if v.altitude is not None else base.altitude,
            "start": v.start if v.start is not None else base.start,
            "heading": v.heading if v.heading is not None else base.heading,
        }
        new = Vehicle(**vehicles_kw)
        if v.index < len(vehicles):
            vehicles[v.index] = new
        else:
            vehicles.append(new)
    sensor = sc.sensor
    if isinstance(spec.sensor, Sensor):
        sensor = spec.sensor
    elif spec.sensor:
        sensor = apply_sensor(spec.sensor, sensor, units.length_factor(spec.mission.length_unit), spec.mission.dt)
    threats = list(sc.threats) if spec.scenario.keep_threats else []
    threats += [Threat(t.position, t.radius, t.cost, t.appears_at) for t in spec.threats]
    # the map and the team change together (the scenario's own starts may lie outside a new map)
    return sc.replace(name=spec.mission.name, world=world, vehicles=tuple(vehicles), sensor=sensor,
                      threats=tuple(threats), prior=spec.prior or sc.prior, motion=spec.motion or sc.motion)


def mission_objective(spec: MissionSpec) -> Objective:
    """G with the file's importance (constant/decaying α) and constant time factor λ."""
    return Objective(importance=spec.objective.importance, eta=spec.objective.eta, time_factor=spec.objective.time_factor, metric="G")


def mission_policy(spec: MissionSpec) -> HorizonPolicy:
    """The file's ``[horizon]`` table as a policy object."""
    if spec.horizon.policy == "poisson":
        return PoissonHorizon(rho=spec.horizon.rho, min_steps=spec.horizon.min_steps, extra_rate=spec.horizon.extra_rate)
    if spec.horizon.policy == "fixed":
        return FixedHorizon(tau=spec.horizon.tau, min_steps=spec.horizon.min_steps, extra_rate=spec.horizon.extra_rate)
    if spec.horizon.policy == "greedy":
        return GreedyHorizon(steps=spec.horizon.steps, extra_rate=spec.horizon.extra_rate)
    if spec.horizon.policy == "none":
        return NoHorizon(extra_rate=spec.horizon.extra_rate)
    raise ValueError(f"unknown horizon policy {spec.horizon.policy!r}")  # pragma: no cover - the reader checks it


def run_spec(spec: MissionSpec, *, progress: ProgressFn | None = None) -> MissionResult:
    """Run a mission file's mission: its tables as :func:`~trajopt_sat.mission.loop.run_mission`'s arguments."""
    return replace(_run(**mission_arguments(spec), progress=progress), spec=spec)


def mission_arguments(spec: MissionSpec) -> dict:
    """The keyword arguments of :func:`trajopt_sat.mission.run_mission` that run the file's mission."""
    from ..planning import get_planner

    return {
        "scenario": mission_scenario(spec),
        "planner": get_planner(spec.planner.name, **spec.planner.options),
        "policy": mission_policy(spec),
        "targets": spec.targets.count,
        "target_mean": spec.targets.mean,
        "objective": mission_objective(spec),
        "planning": PlanningSettings(samples_per_hour=spec.planner.samples_per_hour, targets=spec.planner.targets,
                                     guide_sets=spec.planner.guide_sets, score_sets=spec.planner.score_sets,
                                     track_weight=spec.planner.track_weight, budget=spec.planner.budget),
        "replan_on": spec.events.replan_on,
        "latency": spec.mission.latency,
        "latency_scale": spec.mission.latency_scale,
        "seed": spec.mission.seed,
        "name": spec.mission.name,
    }
