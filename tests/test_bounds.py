"""CDP upper bounds: closed forms vs cvxpy (Clarabel, SCS, ECOS), and bound >= every planner's CDP."""

from __future__ import annotations

import numpy as np
import pytest

from trajopt_sat.planning import PlanningProblem, get_planner
from solvers.bounds import cdp_upper_bound, effort_model, knapsack, water_filling
from trajopt_sat.evaluation import CDP_OBJECTIVE
from trajopt_sat.scenario import builtin_scenario


@pytest.fixture(scope="module")
def park():
    return builtin_scenario("park").with_rate(120)


def test_knapsack_known_answer():
    # values 3, 2, 1 at costs 1, 1, 2; budget 2.5 -> 3 + 2 + 0.25 * 1
    assert knapsack(np.array([3.0, 2.0, 1.0]), np.array([1.0, 1.0, 2.0]), 2.5) == pytest.approx(5.25)
    assert knapsack(np.array([1.0, 1.0]), np.array([1.0, 1.0]), 10.0) == pytest.approx(2.0)


def test_water_filling_known_answer():
    # two equal cells split the effort equally: 2 * 0.5 * (1 - exp(-w z/2))
    v, z = water_filling(np.array([0.5, 0.5]), np.array([1.0, 1.0]), 2.0)
    assert v == pytest.approx(1 - np.exp(-1.0), abs=1e-12)
    np.testing.assert_allclose(z, [1.0, 1.0], atol=1e-9)
    # a cell with too little mass gets nothing: p1 w1 e^{-w1 z1} = mu > p2 w2
    v, z = water_filling(np.array([0.9, 0.1]), np.array([1.0, 1.0]), 1.0)
    assert z[1] == 0.0 and z[0] == pytest.approx(1.0)


@pytest.mark.parametrize("detection", ["definite", "exponential"])
@pytest.mark.parametrize("name", ["park", "ch3"])
def test_closed_form_matches_conic_solvers(name, detection):
    import cvxpy as cp

    sc = builtin_scenario(name).with_rate(120)
    ref = cdp_upper_bound(sc, detection=detection)
    assert 0 < ref.value <= 1 and ref.status == "optimal"
    solvers = ["CLARABEL", "SCS"] + (["ECOS"] if "ECOS" in cp.installed_solvers() else [])
    for s in solvers:
        kw = {"eps": 1e-9} if s == "SCS" else {}
        r = cdp_upper_bound(sc, method="cvxpy", solver=s, detection=detection, **kw)
        if s == "ECOS" and not r.status.startswith("optimal"):
            continue  # ECOS may fail on the large exponential-cone problem; that is its answer, not ours
        assert r.status.startswith("optimal"), (s, r.status)
        assert r.value == pytest.approx(ref.value, abs=1e-4), s


def test_exponential_below_definite_and_monotone_in_length(park):
    a = cdp_upper_bound(park, detection="definite").value
    b = cdp_upper_bound(park, detection="exponential").value
    assert b <= a + 1e-12
    short = park.replace(duration=1800.0)
    assert cdp_upper_bound(short).value < a
    m = effort_model(park)
    assert m.length == pytest.approx(sum(v.speed for v in park.vehicles) * (park.n_steps - 1) * park.dt)


def test_bad_method_and_solver(park):
    with pytest.raises(ValueError, match="simplex"):
        cdp_upper_bound(park, method="simplex")
    with pytest.raises(ValueError, match="NO_SUCH"):
        cdp_upper_bound(park, method="cvxpy", solver="NO_SUCH")
    with pytest.raises(ValueError, match="poisson"):
        cdp_upper_bound(park, detection="poisson")


@pytest.mark.parametrize("name", ["park", "ch3"])
def test_bound_above_every_planner_cdp(name):
    sc = builtin_scenario(name).with_rate(120)
    bound = cdp_upper_bound(sc).value
    pr = PlanningProblem.sample(sc, n_targets=1000, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=11)
    runs = [("ladder", {}), ("ladder-noprior", {}), ("pso", {"particles": 16, "iterations": 2})]
    if name == "park":
        runs.append(("trail", {}))
    for planner, opts in runs:
        for seed in range(2):
            r = get_planner(planner, **opts).plan(pr, rng=seed)
            assert r.score <= bound, (planner, r.score, bound)
