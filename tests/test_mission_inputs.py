"""Mission files too large or outside what the kinematics can fly: ``mission check`` refuses what ``run`` would fail on.

Each case is one class of bad input that used to end in an AssertionError,
a MemoryError (or the kernel's OOM kill), an OverflowError or a run that
never ended; now both ``mission check`` and ``mission run`` stop at once
with ``FILE:LINE: field: message`` and exit 2, writing nothing.
"""

from __future__ import annotations

import re
import time

import pytest

from trajopt_sat import cli, mission
from trajopt_sat.mission.loop import MissionLimitError, PlanningSettings
from trajopt_sat.mission.setup import mission_scenario

BASE = """\
[mission]
name = "limits"
duration = 2400.0
dt = 10.0
seed = 3

[scenario]
name = "ch3"

[[vehicles]]
start = [30.0, 24.0]
heading = 90.0

[planner]
name = "mpso"
samples_per_hour = 120
targets = 50
options = { particles = 4, iterations = 1, waypoint_every = 3 }

[horizon]
policy = "fixed"
tau = 600.0

[targets]
count = 10
"""

LIMITS = [
    # (replace this, by this, field, line, message)
    ("heading = 90.0", "heading = 90.0\nspeed = 1e6", "vehicles[0].speed", 13,
     r"vehicle 'uav1' at speed 1e\+06 m/s .* to turn back inside the region, more than its smaller side \(111120 m\)"),
    ("heading = 90.0", "heading = 90.0\nspeed = 1000.0", "vehicles[0].speed", 13,
     r"one step of 30 s, 30000 m\) = 117296 m to turn back inside the region"),  # the planning grid's step
    ("heading = 90.0", "heading = 90.0\nturn_rate = 1e-6", "vehicles[0].turn_rate", 13,
     "use a higher turn rate or a slower speed"),
    ("heading = 90.0", "heading = 90.0\naltitude = -5.0", "vehicles[0].altitude", 13,
     r"altitude -5 m is not above the terrain \(altitudes 855.878 m to 2833.12 m above sea level\)"),
    ("heading = 90.0", "heading = 90.0\naltitude = 1e300", "vehicles[0].altitude", 13,
     r"measurement noise from altitude 1e\+300 m .* at most 1e\+06 m"),
    ("[horizon]", "[sensor]\nsigma0 = 1e300\n[horizon]", "sensor", 20, "measurement noise"),
    ("heading = 90.0", "heading = 90.0\naltitude = inf", "vehicles[0].altitude", 13, "must be finite, got inf"),
    ("duration = 2400.0", "duration = 1e9", "mission.duration", 3,
     r"the mission grid would have 1e\+08 samples .* at most 1,000,000"),
    ("duration = 2400.0", "duration = 1e300", "mission.duration", 3, "at most 1,000,000"),
    ("dt = 10.0", "dt = 1e-300", "mission.duration", 3, "at most 1,000,000"),  # was: OverflowError
    ("samples_per_hour = 120", "samples_per_hour = 1e-300", "planner.samples_per_hour", 16, "whole multiple"),
    ("count = 10", "count = 1000000000", "targets.count", 25,
     r"simulating 1,000,000,000 true targets over 241 samples needs about 2.2 TB of memory"),
    ("count = 10", "mean = 1e12", "targets.mean", 25, "true targets over 241 samples needs about"),
    ("targets = 50", "targets = 1000000000", "planner.targets", 17,
     r"planning with 3 sets of 1,000,000,000 targets \(plus track copies\) over 82 planning samples"),
    ("particles = 4", "particles = 1000000000", "planner.options.particles", 18,
     r"planning with 'mpso' and particles = 1,000,000,000 over 82 planning samples of 2 UAVs needs about"),
    ("[horizon]", "[sensor]\nsigma_slope = 1e4\n[horizon]", "sensor", 20, "measurement noise"),
]


@pytest.mark.parametrize("old,new,fieldname,line,message", LIMITS)
def test_mission_check_refuses_what_run_would_fail_on(tmp_path, capsys, monkeypatch, old, new, fieldname, line,
                                                       message):
    monkeypatch.setenv("TRAJOPT_SAT_MAX_MEMORY", "8e9")
    assert old in BASE
    f = tmp_path / "m.toml"
    f.write_text(BASE.replace(old, new, 1))
    t0 = time.perf_counter()
    assert cli.main(["mission", "check", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"trajopt-sat: error: {f}:{line}: {fieldname}: "), err
    assert re.search(message, err), err
    out = tmp_path / "out"
    assert cli.main(["mission", "run", str(f), "--out", str(out)]) == 2
    assert f"{f}:{line}: {fieldname}:" in capsys.readouterr().err
    assert not out.exists()
    assert time.perf_counter() - t0 < 30.0


def test_the_base_file_runs(tmp_path):
    f = tmp_path / "m.toml"
    f.write_text(BASE)
    res = mission.run_mission(mission.load_mission(f))
    assert res.metrics["flyable"]


def test_python_missions_have_the_same_limits(tmp_path, monkeypatch):
    monkeypatch.setenv("TRAJOPT_SAT_MAX_MEMORY", "8e9")
    f = tmp_path / "m.toml"
    f.write_text(BASE)
    sc = mission_scenario(mission.load_mission(f))
    with pytest.raises(MissionLimitError, match="simulating 1,000,000,000 true targets") as e:
        mission.run_mission(sc, "ladder", "greedy", targets=10**9)
    assert e.value.field == "targets.count"
    with pytest.raises(MissionLimitError, match="planning with 3 sets of 1,000,000,000 targets"):
        mission.run_mission(sc, "ladder", "greedy", targets=3, planning=PlanningSettings(targets=10**9))
    long = sc.replace(duration=1e8, dt=10.0)
    with pytest.raises(MissionLimitError, match=r"the mission grid has 10,000,001 samples") as e:
        mission.run_mission(long, "ladder", "greedy", targets=3)
    assert e.value.field == "mission.duration"


@pytest.mark.parametrize("changes,match", [
    ({"mission": {"duration": None}}, "mission.duration cannot be None"),  # was: TypeError deep in the run
    ({"planner": {"targets": "many"}}, "planner.targets must be an integer like 50, got str 'many'"),
    ({"planner": {"targets": 1.5}}, "planner.targets must be an integer like 50, got float 1.5"),
    ({"mission": {"dt": float("nan")}}, "mission.dt must be a number like 10.0, got float nan"),
    ({"scenario": {"keep_threats": "yes"}}, "scenario.keep_threats must be true or false"),
])
def test_replace_keeps_each_field_s_kind(tmp_path, changes, match):
    f = tmp_path / "m.toml"
    f.write_text(BASE)
    spec = mission.load_mission(f)
    with pytest.raises(ValueError, match=re.escape(match)):
        spec.replace(**changes)
    spec.replace(horizon={"tau": 900.0}, targets={"count": 4})
