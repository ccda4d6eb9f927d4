"""The planning contract (trajopt_sat.planning): budgets, declared abilities, the registry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from trajopt_sat.planning import (Budget, Planner, PlanningProblem, Status, Termination, available_planners,
                                  get_planner, planner_class, register, unregister)
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import check_plan


@pytest.fixture(scope="module")
def park():
    sc = builtin_scenario("park", samples_per_hour=60, duration_h=1.0)
    return PlanningProblem.sample(sc, n_targets=150, n_guide=1, n_score=2, seed=3)


def _flyable(problem, plan) -> bool:
    sc = problem.scenario
    return check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok


@pytest.mark.parametrize("kwargs,field", [({"iterations": -1}, "iterations"), ({"iterations": 1.5}, "iterations"),
                                          ({"evaluations": True}, "evaluations"), ({"seconds": 0}, "seconds"),
                                          ({"seconds": float("nan")}, "seconds"), ({"seconds": "5"}, "seconds")])
def test_budget_rejects_bad_values_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=f"budget {field}"):
        Budget(**kwargs)


def test_termination_counts_and_caps():
    t = Termination(Budget(iterations=4, evaluations=10))
    assert t.iterations(7) == 4 and t.iterations(2) == 2
    assert t.reason() is None and t.remaining_evaluations() == 10
    t.spend(10)
    assert t.reason() is Status.EVALUATION_LIMIT and t.exhausted
    assert Termination().iterations(7) == 7 and Termination().remaining_seconds() == float("inf")


def test_budget_iterations_equal_the_option(park):
    a = get_planner("mpso", particles=6, iterations=2, waypoint_every=4).plan(park, rng=5)
    b = get_planner("mpso", particles=6, iterations=5, waypoint_every=4).plan(park, rng=5, budget=Budget(iterations=2))
    assert np.array_equal(a.plan.positions, b.plan.positions) and a.history == b.history
    assert b.stats.iterations == 2


def test_budget_evaluations_stop_a_swarm(park):
    r = get_planner("pso", particles=6, iterations=50, waypoint_every=4).plan(park, rng=1,
                                                                             budget=Budget(evaluations=40))
    assert r.status is Status.EVALUATION_LIMIT and r.status.ok
    # 12 for the initial swarm on two sets, then >= 6 per iteration: stopped within one iteration of the budget
    assert 40 <= r.stats.evaluations - 1 <= 40 + 6 * 2 + 2
    assert r.stats.iterations < 50 and _flyable(park, r.plan)


@pytest.mark.parametrize("name,opts", [("pso", {"particles": 6, "iterations": 10_000, "waypoint_every": 4}),
                                       ("polish", {"max_evaluations": 10_000, "n_targets": 300})])
def test_budget_seconds_stop_anytime_planners_with_a_flyable_plan(park, name, opts):
    assert planner_class(name).anytime
    r = get_planner(name, **opts).plan(park, rng=2, budget=Budget(seconds=0.5))
    assert r.status is Status.TIME_LIMIT
    assert r.stats.wall_time < 30 and _flyable(park, r.plan)


def test_budget_seconds_stop_the_nlp_refiner(park):
    warm = get_planner("ladder").plan(park).plan
    r = get_planner("nlp-refine", max_iter=5000, rounds=1, max_guide_targets=150).plan(
        park, warm_start=warm, budget=Budget(seconds=3.0))
    assert r.status in (Status.TIME_LIMIT, Status.NOT_IMPROVED)
    assert r.stats.iterations < 5000 and _flyable(park, r.plan)
    assert r.score >= park.score_plan(warm) - 1e-12


def test_abilities_are_enforced(park):
    warm = get_planner("ladder").plan(park).plan
    with pytest.raises(ValueError, match="'ladder' takes no warm start"):
        get_planner("ladder").plan(park, warm_start=warm)
    with pytest.raises(ValueError, match="'nlp-refine' takes no initial swarm"):
        get_planner("nlp-refine").plan(park, initial=np.zeros((2, 2, 3, 2)))
    no_guide = PlanningProblem(park.scenario, (), park.score_sets, park.objective, park.seed)
    with pytest.raises(ValueError, match="'mpso' needs guide target sets"):
        get_planner("mpso", particles=4, iterations=1).plan(no_guide)
    with pytest.raises(TypeError, match="budget must be a Budget"):
        get_planner("ladder").plan(park, budget={"seconds": 3})
    with pytest.raises(ValueError, match="'mpso' is not a pattern planner"):
        get_planner("mpso-nlp", patterns=("ladder", "mpso"))


def test_run_time_registration():
    @dataclass(frozen=True)
    class _Opts:
        pass

    class Hover(Planner):
        name = "test-hover"
        is_pattern = True
        Options = _Opts

        def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
            import time

            plan = get_planner("ladder").plan(problem).plan
            return self._finish(self.name, problem, plan, Status.SUCCESS, [], time.perf_counter(), 0, 0)

    register(Hover)
    try:
        assert "test-hover" in available_planners() and planner_class("test-hover") is Hover
        with pytest.raises(ValueError, match="already registered"):
            register(type("Other", (Hover,), {}))
        # the mpso-nlp accepts a registered pattern as a start
        get_planner("mpso-nlp", patterns=("test-hover",))
    finally:
        unregister("test-hover")
    assert "test-hover" not in available_planners()
    with pytest.raises(ValueError, match="unknown planner 'test-hover'; available: \\["):
        get_planner("test-hover")
