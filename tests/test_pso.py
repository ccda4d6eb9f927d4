"""PSO and modified PSO planners: flyability, determinism, bad input, the shared swarm, the attraction."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from trajopt_sat.planning import PlanningProblem, UnknownOptionError, available_planners, get_planner
from solvers.pso import (attraction_field, attraction_step, initial_swarm, repair_geometric, waypoint_steps)
from trajopt_sat import units
from trajopt_sat.evaluation import CDP_OBJECTIVE
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import check_plan
from trajopt_sat.vehicles import Vehicle

TINY = {
    "ladder": {}, "ladder-noprior": {},
    "trail": {"sweep_fractions": (0.7,), "jump_powers": (2.0,), "restarts": 1},
    "pso": {"particles": 8, "iterations": 2, "waypoint_every": 4},
    "mpso": {"particles": 8, "iterations": 2, "waypoint_every": 4},
}


@pytest.fixture(scope="module")
def park_problem() -> PlanningProblem:
    sc = builtin_scenario("park").with_rate(120).replace(duration=20 * units.MIN)
    return PlanningProblem.sample(sc, n_targets=120, n_guide=2, n_score=2, objective=CDP_OBJECTIVE, seed=3)


@pytest.fixture(scope="module")
def ch3_problem() -> PlanningProblem:
    sc = builtin_scenario("ch3").with_rate(120).replace(duration=20 * units.MIN)
    return PlanningProblem.sample(sc, n_targets=120, n_guide=2, n_score=2, seed=4)


def test_registered() -> None:
    names = available_planners()
    for n in ("pso", "mpso", "trail", "ladder", "ladder-noprior"):
        assert n in names
    for n in ("pso", "mpso"):
        p = get_planner(n, particles=5, iterations=1)
        assert p.options.particles == 5 and p.options.iterations == 1
    assert get_planner("mpso").options.guide and not get_planner("pso").options.guide


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(name=st.sampled_from(sorted(TINY)), seed=st.integers(0, 10_000), which=st.sampled_from(["park", "ch3"]))
def test_every_plan_is_flyable(name, seed, which, park_problem, ch3_problem) -> None:
    problem = park_problem if which == "park" else ch3_problem
    res = get_planner(name, **TINY[name]).plan(problem, rng=seed)
    sc = problem.scenario
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert res.plan.positions.shape == (len(sc.vehicles), sc.n_steps, 2)
    assert res.score == pytest.approx(problem.score_plan(res.plan))


@pytest.mark.parametrize("name", ["pso", "mpso"])
def test_same_seed_same_plan(park_problem, name) -> None:
    a = get_planner(name, **TINY[name]).plan(park_problem, rng=11)
    b = get_planner(name, **TINY[name]).plan(park_problem, rng=11)
    assert np.array_equal(a.plan.positions, b.plan.positions)
    assert np.array_equal(a.plan.headings, b.plan.headings)
    assert a.history == b.history


def test_history_non_decreasing_and_prefix(park_problem) -> None:
    opts = dict(particles=10, iterations=5, waypoint_every=4)
    res = get_planner("mpso", **opts).plan(park_problem, rng=2)
    h = np.array(res.history)
    assert h.size == 6 and np.all(np.diff(h) >= 0)
    assert res.score == pytest.approx(h[-1])
    short = get_planner("mpso", **{**opts, "iterations": 2}).plan(park_problem, rng=2)
    assert short.history == res.history[:3]  # a short run is the prefix of a long one


def test_initial_swarm_shared(park_problem) -> None:
    planning = park_problem.for_planning()  # what the planners plan on (the turn margin kept in reserve)
    sw = initial_swarm(planning, 10, np.random.default_rng(5), waypoint_every=4)
    steps = waypoint_steps(park_problem.scenario.n_steps, 4)
    assert sw.shape == (10, 2, steps.size, 2)
    pos, _ = repair_geometric(planning.scenario, sw, steps)
    best0 = float(park_problem.score_positions(pos).max())
    ra = get_planner("pso", particles=10, iterations=1, waypoint_every=4).plan(park_problem, rng=1, initial=sw)
    rb = get_planner("mpso", particles=10, iterations=1, waypoint_every=4).plan(park_problem, rng=9, initial=sw)
    assert ra.history[0] == rb.history[0] == pytest.approx(best0)
    # the init_seed option draws the same swarm as initial_swarm(default_rng(init_seed))
    rc = get_planner("pso", particles=10, iterations=1, waypoint_every=4, init_seed=5).plan(park_problem, rng=1)
    assert rc.history == ra.history
    with pytest.raises(ValueError, match="initial swarm must have shape"):
        get_planner("pso", particles=10, iterations=1, waypoint_every=6).plan(park_problem, rng=1, initial=sw)


def test_bad_input(park_problem) -> None:
    with pytest.raises(ValueError, match="particles"):
        get_planner("pso", particles=0)
    with pytest.raises(ValueError, match="inertia"):
        get_planner("mpso", inertia=-0.1)
    with pytest.raises(ValueError, match="w_target"):
        get_planner("mpso", w_target=-1.0)
    with pytest.raises(UnknownOptionError, match="particle_count"):
        get_planner("pso", particle_count=3)
    with pytest.raises(ValueError, match="repair"):
        get_planner("pso", repair="magic")
    no_guide = PlanningProblem(park_problem.scenario, (), park_problem.score_sets, CDP_OBJECTIVE)
    with pytest.raises(ValueError, match="guide target sets"):
        get_planner("mpso", **TINY["mpso"]).plan(no_guide, rng=0)
    get_planner("pso", **TINY["pso"]).plan(no_guide, rng=0)  # the plain PSO needs none
    with pytest.raises(ValueError, match="same sample"):
        PlanningProblem(park_problem.scenario, park_problem.score_sets[:1], park_problem.score_sets)


def test_start_outside_map(park_problem) -> None:
    sc = park_problem.scenario
    v = sc.vehicles[0]
    bad = Vehicle(v.name, v.speed, v.max_turn_rate, v.altitude, (-5000.0, 100.0), v.heading)
    with pytest.raises(ValueError, match="heli1.*outside"):
        sc.with_vehicles((bad, sc.vehicles[1]))
    # a scenario that slipped past its own check is refused by the planner too
    broken = sc.replace()
    object.__setattr__(broken, "vehicles", (bad, sc.vehicles[1]))
    prob = PlanningProblem(broken, park_problem.guide_sets, park_problem.score_sets, CDP_OBJECTIVE)
    with pytest.raises(ValueError, match="heli1.*outside"):
        get_planner("mpso", **TINY["mpso"]).plan(prob, rng=0)


def test_attraction_points_to_target() -> None:
    wp = np.array([[[[0.0, 0.0], [1000.0, 0.0]]]])  # (1, 1, 2, 2)
    target = np.array([[[3000.0, 4000.0]], [[1000.0, -2000.0]]])  # (J=2, T=1, 2)
    eps, area = 1000.0, 1e8
    g = attraction_field(wp, target, eps, area)
    for j, (dx, dy) in enumerate([(3000.0, 4000.0), (0.0, -2000.0)]):
        d = np.hypot(dx, dy)
        expect = area / np.pi * np.array([dx, dy]) / d / (d * d + eps * eps)
        np.testing.assert_allclose(g[0, 0, j], expect, rtol=1e-4)
        cos = g[0, 0, j] @ np.array([dx, dy]) / (np.linalg.norm(g[0, 0, j]) * d)
        assert cos == pytest.approx(1.0, abs=1e-6)
    # closer targets pull harder (1/d^2 beyond the softening length)
    near = attraction_field(wp[:, :, :1], np.array([[[5000.0, 0.0]]]), eps, area)
    far = attraction_field(wp[:, :, :1], np.array([[[10000.0, 0.0]]]), eps, area)
    assert near[0, 0, 0, 0] / far[0, 0, 0, 0] == pytest.approx((1e8 + 1e6) / (2.5e7 + 1e6), rel=1e-4)
    # the step is capped
    step = attraction_step(g, np.array([2000.0]), w_target=1e6, cap=0.5)
    np.testing.assert_allclose(np.linalg.norm(step, axis=-1), 1000.0, rtol=1e-9)


def test_nearest_attraction_pulls_only_nearest_waypoint() -> None:
    wp = np.array([[[[0.0, 0.0], [9000.0, 0.0]]]])  # (1, 1, 2, 2)
    target = np.array([[[1000.0, 0.0]], [[1000.0, 0.0]]])  # the same stationary target at both steps
    g_all = attraction_field(wp, target, 500.0, 1e8)
    g_near = attraction_field(wp, target, 500.0, 1e8, nearest=True)
    assert g_all[0, 0, 1, 0] < 0 and g_near[0, 0, 1, 0] == 0.0
    np.testing.assert_allclose(g_near[0, 0, 0], g_all[0, 0, 0], rtol=1e-6)


def test_nlp_repair_hook(park_problem, monkeypatch) -> None:
    empty = types.ModuleType("solvers.nlp")
    monkeypatch.setitem(sys.modules, "solvers.nlp", empty)
    import solvers

    monkeypatch.setattr(solvers, "nlp", empty, raising=False)
    with pytest.raises(ValueError, match="repair_positions"):
        get_planner("pso", repair="nlp", **TINY["pso"]).plan(park_problem, rng=0)
    calls = []

    def fake(scenario, waypoints, wp_steps, *, models=None):
        calls.append(waypoints.shape)
        assert models is not None  # the planner's own model cache
        return repair_geometric(scenario, waypoints, wp_steps)

    monkeypatch.setattr(empty, "repair_positions", fake, raising=False)
    a = get_planner("pso", repair="nlp", **TINY["pso"]).plan(park_problem, rng=0)
    b = get_planner("pso", **TINY["pso"]).plan(park_problem, rng=0)
    assert calls and np.array_equal(a.plan.positions, b.plan.positions)


def test_uncovered_attraction_ignores_targets_the_path_already_sees():
    from solvers.pso import attraction_field

    wps = np.zeros((1, 1, 3, 2))
    wps[0, 0, :, 0] = [0.0, 1000.0, 2000.0]
    # target A sits next to waypoint 1 (covered); target B is 10 km north of waypoint 2 (not covered)
    guide = np.zeros((3, 2, 2))
    guide[:, 0] = (1000.0, 200.0)
    guide[:, 1] = (2000.0, 10_000.0)
    full = attraction_field(wps, guide, 500.0, 1e8)
    unc = attraction_field(wps, guide, 500.0, 1e8, covered_radius=1000.0)
    # with every target: waypoint 1 is pulled hard toward A (north, 200 m away)
    assert full[0, 0, 1, 1] > 10 * abs(unc[0, 0, 1, 1])
    # without the covered target, every waypoint is pulled toward B only (north-east/north)
    assert np.all(unc[0, 0, :, 1] > 0)
    direction = np.arctan2(unc[0, 0, 2, 1], unc[0, 0, 2, 0])
    assert direction == pytest.approx(np.pi / 2, abs=1e-6)
    # a target covered by ANY waypoint of the particle pulls none of them
    only_a = attraction_field(wps, guide[:, :1], 500.0, 1e8, covered_radius=1000.0)
    assert np.all(only_a == 0)


def test_hat_weights_interpolate_and_sum_to_one() -> None:
    from solvers.pso import hat_weights

    steps = np.array([3, 6, 7])
    H = hat_weights(8, steps)
    assert H.shape == (3, 8)
    np.testing.assert_allclose(H.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(H >= 0)
    # the hats of linear interpolation through the knots 0 (the start), 3, 6, 7
    raw = np.array([[0, 1 / 3, 2 / 3, 1, 2 / 3, 1 / 3, 0, 0],
                    [0, 0, 0, 0, 1 / 3, 2 / 3, 1, 0],
                    [0, 0, 0, 0, 0, 0, 0, 1]])
    np.testing.assert_allclose(H, raw / raw.sum(axis=1, keepdims=True), rtol=1e-12)
    # with the start's own hat they are a partition of unity
    start = np.array([1, 2 / 3, 1 / 3, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(raw.sum(axis=0) + start, 1.0, rtol=1e-12)
    assert np.all(H[:, 0] == 0)  # the start is fixed: no waypoint moves it
    assert H[0, 7] == 0 and H[1, 2] == 0  # local support


def _path_field_brute(pos, guide, eps, area, steps, footprint, window):
    """Loop reference of path_attraction_field (stride 1)."""
    from solvers.pso import hat_weights

    P, U, K, _ = pos.shape
    T = guide.shape[1]
    g = np.zeros((P, U, K, 2))
    for p in range(P):
        for u in range(U):
            for k in range(K):
                for t in range(T):
                    if footprint is not None:
                        seen_by = [(uu, kk) for uu in range(U) for kk in range(K)
                                   if np.hypot(*(guide[kk, t] - pos[p, uu, kk])) <= footprint]
                        if any(uu != u or abs(kk - k) > window for uu, kk in seen_by):
                            continue
                    r = guide[k, t] - pos[p, u, k]
                    d = np.hypot(*r)
                    if d > 0:
                        g[p, u, k] += r / d / (d * d + eps * eps)
    H = hat_weights(K, steps)
    return np.einsum("jk,pukc->pujc", H, g) * area / (np.pi * T)


@pytest.mark.parametrize("footprint", [None, 1500.0])
def test_path_attraction_field_matches_loop(footprint) -> None:
    from solvers.pso import path_attraction_field

    rng = np.random.default_rng(3)
    K, T = 9, 6
    steps = np.array([3, 6, 8])
    pos = np.cumsum(rng.normal(0, 800.0, size=(2, 2, K, 2)), axis=2)
    guide = pos[0, 0][:, None, :] + rng.normal(0, 2000.0, size=(K, T, 2))
    got = path_attraction_field(pos, guide, 700.0, 1e8, steps, footprint=footprint, window=2)
    want = _path_field_brute(pos, guide, 700.0, 1e8, steps, footprint, 2)
    np.testing.assert_allclose(got, want, rtol=2e-4, atol=1e-6 * np.abs(want).max())
    if footprint is not None:
        assert not np.allclose(got, path_attraction_field(pos, guide, 700.0, 1e8, steps, window=2))


def test_path_attraction_target_seen_elsewhere_pulls_nothing() -> None:
    from solvers.pso import path_attraction_field

    K = 13
    steps = np.array([6, 12])
    pos = np.zeros((1, 2, K, 2))
    pos[0, 0, :, 0] = np.linspace(0.0, 12_000.0, K)  # UAV 0 flies east along y = 0
    pos[0, 1, :, 0] = np.linspace(0.0, 12_000.0, K)
    pos[0, 1, :, 1] = 50_000.0  # UAV 1 flies far to the north
    target = np.broadcast_to(np.array([[12_000.0, 500.0]]), (K, 1, 2))  # beside UAV 0's last sample
    alone = path_attraction_field(pos, target, 500.0, 1e8, steps, footprint=1000.0, window=0)
    # UAV 0 sees it from its last sample only (window 0): its first waypoint is not pulled, its last is pulled north
    assert np.all(alone[0, 0, 0] == 0)
    assert alone[0, 0, 1, 1] > 0
    # UAV 0 sees it, so it does not pull UAV 1 either
    assert np.all(alone[0, 1] == 0)
    # a target neither sees pulls both: UAV 0 north, UAV 1 south
    free = np.broadcast_to(np.array([[6_000.0, 25_000.0]]), (K, 1, 2))
    g = path_attraction_field(pos, free, 500.0, 1e8, steps, footprint=1000.0, window=0)
    assert np.all(g[0, 0, :, 1] > 0) and np.all(g[0, 1, :, 1] < 0)
    # once UAV 1 also sees it, it pulls neither
    pos2 = pos.copy()
    pos2[0, 1, -1] = (12_000.0, 900.0)
    both = path_attraction_field(pos2, target, 500.0, 1e8, steps, footprint=1000.0, window=0)
    assert np.all(both[0, :, 1] == 0)
    # a stride keeps each waypoint's own step and gives the same direction here
    strided = path_attraction_field(pos, target, 500.0, 1e8, steps, footprint=1000.0, window=0, stride=4)
    assert np.all(strided[0, 0, 0] == 0) and strided[0, 0, 1, 1] > 0
    with pytest.raises(ValueError, match="stride"):
        path_attraction_field(pos, target, 500.0, 1e8, steps, stride=0)
    with pytest.raises(ValueError, match="guide_xy"):
        path_attraction_field(pos, target[:3], 500.0, 1e8, steps)


def test_initial_swarm_turn_sigma() -> None:
    sc = builtin_scenario("park").with_rate(60)
    def turning(sw):  # mean absolute heading change between consecutive legs, rad
        d = np.diff(sw, axis=2)
        a = np.diff(np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=2), axis=2)
        return float(np.abs(a).mean())

    smooth = turning(initial_swarm(sc, 40, np.random.default_rng(0), turn_sigma=(0.0, 0.05)))
    rough = turning(initial_swarm(sc, 40, np.random.default_rng(0), turn_sigma=(0.5, 1.0)))
    assert smooth < 0.5 * rough
    with pytest.raises(ValueError, match="turn_sigma"):
        initial_swarm(sc, 4, 0, turn_sigma=(0.5, 0.1))
    with pytest.raises(ValueError, match="turn_sigma"):
        initial_swarm(sc, 4, 0, turn_sigma=(-1.0, 0.1))


def test_targets_inside_an_active_threat_do_not_attract() -> None:
    from solvers.pso import path_attraction_field, safe_targets
    from trajopt_sat.scenario import Threat

    sc = builtin_scenario("park").with_rate(60)
    K = sc.n_steps
    late = float(sc.times[K // 2])
    sc = sc.with_threats([Threat((30_000.0, 30_000.0), 2_000.0, appears_at=late)])
    guide = np.zeros((K, 2, 2))
    guide[:, 0] = (30_500.0, 30_000.0)  # inside the kill radius
    guide[:, 1] = (60_000.0, 30_000.0)  # far from it
    ok = safe_targets(sc, guide)
    assert ok.shape == (K, 2)
    assert np.all(ok[:, 1]) and np.all(ok[:K // 2, 0]) and not np.any(ok[K // 2:, 0])
    # at waypoint steps
    steps = waypoint_steps(K, 6)
    assert np.array_equal(safe_targets(sc, guide[steps], steps), ok[steps])
    assert safe_targets(builtin_scenario("park"), guide) is None
    # the masked target adds nothing: the field equals the one of the far target alone
    pos = np.broadcast_to(np.array([30_000.0, 20_000.0]), (1, 1, K, 2)).copy()
    masked = path_attraction_field(pos, guide, 1000.0, 1e8, steps, target_mask=ok)
    only_far = path_attraction_field(pos, guide[:, 1:], 1000.0, 1e8, steps) / 2  # 1/T with T = 2
    early = path_attraction_field(pos, guide[:, :1], 1000.0, 1e8, steps, target_mask=ok[:, :1]) / 2
    np.testing.assert_allclose(masked, only_far + early, rtol=1e-5)
    assert np.all(early[0, 0, steps > K // 2 + 6] == 0)
    g = attraction_field(pos[:, :, steps], guide[steps], 1000.0, 1e8, target_mask=ok[steps])
    g_far = attraction_field(pos[:, :, steps], guide[steps][:, 1:], 1000.0, 1e8) / 2
    late_wp = steps >= K // 2
    np.testing.assert_allclose(g[0, 0, late_wp], g_far[0, 0, late_wp], rtol=1e-5)


def test_attraction_decay_fades_the_pull(park_problem) -> None:
    with pytest.raises(ValueError, match="attraction_decay"):
        get_planner("mpso", attraction_decay=0.0)
    with pytest.raises(ValueError, match="attraction_decay"):
        get_planner("mpso", attraction_decay=1.5)
    # without a pull (w_target=0) the decay changes nothing; with one, it leaves the
    # first iteration alone and changes the later ones
    sw = initial_swarm(park_problem, 6, np.random.default_rng(2))
    plain = get_planner("mpso", particles=6, iterations=3, w_target=0.0).plan(park_problem, rng=4, initial=sw)
    same = get_planner("mpso", particles=6, iterations=3, w_target=0.0, attraction_decay=0.5).plan(
        park_problem, rng=4, initial=sw)
    assert np.array_equal(plain.plan.positions, same.plan.positions)
    pulled = get_planner("mpso", particles=6, iterations=3).plan(park_problem, rng=4, initial=sw)
    faded = get_planner("mpso", particles=6, iterations=3, attraction_decay=1e-9).plan(park_problem, rng=4, initial=sw)
    full = get_planner("mpso", particles=6, iterations=3, attraction_decay=1.0).plan(park_problem, rng=4, initial=sw)
    assert not np.array_equal(faded.plan.positions, full.plan.positions)
    assert pulled.history[1] == full.history[1] == faded.history[1]  # the first iteration is not faded


def test_path_stride_option_checked() -> None:
    with pytest.raises(ValueError, match="path_stride"):
        get_planner("mpso", path_stride=0)
    with pytest.raises(ValueError, match="path_stride"):
        get_planner("mpso", path_stride=1.5)


def test_nlp_elites_repair_only_the_best_particles_by_the_nlp():
    """nlp_elites: the top particles (by the evaluator, after the geometric repair) get the NLP repair; every
    path stays flyable; bad values are refused."""
    from trajopt_sat.planning import PlanningProblem, get_planner
    from trajopt_sat.evaluation import CDP_OBJECTIVE
    from trajopt_sat.scenario import builtin_scenario
    from trajopt_sat.paths import check_plan

    sc = builtin_scenario("park").with_rate(60)
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=1)
    a = get_planner("mpso", repair="nlp", nlp_elites=2, particles=6, iterations=1).plan(pr, rng=0)
    b = get_planner("mpso", repair="nlp", nlp_elites=2, particles=6, iterations=1).plan(pr, rng=0)
    assert check_plan(a.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    np.testing.assert_array_equal(a.plan.positions, b.plan.positions)
    # with as many elites as particles it is the full NLP repair
    full = get_planner("mpso", repair="nlp", particles=6, iterations=1).plan(pr, rng=0)
    same = get_planner("mpso", repair="nlp", nlp_elites=6, particles=6, iterations=1).plan(pr, rng=0)
    np.testing.assert_array_equal(full.plan.positions, same.plan.positions)
    for bad in (0, -1, 1.5):
        with pytest.raises(ValueError, match="nlp_elites"):
            get_planner("mpso", repair="nlp", nlp_elites=bad)
    with pytest.raises(ValueError, match="nlp_elites"):
        get_planner("mpso", nlp_elites=4)  # geometric repair
