"""Receding-horizon missions: replanning on events, Poisson windows, flyable paths, file errors, determinism."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from trajopt_sat import cli, mission
from trajopt_sat.horizon import detection_event_rate, optimal_horizon_factor
from trajopt_sat.mission.belief import Belief
from trajopt_sat.mission.loop import strip_measured
from trajopt_sat.mission.setup import mission_scenario
from trajopt_sat.paths import check_plan
from trajopt_sat.planfile import read_plan

SHORT_CH3 = """\
[mission]
name = "short"
duration = 2400.0
dt = 10.0
seed = 3

[scenario]
name = "ch3"

[[vehicles]]
start = [30.0, 24.0]
heading = 90.0

[[vehicles]]
start = [40.0, 24.0]
heading = 90.0

[[threats]]
position = [5.0, 55.0]
radius = 3.0
appears_at = 600.0

[planner]
name = "mpso"
samples_per_hour = 120
targets = 120
options = { particles = 8, iterations = 2, waypoint_every = 3 }

[horizon]
policy = "poisson"

[targets]
mean = 40.0
"""


def _write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("mission")
    f = _write(d, SHORT_CH3)
    spec = mission.load_mission(f)
    return spec, mission.run_mission(spec)


def test_ch3_mission_replans_on_detections(short_run):
    spec, res = short_run
    log = res.log
    dets = [e for e in log if e["type"] == "detection"]
    assert dets, "the short Chapter 3 mission should detect targets"
    replans = {e["step"]: e for e in log if e["type"] == "replan"}
    last = res.scenario.n_steps - 1
    for e in dets:
        if e["step"] < last:
            assert e["step"] in replans, f"no replan at detection step {e['step']}"
    assert any(r["reason"] == "detection" for r in replans.values())
    pop = [e for e in log if e["type"] == "threat_appears"]
    assert len(pop) == 1 and pop[0]["t"] == 600.0 and replans[pop[0]["step"]]["reason"] in ("threat_appears", "detection")
    assert res.metrics["detections"] == len(dets) == res.tracks.count


def test_windows_are_rho_over_lambda_hat(short_run):
    spec, res = short_run
    rho = optimal_horizon_factor()
    reps = [e for e in res.log if e["type"] == "replan"]
    assert len(reps) >= 2
    for e in reps:
        assert e["tau_rule"] == pytest.approx(rho / e["lambda_hat"], rel=1e-9)
        remaining = (res.scenario.n_steps - 1 - e["step"]) * spec.mission.dt
        if e["clamped"] is None:
            assert e["tau"] == pytest.approx(e["tau_rule"], rel=1e-9)
            assert abs(e["plan_steps"] * e["plan_dt"] - e["tau"]) <= e["plan_dt"] / 2 + 1e-9
        elif e["clamped"] == "mission_end":
            assert e["tau_rule"] > remaining and e["tau"] == pytest.approx(remaining)
        else:
            assert e["clamped"] == "min_steps"
            assert e["tau_rule"] < e["tau"] == pytest.approx(spec.horizon.min_steps * e["plan_dt"])
    # the first λ̂: the prior after the looks of sample 0, N̂ thinned by them, Koopman's sweep of both UAVs
    first = reps[0]
    sc = mission_scenario(spec)
    b = Belief.from_prior(sc, spec.targets.mean, poisson=True)
    assert np.allclose(b.density(), sc.density())
    starts = np.array([v.start for v in sc.vehicles])
    kept = b.look(starts, np.array([v.altitude for v in sc.vehicles]), detected_so_far=0, n_fixed=None)
    dens = b.density()
    assert first["n_expected"] == pytest.approx(spec.targets.mean * kept, rel=1e-9)
    alt = sc.world.altitude
    sweep = sum(2 * float(np.mean(sc.sensor.detection_range(v.altitude - alt))) * v.speed for v in sc.vehicles)
    lam0 = detection_event_rate(dens, b.pd_cells(), sc.world.cell_size ** 2, sweep, spec.targets.mean * kept,
                                mode="random")
    assert first["lambda_hat"] == pytest.approx(lam0, rel=1e-9)


def test_flown_paths_flyable_continuous_and_scored(short_run):
    spec, res = short_run
    sc = res.scenario
    assert check_plan(res.flown, sc.vehicles, sc.bounds).ok
    pos = res.flown.positions
    for k, alive, seg in res.segments:
        for i, u in enumerate(alive):
            assert np.allclose(seg[i, 0], pos[u, k], atol=1e-6), "a plan must start at the vehicle's current position"
    ev = res.evaluation
    assert ev is not None
    # the covariance does not depend on the measured values, and the tracks run the evaluator's own filter
    # recursion: flown G is the evaluator's G on the true targets, to rounding
    assert res.metrics["G"] == pytest.approx(ev.G, rel=1e-13)
    assert res.metrics["detections"] == ev.detections
    assert res.metrics["observations"] == ev.observations
    assert res.metrics["G"] > 0


def test_negative_information_lowers_searched_cells(ch3):
    b = Belief.from_prior(ch3, 10.0, poisson=True)
    before = b.density().copy()
    xy = np.array([[30 * 1852.0, 30 * 1852.0]])
    cov = b.covered(xy, np.array([3000.0])) > 0
    s = b.look(xy, np.array([3000.0]), detected_so_far=0, n_fixed=None)
    after = b.density()
    assert cov.any() and 0 < s < 1
    assert after.sum() == pytest.approx(1.0)
    assert np.all(after[cov] < before[cov] / s + 1e-15)
    assert np.allclose(after[~cov], before[~cov] / s)
    assert b.n_expected == pytest.approx(10.0 * s)


def test_tracks_file_is_the_trackers_history(short_run, tmp_path):
    from trajopt_sat.mission.output import write_tracks

    _, res = short_run
    doc = json.loads(write_tracks(res, tmp_path / "tracks.json").read_text())
    assert doc["format"] == "trajopt_sat.tracks/1" and doc["units"] == {"length": "m", "time": "s"}
    assert len(doc["tracks"]) == res.tracks.count > 0
    for j, (tr, h) in enumerate(zip(doc["tracks"], res.tracks.history)):
        assert tr["track"] == j and tr["target"] == res.tracks.ids[j]
        np.testing.assert_allclose(tr["t"], res.scenario.times[[k for k, _, _ in h]])
        np.testing.assert_allclose(np.stack([tr["x"], tr["y"]], 1), [(x, y) for _, x, y in h], atol=1e-3)


def test_same_seed_same_log(tmp_path):
    text = SHORT_CH3.replace("duration = 2400.0", "duration = 900.0")
    f = _write(tmp_path, text)
    a = mission.run_mission(mission.load_mission(f))
    b = mission.run_mission(mission.load_mission(f))
    c = mission.run_mission(mission.load_mission(f, seed=4))
    assert strip_measured(a.log) == strip_measured(b.log)
    assert np.array_equal(a.flown.positions, b.flown.positions)
    assert a.log != c.log


def test_cli_run_writes_outputs(tmp_path, capsys):
    text = SHORT_CH3.replace("duration = 2400.0", "duration = 900.0").replace('policy = "poisson"',
                                                                            'policy = "greedy"\nsteps = 2')
    f = _write(tmp_path, text)
    out = tmp_path / "out"
    assert cli.main(["mission", "run", str(f), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert "real-time factor" in cap.out and "replan #0" in cap.err
    for name in ("events.jsonl", "flown_plan.json", "tracks.json", "metrics.json", "map.png", "phi.png",
                 "mission.gif"):
        assert (out / name).stat().st_size > 0, name
    lines = [json.loads(x) for x in (out / "events.jsonl").read_text().splitlines()]
    assert lines[0]["type"] == "start" and lines[-1]["type"] == "end"
    reps = [e for e in lines if e["type"] == "replan"]
    assert all(e["window"] == pytest.approx(min(2 * 30.0, 900.0 - e["t"])) or e["clamped"] for e in reps)
    plan = read_plan(out / "flown_plan.json")
    assert plan.positions.shape == (2, 91, 2)
    m = json.loads((out / "metrics.json").read_text())
    assert m["flyable"] and m["real_time_factor"] > 0


BAD = [
    # (replace this, by this, expected field, expected line)
    ('seed = 3\n', 'seed = 3\nspeed = 4\n', "mission.speed", 6),
    ('duration = 2400.0\n', '', "mission.duration", 1),
    ('appears_at = 600.0', 'appears_at = 9000.0', "threats[0].appears_at", 21),
    ('name = "mpso"', 'name = "no-such-planner"', "planner.name", 24),
    ('policy = "poisson"', 'policy = "sometimes"', "horizon.policy", 30),
    ('mean = 40.0', 'mean = "many"', "targets.mean", 33),
    ('[targets]\nmean = 40.0\n', '', "targets", 1),
    ('iterations = 2', 'iterationz = 2', "planner.options.iterationz", 27),
]


@pytest.mark.parametrize("old,new,fieldname,line", BAD)
def test_bad_file_names_line_and_field_and_writes_nothing(tmp_path, capsys, old, new, fieldname, line):
    assert old in SHORT_CH3
    f = _write(tmp_path, SHORT_CH3.replace(old, new, 1))
    assert cli.main(["mission", "check", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"trajopt-sat: error: {f}:{line}: {fieldname}: "), err
    out = tmp_path / "out"
    assert cli.main(["mission", "run", str(f), "--out", str(out)]) == 2
    assert not out.exists()
    assert f"{f}:{line}: {fieldname}:" in capsys.readouterr().err


def test_good_file_checks(tmp_path, capsys):
    f = _write(tmp_path, SHORT_CH3)
    assert cli.main(["mission", "check", str(f)]) == 0
    assert "ok" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["ch3_popup.toml", "park.toml"])
def test_example_missions_are_valid(name):
    root = Path(__file__).resolve().parents[1] / "studies" / "horizon_policies" / "missions"
    spec = mission.load_mission(root / name)
    assert spec.horizon.policy == "poisson" and math.isclose(spec.horizon.rho, optimal_horizon_factor())


# --------------------------------------------------------------------------- missions from Python

def test_python_mission_equals_the_file_mission(tmp_path):
    from dataclasses import dataclass

    from trajopt_sat.mission import FixedHorizon, HorizonPolicy, PlanningSettings
    from trajopt_sat.mission.setup import mission_scenario
    from trajopt_sat.planning import get_planner

    text = SHORT_CH3.replace("duration = 2400.0", "duration = 1200.0").replace(
        'policy = "poisson"', 'policy = "fixed"\ntau = 600.0')
    spec = mission.load_mission(_write(tmp_path, text))
    from_file = mission.run_mission(spec)
    sc = mission_scenario(spec)  # the file's scenario, built from its tables
    planner = get_planner("mpso", particles=8, iterations=2, waypoint_every=3)
    from_python = mission.run_mission(sc, planner, FixedHorizon(tau=600.0), target_mean=40.0, seed=3,
                                      planning=PlanningSettings(samples_per_hour=120, targets=120), name="short")
    assert strip_measured(from_python.log) == strip_measured(from_file.log)
    assert np.array_equal(from_python.flown.positions, from_file.flown.positions)
    assert from_file.spec is spec and from_python.spec is None and from_python.name == "short"

    @dataclass(frozen=True)
    class FourSteps(HorizonPolicy):
        """A policy of one's own: always four planning steps."""

        name = "four-steps"

        def window(self, rate, dt_p, remaining):
            return 4 * dt_p, dt_p

    res = mission.run_mission(sc, planner, FourSteps(), targets=5, seed=1, replan_on=(),
                              planning=PlanningSettings(samples_per_hour=120, targets=60))
    reps = [e for e in res.log if e["type"] == "replan"]
    assert reps and all(e["policy"] == "four-steps" for e in reps)
    assert all(e["plan_steps"] == 4 or e["clamped"] == "mission_end" for e in reps)
    assert [e["step"] for e in reps][:3] == [0, 12, 24]  # 4 planning steps of 3 mission steps each
    assert check_plan(res.flown, res.scenario.vehicles, res.scenario.bounds).ok


@pytest.mark.parametrize("kwargs,match", [
    ({"targets": 3, "target_mean": 2.0}, "exactly one of targets"),
    ({}, "exactly one of targets"),
    ({"targets": 3, "policy": "sometimes"}, "unknown horizon policy 'sometimes'"),
    ({"targets": 3, "replan_on": ("rain",)}, "unknown event type"),
    ({"targets": -1}, "targets must be an integer >= 0"),
    ({"targets": 3, "seed": -2}, "seed must be an integer >= 0"),
])
def test_python_mission_bad_arguments(kwargs, match):
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("ch3", samples_per_hour=360, duration_h=0.25)
    kwargs = dict(kwargs)
    policy = kwargs.pop("policy", "greedy")
    with pytest.raises(ValueError, match=match):
        mission.run_mission(sc, "ladder", policy, **kwargs)


def test_python_mission_planning_grid_must_divide():
    from trajopt_sat.mission import PlanningSettings
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("ch3", samples_per_hour=360, duration_h=0.25)
    with pytest.raises(ValueError, match="whole number of the mission's dt"):
        mission.run_mission(sc, "ladder", "greedy", targets=2, planning=PlanningSettings(samples_per_hour=250))
    with pytest.raises(ValueError, match="planning targets must be a positive integer"):
        PlanningSettings(targets=0)
