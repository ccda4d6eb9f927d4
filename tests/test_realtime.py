"""Planning latency in the mission loop: the team flies the current plan while a replan is computed."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pytest

from trajopt_sat import mission
from trajopt_sat.mission.latency import Latency, steps_for
from trajopt_sat.mission.loop import PlanningSettings, run_mission
from trajopt_sat.paths import Plan, check_plan
from trajopt_sat.planning import Planner, Status
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.steering import follow_route


class SleepyPlanner(Planner):
    """Sleeps, then flies each UAV toward a random point of the map (a different plan every call)."""

    name = "sleepy"
    iteration_unit = None

    @dataclass(frozen=True)
    class Options:
        sleep: float = 0.02  # s

    def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
        time.sleep(self.options.sleep)
        sc, rng = problem.scenario, np.random.default_rng(rng)
        x0, x1, y0, y1 = sc.bounds
        paths = []
        for v in sc.vehicles:
            goal = rng.uniform([x0 + 0.2 * (x1 - x0), y0 + 0.2 * (y1 - y0)], [x1 - 0.2 * (x1 - x0), y1 - 0.2 * (y1 - y0)])
            paths.append(follow_route(v, goal[None], sc.n_steps, sc.dt, sc.bounds, start=v.start, heading=v.heading))
        plan = Plan(tuple(paths), tuple(v.name for v in sc.vehicles))
        return self._finish(self.name, problem, plan, Status.SUCCESS, [], termination.t0, 0, 1)


def _mission(latency, *, budget=60.0, sleep=0.02, scale=1.0, seed=2, duration_h=0.75, tau=600.0):
    sc = builtin_scenario("ch3", duration_h=duration_h)
    return run_mission(sc, SleepyPlanner(sleep=sleep), mission.policies.FixedHorizon(tau=tau), target_mean=15.0,
                       seed=seed, planning=PlanningSettings(samples_per_hour=120, targets=60, budget=budget),
                       latency=latency, latency_scale=scale)


def _replans(res):
    return [e for e in res.log if e["type"] == "replan"]


def test_budget_latency_flies_the_old_plan_until_the_switch():
    res = _mission("budget", budget=60.0)
    dt = res.scenario.dt
    reps = _replans(res)
    assert len(reps) >= 4
    segs = res.segments
    assert len(segs) == len(reps)
    flown = res.flown.positions
    heads = res.flown.headings
    for i, e in enumerate(reps[1:], start=1):
        k = e["step"]
        assert e["latency"] == pytest.approx(60.0)
        assert e["compute_start"] == pytest.approx(res.scenario.times[k])
        assert e["compute_end"] == pytest.approx(res.scenario.times[k] + 60.0)
        ks = e["switch_step"]
        assert ks == k + steps_for(60.0, dt) == k + 6
        assert e["switch_t"] == pytest.approx(res.scenario.times[ks])
        # until the switch the team flies the previous plan, exactly
        k_prev, alive, prev = segs[i - 1]
        assert segs[i][0] == ks
        for r, u in enumerate(alive):
            np.testing.assert_array_equal(flown[u, k:ks + 1], prev[r, k - k_prev:ks - k_prev + 1])
            # continuous at the switch: the new plan starts where the old one is
            np.testing.assert_allclose(segs[i][2][r, 0], prev[r, ks - k_prev], atol=1e-9)
    assert check_plan(res.flown, res.scenario.vehicles, res.scenario.bounds).ok
    # headings continuous (no jump larger than a step's turn)
    dmax = res.scenario.vehicles[0].max_turn_rate * dt
    assert np.all(np.abs(np.diff(heads, axis=1)) <= dmax + 1e-6)


def test_window_end_replans_start_a_latency_early():
    res = _mission("budget", budget=60.0, tau=600.0)
    reps = _replans(res)
    ends = [e for e in res.log if e["type"] == "window_end"]
    assert ends, "a fixed 10-minute window in a 45-minute mission ends"
    for e in ends:
        assert e["window_ends"] == pytest.approx(e["t"] + 60.0)
    later = [r for r in reps if r["reason"] == "window_end"]
    assert later and all(r["switch_t"] == pytest.approx(r["t"] + 60.0) for r in later)


def test_no_latency_switches_at_the_trigger():
    res = _mission("none", budget=None)
    for e in _replans(res):
        assert e["latency"] == 0.0 and e["switch_step"] == e["step"] and not e["late"]


def test_a_replan_never_returns_a_worse_plan_than_flying_on():
    res = _mission("budget", budget=30.0, seed=5)
    reps = _replans(res)[1:]
    assert reps and all(e["score_current"] is not None for e in reps)
    for e in reps:
        assert e["score"] == max(e["score_new"], e["score_current"])
        assert e["kept"] == ("current" if e["score_current"] > e["score_new"] else "new")


def test_measured_latency_charges_scaled_wall_time_and_joins_late_plans():
    res = _mission("measured", budget=None, sleep=0.05, scale=1000.0, duration_h=0.5)
    reps = _replans(res)[1:]
    assert reps
    for e in reps:
        assert e["latency"] >= 50.0 - 1e-6  # 0.05 s of sleep x 1000
        assert e["latency"] >= e["wall_time"] * 1000.0 - 1e-6
        assert e["switch_step"] - e["step"] == steps_for(e["latency"], res.scenario.dt)
    assert reps[0]["late"]  # the first estimate is the start's zero latency
    assert check_plan(res.flown, res.scenario.vehicles, res.scenario.bounds).ok


@pytest.mark.parametrize("value, message", [("soon", "latency must be one of"), (-1.0, "latency must be"),
                                            ("budget", "give the planner a budget")])
def test_bad_latency(value, message):
    with pytest.raises(ValueError, match=message):
        Latency.parse(value, budget=None)


SHORT_CH3 = """\
[mission]
name = "short"
duration = 1200.0
dt = 10.0

[scenario]
name = "ch3"

[planner]
name = "mpso"
samples_per_hour = 120
targets = 120
options = { particles = 4, iterations = 1 }

[horizon]
policy = "fixed"
tau = 600.0

[targets]
mean = 20.0
"""


def test_mission_file_latency_and_budget(tmp_path):
    text = SHORT_CH3.replace('name = "short"', 'name = "short"\nlatency = "budget"').replace(
        'targets = 120', 'targets = 120\nbudget = 20')
    f = tmp_path / "m.toml"
    f.write_text(text)
    spec = mission.load_mission(f)
    assert spec.mission.latency == "budget" and spec.planner.budget == 20.0
    f.write_text(SHORT_CH3.replace('name = "short"', 'name = "short"\nlatency = "budget"'))
    with pytest.raises(mission.MissionFileError, match=r"mission\.latency.*budget"):
        mission.load_mission(f)
    f.write_text(SHORT_CH3.replace('name = "short"', 'name = "short"\nlatency = 45'))
    assert mission.load_mission(f).mission.latency == 45.0


def test_mission_check_estimates_planning_time_and_refuses_huge_iterations(tmp_path, capsys):
    from trajopt_sat import cli

    f = tmp_path / "m.toml"
    f.write_text(SHORT_CH3)
    assert cli.main(["mission", "check", str(f)]) == 0
    out = capsys.readouterr().out
    assert "planning per replan: about" in out and "timed on the first window" in out
    f.write_text(SHORT_CH3.replace("iterations = 1 }", "iterations = 100000000 }"))
    assert cli.main(["mission", "check", str(f)]) == 2
    err = capsys.readouterr().err
    assert "max_planning" in err and "[planner] budget" in err and "mpso" in err and "extrapolated" in err
    f.write_text(SHORT_CH3.replace("iterations = 1 }", "iterations = 100000000 }").replace(
        "targets = 120", "targets = 120\nbudget = 5"))
    assert cli.main(["mission", "check", str(f)]) == 0
    assert "about 5 s (the planner's budget)" in capsys.readouterr().out


class _Clock:
    """A fake clock: planners advance it by what their work would cost."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class _CostedPlanner(SleepyPlanner):
    """Costs ``fixed`` seconds plus ``per`` per iteration on a fake clock; its options ask for ``iterations``."""

    name = "costed"
    iteration_unit, iteration_units = "iteration", "iterations"
    clock = None

    @dataclass(frozen=True)
    class Options:
        iterations: int = 50
        fixed: float = 1.0
        per: float = 0.25
        sleep: float = 0.0

    def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
        n = termination.iterations(self.options.iterations)
        self.clock.now += self.options.fixed + self.options.per * n
        return super()._plan(problem, rng=rng, warm_start=warm_start, initial=initial, termination=termination,
                             progress=progress)


def test_estimate_extrapolates_the_iterations_the_options_ask_for(monkeypatch):
    """Known answer: fixed + per x N from probes at 1 and n iterations (a fake clock, nothing timed)."""
    from trajopt_sat.mission import estimate
    from trajopt_sat.mission.loop import first_window_problem

    clock = _Clock()
    monkeypatch.setattr(estimate.time, "perf_counter", clock)
    _CostedPlanner.clock = clock
    sc = builtin_scenario("ch3", duration_h=0.5)
    planner = _CostedPlanner(iterations=1000, fixed=2.0, per=0.01)
    problem = first_window_problem(sc, planner, "poisson", target_mean=20.0, seed=1,
                                   planning=PlanningSettings(samples_per_hour=120, targets=50))
    est = estimate.estimate_replan_seconds(planner, problem, min_span=0.25)
    assert est["source"] == "extrapolated" and est["iterations"] == [1000]
    # 1, 2, 4, 8, 16 iterations probed: 10.31 s of probing passes max_probe = 10 s before the 0.25 s span
    assert est["probe_iterations"] == 16
    est = estimate.estimate_replan_seconds(planner, problem, min_span=0.25, max_probe=100.0)
    assert est["probe_iterations"] == 32  # the first doubling whose probe is 0.25 s longer than one iteration's
    assert est["seconds"] == pytest.approx(2.0 + 0.01 * 1000, rel=1e-9)
    est = estimate.estimate_replan_seconds(planner, problem)
    assert est["seconds"] == pytest.approx(2.0 + 0.01 * 1000, rel=1e-9)
    small = _CostedPlanner(iterations=8, fixed=2.0, per=0.5)
    est = estimate.estimate_replan_seconds(small, problem)
    assert est["source"] == "extrapolated" and est["seconds"] == pytest.approx(2.0 + 0.5 * 8)
    est = estimate.estimate_replan_seconds(small, problem, min_span=10.0)  # probes up to all 8: the run itself
    assert est["source"] == "timed" and est["seconds"] == pytest.approx(2.0 + 0.5 * 8)
