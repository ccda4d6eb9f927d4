"""Build the mission's :class:`~trajopt_sat.scenario.Scenario` and objective from a :class:`MissionSpec`."""

from __future__ import annotations

from .. import units
from ..evaluation import Objective
from .spec import MissionSpec
from ..scenario import Scenario, Threat, builtin_scenario
from ..sensors import Sensor
from ..vehicles import Vehicle
from ..world import World


def mission_scenario(spec: MissionSpec) -> Scenario:
    """The whole mission as one scenario: the mission grid (``dt``), team, sensor and every threat.

    ``spec.sensor`` is either the file's ``[sensor]`` parameters (applied with
    the scenario sensor's ``with_parameters``) or a
    :class:`~trajopt_sat.sensors.Sensor` object that replaces the scenario's
    sensor (``spec.replace(sensor=MySensor(...))``, for sensors no file
    describes). Pop-up threats keep their ``appears_at``; the evaluator and the truth
    simulation only count a threat from that time on. Raises ValueError
    (e.g. a vehicle starting outside the region).
    """
    sc = builtin_scenario(spec.scenario, samples_per_hour=units.HOUR / spec.dt, duration_h=spec.duration / units.HOUR)
    sc = sc.replace(duration=spec.duration, dt=spec.dt)
    if spec.map_file:
        sc = sc.replace(world=World.load(spec.map_file))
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
        sensor = sensor.with_parameters(spec.sensor, length_factor=units.length_factor(spec.length_unit))
    threats = list(sc.threats) if spec.keep_scenario_threats else []
    threats += [Threat(t.position, t.radius, t.cost, t.appears_at) for t in spec.threats]
    return sc.replace(name=spec.name, vehicles=tuple(vehicles), sensor=sensor, threats=tuple(threats))


def mission_objective(spec: MissionSpec) -> Objective:
    """G with the file's importance (constant/decaying α) and constant time factor λ."""
    return Objective(importance=spec.importance, eta=spec.eta, time_factor=spec.time_factor, metric="G")
