"""A sensor class of the user's own (subclassing nothing from the package) through the evaluator and a mission."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from solvers.patterns import ladder_plan
from trajopt_sat import mission, units
from trajopt_sat.evaluation import G1_OBJECTIVE, evaluate
from trajopt_sat.looks import look_uniforms
from trajopt_sat.sensors import DiskSensor, Sensor


@dataclass(frozen=True)
class RingSensor:
    """A definite-range sensor whose P_D depends on the terrain class: 0.3 + 0.1 * code, 0.95 on a road."""

    radius: float = 2 * units.MILE
    sigma_m: float = 25.0

    def visible(self, d, dalt):
        return np.asarray(d, dtype=float) < self.radius

    def detection_probability(self, terrain, on_road):
        t = np.asarray(terrain, dtype=float)
        return np.where(np.asarray(on_road, dtype=bool), 0.95, np.clip(0.3 + 0.1 * t, 0.0, 1.0))

    def sigma(self, dalt):
        return np.full(np.shape(dalt), self.sigma_m)

    def detection_range(self, dalt):
        return np.full(np.shape(dalt), self.radius)

    def max_range(self, uav_altitude, min_terrain_altitude):
        return float(self.radius)

    def with_parameters(self, values, *, length_factor=1.0):
        return replace(self, **{k: float(v) for k, v in values.items()})


def test_protocol_is_structural(park):
    assert isinstance(RingSensor(), Sensor)
    assert isinstance(DiskSensor(radius=10.0), Sensor)
    with pytest.raises(TypeError, match="sigma"):
        park.replace(sensor=object())


def test_evaluator_scores_a_custom_sensor_like_brute_force(park):
    sc = park.with_rate(120).replace(sensor=RingSensor())
    plan = ladder_plan(sc)
    ts = sc.sample_targets(300, np.random.default_rng(4))
    seed = 9
    e = evaluate(plan, sc, ts, seed=seed, objective=G1_OBJECTIVE)
    # brute force: every (UAV, step, target) look by the sensor's own methods
    pos = plan.positions
    seen = np.zeros(ts.n, bool)
    obs = 0
    for u in range(pos.shape[0]):
        for k in range(pos.shape[1]):
            d = np.hypot(*(ts.positions[k].astype(float) - pos[u, k]).T)
            pd = sc.sensor.detection_probability(ts.terrain[k], ts.on_road)
            hit = (d < sc.sensor.radius) & (look_uniforms(seed, ts.ids, np.full(ts.n, k), np.full(ts.n, u)) < pd)
            seen |= hit
            obs += int(hit.sum())
    assert e.detections == seen.sum() > 0
    assert e.observations == obs
    # P_D below one somewhere: fewer observations than the certain disk of the same radius
    certain = evaluate(plan, sc.replace(sensor=DiskSensor(radius=RingSensor().radius)), ts, seed=seed)
    assert e.observations < certain.observations


def test_mission_with_a_custom_sensor(tmp_path: Path):
    f = Path(__file__).resolve().parents[1] / "studies" / "horizon_policies" / "missions" / "park.toml"
    spec = mission.load_mission(f).replace(
        sensor=RingSensor(radius=3 * units.MILE), mission={"duration": 7200.0},
        planner={"targets": 60, "options": {"particles": 6, "iterations": 2, "waypoint_every": 4}})
    res = mission.run_mission(spec)
    assert isinstance(res.scenario.sensor, RingSensor)
    ev = res.evaluation
    # the truth's looks are the evaluator's looks, with the user's sensor
    assert res.metrics["detections"] == ev.detections
    assert res.metrics["observations"] == ev.observations
    assert res.metrics["G"] == pytest.approx(ev.G, rel=1e-13)  # one Kalman filter recursion for both
    assert res.metrics["detections"] > 0 and math.isfinite(res.metrics["G"])
