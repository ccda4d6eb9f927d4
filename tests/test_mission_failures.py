"""Missions that fail gracefully: a planner error is logged and flown around, states near the edge stay safe."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from trajopt_sat import cli
from trajopt_sat.paths import check_path, check_plan
from trajopt_sat.planning import Planner, get_planner, register, unregister
from trajopt_sat.scenario import get_scenario
from trajopt_sat.steering import loiter, loiter_direction
from trajopt_sat.vehicles import Vehicle

#: the vehicle of the report: turn radius 164 m, 600 m a step on the 30 s planning grid
SPEED, RADIUS, DT = 20.0, 164.0, 30.0


def _uav(start, heading) -> Vehicle:
    altitude = get_scenario("park").vehicles[0].altitude  # above the park's terrain
    return Vehicle("uav2", SPEED, SPEED / RADIUS, altitude, tuple(start), float(heading))


def _park_with(vehicles, hours: float = 1.0):
    sc = get_scenario("park").with_rate(3600.0 / DT)
    return sc.replace(vehicles=tuple(vehicles), duration=hours * 3600.0)


def test_a_dead_state_reproduces_the_ladder_failure():
    """100 m from the edge heading straight at it, after a 600 m step inside: every arc leaves the region."""
    from solvers.patterns import ladder_plan

    sc = _park_with([_uav((30_000.0, 100.0), -math.pi / 2)])
    with pytest.raises(ValueError, match=r"vehicle 'uav2' cannot stay inside the region at step 1 .*"
                                         r"turn radius 164 m and step 600 m"):
        ladder_plan(sc)
    assert loiter_direction(30_000.0, 100.0, -math.pi / 2, RADIUS, sc.bounds) == 0  # not a safe state


def _near_edge_states(rng, bounds, n):
    """Safe states within 3 turn radii of an edge or a corner of ``bounds``, any heading."""
    xmin, xmax, ymin, ymax = bounds
    out = []
    while len(out) < n:
        x = rng.uniform(xmin, xmin + 3 * RADIUS) if rng.random() < 0.5 else rng.uniform(xmin, xmax)
        y = rng.uniform(ymin, ymin + 3 * RADIUS)
        psi = rng.uniform(-math.pi, math.pi)
        if loiter_direction(x, y, psi, RADIUS, bounds):
            out.append((x, y, psi))
    return out


def test_ladder_and_loiter_from_safe_states_near_the_edge_are_flyable_and_inside():
    from solvers.patterns import ladder_plan

    bounds = get_scenario("park").bounds
    for x, y, psi in _near_edge_states(np.random.default_rng(7), bounds, 40):
        v = _uav((x, y), psi)
        sc = _park_with([v], hours=0.5)
        plan = ladder_plan(sc)
        assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok, (x, y, psi)
        p = loiter(v, 40, DT, bounds)
        assert check_path(p, v, bounds, tol=1e-6).ok, (x, y, psi)
        # the loiter stays on one circle: every one of its states is safe again
        assert all(loiter_direction(*p.positions[k], p.headings[k], RADIUS, bounds) for k in range(40))


def test_a_window_ending_in_an_unsafe_state_is_cut_back():
    from trajopt_sat.mission.fallback import safe_window_end
    from trajopt_sat.paths import Path

    # straight south at 20 m/s, 600 m a step, from y = 3100 m: at step 5 100 m from the edge (dead)
    t = DT * np.arange(6)
    pos = np.stack([np.full(6, 30_000.0), 3100.0 - 600.0 * np.arange(6)], axis=1)
    head = np.full(6, -math.pi / 2)
    v = _uav(pos[0], head[0])
    bounds = get_scenario("park").bounds
    assert check_path(Path(t, pos, head), v, bounds).ok
    j = safe_window_end(pos[None], head[None], (v,), bounds, 5)
    # heading south, both loiter circles are centred at the UAV's y: inside from y >= R on, so at 700 m, not 100 m
    assert j == 4 and pos[j, 1] == pytest.approx(700.0)
    assert loiter_direction(*pos[j], head[j], RADIUS, bounds) != 0


@dataclass(frozen=True)
class _NoOptions:
    pass


class FailsSecond(Planner):
    """The ladder in the first window, an error in the second, the ladder again after."""

    name = "test-fails-second"
    is_pattern = True
    Options = _NoOptions

    def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
        self.calls = getattr(self, "calls", 0) + 1
        if self.calls == 2:
            raise RuntimeError("the planner broke in window 2")
        return get_planner("ladder").plan(problem)


MISSION = """\
[mission]
name = "fails"
duration = 1800.0
dt = 30.0
seed = 1
length_unit = "m"

[scenario]
name = "park"

[planner]
name = "test-fails-second"
targets = 50

[horizon]
policy = "fixed"
tau = 600.0

[targets]
count = 3
"""


@pytest.fixture
def fails_second():
    register(FailsSecond)
    yield FailsSecond
    unregister(FailsSecond.name)


def test_a_planner_raising_in_the_second_window_is_logged_and_the_mission_goes_on(fails_second):
    from trajopt_sat.mission import run_mission

    sc = get_scenario("park", samples_per_hour=120.0, duration_h=0.5)
    res = run_mission(sc, FailsSecond(), "fixed", targets=3, seed=1)
    errors = [e for e in res.log if e["type"] == "planner_error"]
    assert len(errors) == 1 and res.metrics["errors"] == 1
    e = errors[0]
    assert e["index"] == 1 and e["error"] == "RuntimeError" and e["message"] == "the planner broke in window 2"
    assert e["fallback"] in ("current_plan", "ladder", "loiter")
    replans = [r for r in res.log if r["type"] == "replan"]
    assert [r["status"] for r in replans[:3]] == ["success", "solver_error", "success"]
    assert res.log[-1]["type"] == "end" and res.log[-1]["step"] == sc.n_steps - 1
    assert check_plan(res.flown, sc.vehicles, sc.bounds, tol=1e-6).ok


def test_mission_run_with_a_planner_error_writes_its_outputs_and_exits_3(fails_second, tmp_path, capsys):
    f = tmp_path / "m.toml"
    f.write_text(MISSION)
    out = tmp_path / "run"
    assert cli.main(["mission", "run", str(f), "--out", str(out)]) == 3
    err = capsys.readouterr().err
    assert "1 planner error(s)" in err and "the planner broke in window 2" in err
    for name in ("events.jsonl", "flown_plan.json", "tracks.json", "metrics.json", "map.png", "phi.png"):
        assert (out / name).is_file(), name
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    bad = [e for e in events if e["type"] == "planner_error"]
    assert len(bad) == 1 and bad[0]["error"] == "RuntimeError" and "window 2" in bad[0]["message"]
    assert events[-1]["type"] == "end"
    assert json.loads((out / "metrics.json").read_text())["errors"] == 1


def test_mission_run_exit_codes_are_in_the_help(capsys):
    with pytest.raises(SystemExit):
        cli.main(["mission", "run", "--help"])
    text = capsys.readouterr().out
    assert "0  the mission ran" in text and "2  bad input" in text and "3  the run finished with errors" in text


def test_a_bad_mission_file_still_exits_2(tmp_path, capsys):
    f = tmp_path / "m.toml"
    f.write_text(MISSION.replace('policy = "fixed"', 'policy = "sometimes"'))
    assert cli.main(["mission", "run", str(f), "--out", str(tmp_path / "run")]) == 2
    assert "trajopt-sat: error:" in capsys.readouterr().err and not (tmp_path / "run").exists()


def test_a_run_that_stops_on_an_error_still_writes_its_events_and_exits_3(tmp_path, capsys, monkeypatch):
    from trajopt_sat.mission import loop

    def broken(self, wall):
        raise RuntimeError("scoring the flown paths failed")

    monkeypatch.setattr(loop._Run, "finish", broken)
    f = tmp_path / "m.toml"
    f.write_text(MISSION.replace('name = "test-fails-second"', 'name = "ladder"'))
    out = tmp_path / "run"
    assert cli.main(["mission", "run", str(f), "--out", str(out)]) == 3
    assert "the mission stopped: RuntimeError: scoring the flown paths failed" in capsys.readouterr().err
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert events[0]["type"] == "start" and any(e["type"] == "replan" for e in events)
    assert events[-1] == {**events[-1], "type": "error", "error": "RuntimeError",
                          "message": "scoring the flown paths failed"}
