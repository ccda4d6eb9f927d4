"""Trail following: the graph, flyable plans, better than a ladder on the park."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from trajopt_sat.planning import PlanningProblem, get_planner
from solvers.trail import trail_graph, trail_plan
from trajopt_sat.evaluation import CDP_OBJECTIVE
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import check_plan
from trajopt_sat.world import World


@pytest.fixture(scope="module")
def park():
    return builtin_scenario("park").with_rate(120)


def test_graph_connected_and_mass(park) -> None:
    g = trail_graph(park)
    n = len(g.nodes)
    adj = coo_matrix((np.ones(len(g.edges)), (g.edges[:, 0], g.edges[:, 1])), shape=(n, n))
    assert connected_components(adj, directed=False)[0] == 1  # the park's trails are one network
    # trail share (85 %) plus campsite mass next to the trails, never more than the whole prior
    assert 0.85 - 1e-9 <= g.mass.sum() <= 1.0 + 1e-9
    assert np.all(park.world.contains(g.nodes))


def test_no_trails_is_an_error(park) -> None:
    w = park.world
    bare = World(w.terrain, w.altitude, w.cell_size, roads=(), name="bare")
    with pytest.raises(ValueError, match="no trails"):
        trail_graph(park.replace(world=bare))


def test_trail_plan_flyable_and_beats_ladder(park) -> None:
    problem = PlanningProblem.sample(park, n_targets=400, n_guide=1, n_score=2, objective=CDP_OBJECTIVE, seed=8)
    res = get_planner("trail", restarts=2).plan(problem, rng=1)
    assert check_plan(res.plan, park.vehicles, park.bounds).ok
    ladder = get_planner("ladder").plan(problem)
    assert res.score > ladder.score + 0.1
    assert list(res.history) == sorted(res.history)
    again = get_planner("trail", restarts=2).plan(problem, rng=1)
    assert np.array_equal(again.plan.positions, res.plan.positions)


def test_trail_plan_on_ch3_roads() -> None:
    sc = builtin_scenario("ch3").with_rate(120)
    plan = trail_plan(sc, sweep_fraction=0.8)
    assert check_plan(plan, sc.vehicles, sc.bounds).ok


def test_bad_options() -> None:
    with pytest.raises(ValueError, match="sweep_fractions"):
        get_planner("trail", sweep_fractions=(0.5, -1.0))
    with pytest.raises(ValueError, match="restarts"):
        get_planner("trail", restarts=-1)
