"""The time-expanded flow model: brute force vs MILP vs relaxations on a tiny world, back ends agree,
the bound holds over flyable plans, the planner returns a flyable plan."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.flow import (MOVES, FlowPlanner, cdp_path_bound, flow_grid, flow_model, milp_paths, path_value,
                          prior_units, sample_units)
from trajopt_sat.evaluation import CDP_OBJECTIVE, score_batch
from trajopt_sat.planning import Budget, PlanningProblem, register, unregister
from trajopt_sat.scenario import Scenario, Threat
from trajopt_sat.sensors import DiskSensor
from trajopt_sat.targets import STATIONARY, Prior
from trajopt_sat.paths import check_plan
from trajopt_sat.vehicles import Vehicle
from trajopt_sat.world import World


def tiny(n: int = 7, periods: int = 4, seed: int = 3, threats=()) -> Scenario:
    rng = np.random.default_rng(seed)
    terr = np.where(rng.random((n, n)) < 0.3, 2, 5)  # forest (rich) / open
    world = World.from_arrays(terr, np.zeros((n, n)), 1000.0, name="tiny")
    veh = (Vehicle(name="a", speed=10.0, max_turn_rate=1.0, altitude=100.0, start=(1500.0, 1500.0), heading=0.0),)
    return Scenario("tiny", world, veh, DiskSensor(radius=100.0, period=20.0), Prior({"forest": 0.8, "open": 0.2}),
                    STATIONARY, duration=100.0 * periods, dt=20.0, threats=tuple(threats))


def all_paths(grid, model):
    """Every cell path of the network from the start (free end), by depth-first search."""
    P = grid.n_periods
    out = []

    def walk(prefix):
        out.append(prefix)
        if len(prefix) == P + 1:
            return
        i, j = divmod(prefix[-1], grid.nx)
        for di, dj in MOVES:
            c = (i + di) * grid.nx + j + dj
            if 0 <= i + di < grid.ny and 0 <= j + dj < grid.nx and grid.present[len(prefix), c]:
                walk(prefix + [c])

    walk([int(grid.starts[0])])
    best = -1.0
    for p in out:
        cells = np.full(P + 1, -1)
        cells[:len(p)] = p
        best = max(best, path_value(model, [cells]))
    return best, len(out)


def test_tiny_world_brute_force_milp_and_relaxations():
    sc = tiny()
    g = flow_grid(sc)
    assert (g.nx, g.ny, g.n_periods) == (7, 7, 4) and g.period == pytest.approx(100.0)
    m = flow_model(g, prior_units(sc, g))
    exact, n_paths = all_paths(g, m)
    assert n_paths > 1000
    paths, val, bnd, gap, msg = milp_paths(m)
    assert val == pytest.approx(exact, abs=1e-9)
    assert path_value(m, paths) == pytest.approx(exact, abs=1e-9)
    clar = cdp_path_bound(sc, model=m, method="cvxpy", solver="CLARABEL")
    scs = cdp_path_bound(sc, model=m, method="cvxpy", solver="SCS", eps_abs=1e-9, eps_rel=1e-9, max_iters=100_000)
    lag = cdp_path_bound(sc, model=m, iterations=100)
    assert clar.status == "optimal"
    assert clar.value >= exact - 1e-7 and lag.value >= exact - 1e-9
    assert abs(clar.value - scs.value) < 1e-4
    # the relaxation is informative here (not the trivial 1), and the entry form is no looser
    assert clar.value < 1 - 1e-3
    assert lag.value <= clar.value + 1e-6


def test_threat_cells_are_absent_and_paths_avoid_them():
    th = Threat((3500.0, 3500.0), radius=1500.0, appears_at=0.0)
    sc = tiny(threats=(th,))
    g = flow_grid(sc)
    centre = 3 * g.nx + 3
    assert not g.present[:, centre].any()  # the cell is entirely inside the kill disk
    m = flow_model(g, prior_units(sc, g))
    paths, val, *_ = milp_paths(m)
    assert centre not in set(paths[0].tolist())
    exact, _ = all_paths(g, m)
    assert val == pytest.approx(exact, abs=1e-9)


def test_period_longer_than_a_cell_is_refused():
    sc = tiny()
    with pytest.raises(ValueError, match="too long"):
        flow_grid(sc, period=101.0)


def test_sample_bound_holds_over_random_flyable_plans_of_the_tiny_world():
    """The sample bound (certain detection) is >= the evaluator's CDP of that sample for every flyable plan."""
    sc = tiny(periods=5)
    ts = sc.sample_targets(200, np.random.default_rng(0))
    g = flow_grid(sc)
    m = flow_model(g, sample_units(sc, g, ts))
    bound = cdp_path_bound(sc, model=m, iterations=30).value
    paths, val, *_ = milp_paths(m)
    assert bound >= val - 1e-9
    rng = np.random.default_rng(1)
    from solvers.waypoints import repair_geometric

    wps = rng.uniform(0, 7000, size=(64, 1, 5, 2))
    P, _ = repair_geometric(sc, wps, np.arange(1, 6) * 5)
    cdp = score_batch(P, sc, ts, objective=CDP_OBJECTIVE, information=False).cdp
    assert cdp.max() > 0
    assert np.all(cdp <= val + 1e-12)  # the MILP optimum of the cell model bounds every flyable plan too


def test_flow_planner_returns_a_flyable_plan_with_its_gap():
    register(FlowPlanner)
    try:
        sc = tiny(n=7, periods=5)
        pr = PlanningProblem.sample(sc, n_targets=200, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=0)
        for method in ("lagrangian", "milp"):
            res = FlowPlanner(method=method, iterations=5).plan(pr, rng=0, budget=Budget(seconds=20))
            assert check_plan(res.plan, sc.vehicles, sc.bounds).ok
            assert 0 < res.score <= 1
            ex = res.stats.extra
            assert ex["gap"] >= -1e-9 and ex["model_value"] <= ex["model_bound"] + 1e-9
    finally:
        unregister("flow")


def test_flow_planner_option_errors_name_the_option():
    with pytest.raises(ValueError, match="method"):
        FlowPlanner(method="simplex")
    with pytest.raises(ValueError, match="refine_iter"):
        FlowPlanner(refine_iter=-1)
    with pytest.raises(ValueError, match="cell"):
        FlowPlanner(cell=0.0)


def far_world() -> Scenario:
    """The rich forest in the far corner: reaching it costs a third of the flight."""
    n = 7
    terr = np.full((n, n), 5)
    terr[4:, 4:] = 2
    world = World.from_arrays(terr, np.zeros((n, n)), 1000.0, name="far")
    veh = (Vehicle(name="a", speed=10.0, max_turn_rate=1.0, altitude=100.0, start=(1500.0, 1500.0), heading=0.0),)
    return Scenario("far", world, veh, DiskSensor(radius=150.0, period=20.0), Prior({"forest": 0.9, "open": 0.1}),
                    STATIONARY, duration=600.0, dt=20.0)


def test_effort_path_bound_is_the_effort_bound_when_motion_is_free_and_below_it_otherwise():
    from solvers.bounds import cdp_upper_bound

    sc = tiny(periods=8)  # forest next to the start: the budgets sum to the knapsack's flight length
    e = cdp_path_bound(sc, method="effort")
    assert e.status == "optimal" and e.report["increments"]
    assert e.value == pytest.approx(cdp_upper_bound(sc, pd="certain").value, abs=1e-7)
    far = far_world()
    e = cdp_path_bound(far, method="effort")
    ub = cdp_upper_bound(far, pd="certain").value
    assert e.value < ub - 0.03
    # never below a flyable plan's CDP (the model is exact here: mass uniform in cells, certain detection)
    ts = far.sample_targets(40_000, np.random.default_rng(5))
    from solvers.waypoints import repair_geometric

    rng = np.random.default_rng(2)
    wps = rng.uniform(0, 7000, size=(48, 1, 6, 2))
    wps[0, 0] = np.linspace([2500.0, 2500.0], [6500.0, 6500.0], 6)  # straight to the forest, then on
    wps[1, 0] = [[4500, 4500], [6500, 4500], [6500, 6500], [4500, 6500], [4500, 5500], [6000, 5500]]
    P, _ = repair_geometric(far, wps, np.arange(1, 7) * 5)
    cdp = score_batch(P, far, ts, objective=CDP_OBJECTIVE, information=False).cdp
    se = np.sqrt(cdp * (1 - cdp) / ts.n)
    assert cdp.max() > 0.4 * e.value
    assert np.all(cdp <= e.value + 4 * se + 1e-12)
    with pytest.raises(ValueError, match="effort"):
        cdp_path_bound(far, method="effort", targets=ts)
