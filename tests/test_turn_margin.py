"""The planners' turn margin: every planner plans with (1 - turn_margin) x the turn-rate limit through
Planner.plan, check_plan still checks the true limit, and a warm start at the full rate is re-flown."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajopt_sat import units
from trajopt_sat.paths import Plan, check_plan
from trajopt_sat.planning import PlanningProblem, _within_planning_limit, get_planner
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.vehicles import DEFAULT_TURN_MARGIN


def _peak(plan, vehicles):
    return max(float(np.abs(np.diff(p.headings)).max()) / p.dt / v.max_turn_rate for p, v in zip(plan.paths, vehicles))


def test_planning_view():
    sc = builtin_scenario("park", samples_per_hour=120)
    assert sc.turn_margin == DEFAULT_TURN_MARGIN == 0.1
    view = sc.for_planning()
    np.testing.assert_allclose(view.team.turn_rates, 0.9 * sc.team.turn_rates)
    assert view.turn_margin == 0.0 and view.for_planning() is view and sc.for_planning() is view
    np.testing.assert_array_equal(view.team.speeds, sc.team.speeds)
    none = sc.replace(turn_margin=0.0)
    assert none.for_planning() is none
    for bad in (1.0, -0.1, "0.1", True):
        with pytest.raises(ValueError, match="turn_margin must be a fraction in \\[0, 1\\)"):
            sc.replace(turn_margin=bad)


@pytest.mark.parametrize("name, options", [("ladder", {}), ("trail", {}), ("mpso", {"particles": 4, "iterations": 1})])
def test_planners_keep_the_margin(name, options):
    sc = builtin_scenario("park", samples_per_hour=120).replace(duration=40 * units.MIN)
    pr = PlanningProblem.sample(sc, n_targets=50, n_guide=1, n_score=1, seed=3)
    plan = get_planner(name, **options).plan(pr, rng=0).plan
    assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok  # the true limit
    assert _peak(plan, sc.vehicles) <= 0.9 * (1 + 1e-6)  # planned within the planning limit
    free = sc.replace(turn_margin=0.0)
    pr0 = PlanningProblem(free, pr.guide_sets, pr.score_sets, pr.objective, pr.seed)
    plan0 = get_planner(name, **options).plan(pr0, rng=0).plan
    assert check_plan(plan0, free.vehicles, free.bounds, tol=1e-6).ok


def test_a_warm_start_at_the_full_rate_is_reflown_within_the_planning_limit():
    sc = builtin_scenario("park", samples_per_hour=120).replace(duration=40 * units.MIN)
    K = sc.n_steps
    rate = sc.team.turn_rates  # a full-rate turn, then straight
    H = sc.team.headings[:, None] + np.minimum(np.arange(K), 10)[None, :] * (rate * sc.dt)[:, None]
    warm = Plan.from_headings(sc.vehicles, H, sc.dt)
    assert check_plan(warm, sc.vehicles, sc.bounds, tol=1e-6).ok
    view = sc.for_planning()
    assert not check_plan(warm, view.vehicles, view.bounds, tol=1e-6).ok
    again = _within_planning_limit(warm, view)
    assert check_plan(again, view.vehicles, view.bounds, tol=1e-6).ok
    # through its samples: it ends near where the warm start ends (within a turn radius)
    assert np.hypot(*(again.positions[:, -1] - warm.positions[:, -1]).T).max() < 2 * max(
        v.turn_radius for v in view.vehicles)
    ok = Plan.from_headings(view.vehicles, np.repeat(view.team.headings[:, None], K, axis=1), view.dt)
    assert _within_planning_limit(ok, view) is ok
    assert math.isclose(_peak(again, sc.vehicles), 0.9, rel_tol=1e-6) or _peak(again, sc.vehicles) < 0.9
