"""The CasADi NLP: repair, refine, surrogates, back ends and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import spearmanr

from trajopt_sat.planning import PlanningProblem, Status, UnknownOptionError, get_planner
from solvers.nlp import (DEFAULT_MODELS, RefineSettings, random_flyable_positions, check_start_feasible, guide_targets, objective_kind, refine,
                         repair_plan, repair_positions)
from solvers.nlp_model import TeamNLP, canonical_status, sinc_half, starts_of, target_columns
from solvers.patterns import ladder_plan
from trajopt_sat import units
from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE, G2_OBJECTIVE, score_batch
from trajopt_sat.scenario import Threat, builtin_scenario
from trajopt_sat.paths import Plan, check_plan
from trajopt_sat.steering import steer_to_waypoints
from trajopt_sat.vehicles import Vehicle


@pytest.fixture(scope="module")
def park():
    return builtin_scenario("park").with_rate(60)  # 120 steps: small and quick


@pytest.fixture(scope="module")
def ch3():
    return builtin_scenario("ch3").with_rate(60)


def random_paths(sc, B: int, rng: np.random.Generator) -> np.ndarray:
    """(B, U, K, 2) random flyable paths (the study's generator)."""
    return random_flyable_positions(sc, B, rng)


# ---------------------------------------------------------------------------
# symbolic pieces


def test_sinc_is_safe_and_exact():
    import casadi as ca

    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [sinc_half(x), ca.gradient(sinc_half(x), x)])
    for d in [0.0, 1e-12, 1e-4, 2e-3, 0.5, -1.0, math.pi, -math.pi]:
        v, g = (float(a) for a in f(d))
        assert math.isfinite(v) and math.isfinite(g)
        assert v == pytest.approx(np.sinc(d / (2 * np.pi)), abs=1e-13)
    v0, g0 = (float(a) for a in f(0.0))
    assert v0 == 1.0 and g0 == 0.0


def test_status_mapping():
    assert canonical_status({"return_status": "Solve_Succeeded"}) is Status.SUCCESS
    assert canonical_status({"return_status": "Maximum_Iterations_Exceeded"}) is Status.MAX_ITERATIONS
    assert canonical_status({"return_status": "Infeasible_Problem_Detected"}) is Status.INFEASIBLE
    assert canonical_status({"return_status": "Maximum_WallTime_Exceeded"}) is Status.TIME_LIMIT
    assert canonical_status({"return_status": "Invalid_Number_Detected"}) is Status.SOLVER_ERROR
    assert canonical_status({"return_status": "something new"}) is Status.SOLVER_ERROR
    assert canonical_status({"return_status": "something new", "success": True}) is Status.SUCCESS


# ---------------------------------------------------------------------------
# repair


def test_repair_positions_flyable_and_nearer_than_pursuit(park):
    sc = park
    K, U = sc.n_steps, len(sc.vehicles)
    steps = np.arange(5, K, 5)
    rng = np.random.default_rng(0)
    base = random_paths(sc, 4, rng)[:, :, steps]
    wps = base + rng.normal(0, 2000, base.shape)  # off the flyable set
    pos, head = repair_positions(sc, wps, steps)
    assert pos.shape == (4, U, K, 2) and head.shape == (4, U, K)
    st = starts_of(sc)
    speed = np.tile([v.speed for v in sc.vehicles], 4)
    _, Pg = steer_to_waypoints(np.tile(st[:, :2], (4, 1)), np.tile(st[:, 2], 4), wps.reshape(4 * U, -1, 2), steps,
                               K, speed=speed, max_turn_rate=np.tile([v.max_turn_rate for v in sc.vehicles], 4),
                               dt=sc.dt, bounds=sc.bounds)
    Pg = Pg.reshape(4, U, K, 2)
    better = 0
    for b in range(4):
        plan = Plan.from_headings(sc.vehicles, head[b], sc.dt)
        assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok
        np.testing.assert_allclose(plan.positions, pos[b], atol=1e-6)
        r_nlp = ((pos[b][:, steps] - wps[b]) ** 2).sum()
        r_geo = ((Pg[b][:, steps] - wps[b]) ** 2).sum()
        assert r_nlp <= r_geo * (1 + 1e-9)
        better += r_nlp < 0.95 * r_geo
    assert better >= 3


def test_repair_plan_of_reachable_path_is_that_path(park):
    sc = park
    path = random_paths(sc, 1, np.random.default_rng(3))[0]
    plan = repair_plan(sc, path)
    assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert np.abs(plan.positions - path).max() < 1.0  # metres: a flyable path is its own repair


def test_repair_avoids_threats_and_stays_in_bounds(park):
    sc = park
    st = starts_of(sc)
    # a threat across the way north of the helicopters' start, waypoints straight through it
    th = Threat((float(st[:, 0].mean()), float(st[0, 1] + 6 * units.MILE)), radius=2 * units.MILE)
    sct = sc.with_threats([th])
    K = sct.n_steps
    steps = np.arange(10, K, 10)
    wps = np.zeros((1, 2, steps.size, 2))
    wps[..., 0] = st[:, 0][None, :, None]
    wps[..., 1] = np.linspace(st[0, 1], sc.bounds[3] * 1.1, steps.size)[None, None, :]  # also beyond the edge
    pos, head = repair_positions(sct, wps, steps)
    plan = Plan.from_headings(sct.vehicles, head[0], sct.dt)
    assert check_plan(plan, sct.vehicles, sct.bounds, tol=1e-6).ok
    d = np.hypot(pos[0, ..., 0] - th.position[0], pos[0, ..., 1] - th.position[1])
    assert d.min() >= th.radius


# ---------------------------------------------------------------------------
# bad input


def test_threat_covering_start_is_named(park):
    v = park.vehicles[0]
    sc = park.with_threats([Threat(v.start, radius=1000.0)])
    with pytest.raises(ValueError, match=r"heli1.*inside threat 0"):
        repair_plan(sc, ladder_plan(park).positions)


def test_start_heading_into_edge_is_named():
    park = builtin_scenario("park")  # 10 s steps: at most 60 deg of turn per step
    v0 = park.vehicles[0]
    # 100 m from the west edge heading west; the turn radius is ~213 m
    v = Vehicle(v0.name, v0.speed, v0.max_turn_rate, v0.altitude, (100.0, 30_000.0), heading=math.pi)
    sc = park.with_vehicles([v, park.vehicles[1]])
    with pytest.raises(ValueError, match=r"heli1.*turn radius"):
        check_start_feasible(sc)
    # far enough from the edge: fine
    v_ok = Vehicle(v0.name, v0.speed, v0.max_turn_rate, v0.altitude, (3 * v0.turn_radius, 30_000.0), heading=math.pi)
    check_start_feasible(park.with_vehicles([v_ok, park.vehicles[1]]))


def test_unreachable_end_is_named(park):
    far = np.array([[park.bounds[1], park.bounds[3]]] * 2)
    with pytest.raises(ValueError, match=r"heli1.*unreachable"):
        check_start_feasible(park.replace(duration=600.0, dt=60.0), ends=far, end_radius=100.0)


def test_end_constraint_is_met(park):
    sc = park
    st = starts_of(sc)
    ends = st[:, :2] + np.array([[-8000.0, 20000.0], [8000.0, 20000.0]])
    nlp = TeamNLP(sc, "repair", wp_steps=(20, 40), end_radius=500.0, options={"expand": True})
    wps = np.stack([st[:, :2] + [0, 5000.0], st[:, :2] + [0, 10000.0]], axis=1)
    path = random_paths(sc, 1, np.random.default_rng(1))[0]
    sol = nlp.solve(nlp.layout.pack(np.zeros((2, sc.n_steps)) + st[:, 2:3], path),
                    nlp.params(st, waypoints=wps, ends=ends))
    assert sol.status is Status.SUCCESS
    assert np.all(np.hypot(*(sol.positions[:, -1] - ends).T) <= 500.0 + 1e-3)


def test_named_blocks_tile_the_vectors(park):
    sc = park.with_threats([Threat((30_000.0, 30_000.0), 3000.0)]) if not park.threats else park
    U, K = len(sc.vehicles), sc.n_steps
    rep = TeamNLP(sc, "repair", wp_steps=(20, 40), end_radius=500.0, options={"expand": True})
    assert rep.constraints.names() == ("start", "arc", "turn", "keep_out", "end")
    assert rep.parameters.names() == ("start", "end", "waypoints")
    assert rep.variables.names()[:3] == ("psi0", "x0", "y0") and rep.variables.names()[-1] == "hazard"
    for blocks, size in ((rep.variables, rep.layout.n), (rep.constraints, rep._lbg.size),
                         (rep.parameters, rep.params(starts_of(sc), waypoints=np.zeros((U, 2, 2)), ends=np.zeros((U, 2))).size)):
        stops = 0
        for name in blocks.names():
            assert blocks[name].start == stops
            stops = blocks[name].stop
        assert stops == blocks.size == size
    assert rep.constraints["keep_out"].stop > rep.constraints["keep_out"].start
    st = starts_of(sc)
    p = rep.params(st, waypoints=np.zeros((U, 2, 2)), ends=np.ones((U, 2)) * 1000.0)
    assert np.array_equal(p[rep.parameters["start"]].reshape(U, 3)[:, 2], st[:, 2])
    assert np.all(p[rep.parameters["end"]] == 1.0)
    w = rep.layout.pack(np.ones((U, K)), np.full((U, K, 2), 2000.0))
    assert np.all(w[rep.variables["psi1"]] == 1.0) and np.all(w[rep.variables["y0"]] == 2.0)
    lifted = TeamNLP(sc, "cdp", n_targets=3, lifted=True, options={"max_iter": 1})
    assert lifted.constraints.names()[-1] == "hazard" and "end" not in lifted.constraints
    assert lifted.parameters.names() == ("start", "columns", "weights", "scale")
    assert lifted.variables["hazard"].stop - lifted.variables["hazard"].start == 3


def test_unknown_solver_and_options_are_named(park):
    with pytest.raises(ValueError, match="no_such_solver"):
        TeamNLP(park, "repair", wp_steps=(10,), solver="no_such_solver")
    with pytest.raises(UnknownOptionError, match="no_such_option"):
        TeamNLP(park, "repair", wp_steps=(10,), options={"no_such_option": 1})
    with pytest.raises(UnknownOptionError, match="bogus"):
        TeamNLP(park, "repair", wp_steps=(10,), solver="sqpmethod", options={"bogus": 1})
    with pytest.raises(ValueError, match="no_such_solver"):
        get_planner("nlp-refine", solver="no_such_solver")
    with pytest.raises(UnknownOptionError, match="max_iterations_typo"):
        get_planner("nlp-refine", solver_options={"max_iterations_typo": 3})
    with pytest.raises(UnknownOptionError, match="colour"):
        get_planner("nlp-refine", colour="red")


def test_bad_waypoints(park):
    K = park.n_steps
    with pytest.raises(ValueError, match="wp_steps"):
        repair_positions(park, np.zeros((1, 2, 2, 2)), [5, 5])
    with pytest.raises(ValueError, match="wp_steps"):
        repair_positions(park, np.zeros((1, 2, 1, 2)), [K])
    with pytest.raises(ValueError, match="NaN"):
        repair_positions(park, np.full((1, 2, 1, 2), np.nan), [5])
    with pytest.raises(ValueError, match="shape"):
        repair_positions(park, np.zeros((2, 2, 2)), [5, 6])


# ---------------------------------------------------------------------------
# surrogates


@pytest.mark.parametrize("name,objective,kind", [("park", CDP_OBJECTIVE, None), ("ch3", G1_OBJECTIVE, None),
                                                 ("ch3", G2_OBJECTIVE, None), ("ch3", G1_OBJECTIVE, "g1info")])
def test_surrogate_ranks_like_the_evaluator(name, objective, kind):
    # the optimisation grid (120 samples/h); 100 random flyable paths, 500 guide and 500 score targets
    sc = builtin_scenario(name).with_rate(120)
    pr = PlanningProblem.sample(sc, n_targets=500, n_guide=1, n_score=1, objective=objective, seed=3)
    kind = kind or objective_kind(objective)
    ts, w = guide_targets(pr, 10 ** 6, np.random.default_rng(0))
    nlp = DEFAULT_MODELS.team(sc, kind=kind, n_targets=ts.n, solver="ipopt", options={"max_iter": 5})
    cols = target_columns(sc, ts, kind)
    P = random_paths(sc, 100, np.random.default_rng(5))
    sur, _ = nlp.surrogate(P, cols, w, gradient=False)
    _, grad = nlp.surrogate(P[:5], cols, w)
    assert np.all(np.isfinite(sur)) and np.all(np.isfinite(grad))
    rho = spearmanr(sur, pr.score_positions(P))[0]
    assert rho >= 0.9, f"{name} {kind}: Spearman {rho:.3f}"


def test_gradients_finite_at_degenerate_points(park):
    """Paths exactly on targets, far from all targets, straight (dpsi = 0): finite gradients."""
    sc = park
    pr = PlanningProblem.sample(sc, n_targets=50, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=1)
    ts, w = guide_targets(pr, 100, np.random.default_rng(0))
    for kind in ("cdp", "g1", "g2", "g1info"):
        nlp = DEFAULT_MODELS.team(sc, kind=kind, n_targets=ts.n, solver="ipopt", options={"max_iter": 5})
        cols = target_columns(sc, ts, kind)
        on = np.broadcast_to(ts.positions[:, :2].transpose(1, 0, 2).astype(float), (2, sc.n_steps, 2))[None]
        far = np.full((1, 2, sc.n_steps, 2), -1e6)
        vals, grads = nlp.surrogate(np.concatenate([on, far]), cols, w)
        assert np.all(np.isfinite(vals)) and np.all(np.isfinite(grads))
        assert vals[0] > vals[1]


def test_information_trace_is_the_evaluators_filter():
    """The g1info kernel's filter (information form, Sherman-Morrison predict) against the evaluator's
    covariance recursion (trajopt_sat.tracking.information_traces) on the same look pattern: equal to 1e-4
    relative from the first look on; before it, only the velocity prior 2/v0^2. (The kernel predicts the
    prior before the first look too, which adds q T^2 per step to v0^2: 2e-5 relative by step 40.)"""
    import casadi as ca

    from solvers.nlp_model import _information_trace
    from trajopt_sat.tracking import information_traces

    K, T, q, v0, r = 200, 30.0, 2.04e-8, 10.0, 9.0
    rng = np.random.default_rng(4)
    counts = np.zeros(K, int)
    counts[40:46] = 1
    counts[120:123] = rng.integers(1, 3, 3)
    counts[170] = 2
    o = ca.SX.sym("o", K)
    f = ca.Function("tr", [o], [_information_trace(o, T, q, 1.0 / v0 ** 2)])
    mine = np.asarray(f(counts / r)).ravel()
    ref = information_traces(counts, dt=T, accel_var=q, meas_var=r, p0=np.diag([r, v0 ** 2, r, v0 ** 2]))
    np.testing.assert_allclose(mine[:40], 2.0 / v0 ** 2, rtol=1e-4)
    np.testing.assert_allclose(mine[40:], ref[40:], rtol=1e-4)


def test_g1info_pays_for_a_revisit(ch3):
    """A second pass over a target already in track: g1's value is saturated (< 1 % more), g1info's grows
    (the evaluator's G1 of a 6-look pass and a second one 40 min later: +62 %, tracking.information_traces)."""
    from solvers.nlp_model import column_rows

    sc = ch3
    K, U = sc.n_steps, len(sc.vehicles)
    pr = PlanningProblem.sample(sc, n_targets=20, n_guide=1, n_score=1, objective=G1_OBJECTIVE, seed=2)
    ts, w = guide_targets(pr, 20, np.random.default_rng(0))
    j = 0
    tpos = ts.positions[:, j].astype(float)  # (K, 2)
    far = np.array([sc.bounds[0], sc.bounds[2]], float)
    def plan_over(steps):
        P = np.broadcast_to(far, (1, U, K, 2)).copy()
        P[0, 0, steps] = tpos[steps]
        return P
    one = np.arange(10, 16)
    two = np.concatenate([one, one + K // 3])
    vals = {}
    for kind in ("g1", "g1info"):
        cols = target_columns(sc, ts, kind)
        assert cols.shape == (column_rows(kind, U, K), ts.n)
        wj = np.zeros(ts.n)
        wj[j] = 1.0
        nlp = DEFAULT_MODELS.team(sc, kind=kind, n_targets=ts.n, solver="ipopt", options={"max_iter": 5})
        v, _ = nlp.surrogate(np.concatenate([plan_over(one), plan_over(two)]), cols, wj, gradient=False)
        vals[kind] = v
    assert vals["g1"][1] < 1.01 * vals["g1"][0]
    assert vals["g1info"][1] > 1.2 * vals["g1info"][0]


def test_padded_columns_weigh_nothing():
    from solvers.nlp import _pad_columns

    K, U, n = 5, 2, 3
    rows = 2 * K + 3 * U * K
    cols = np.arange(rows * n, dtype=float).reshape(rows, n) + 1.0
    out, w = _pad_columns(cols, np.ones(n), 5, K, U)
    assert out.shape == (rows, 5) and w.tolist() == [1, 1, 1, 0, 0]
    np.testing.assert_array_equal(out[:, :n], cols)
    assert np.all(out[:2 * K, n:] == 1e5) and np.all(out[2 * K + U * K:, n:] == 0.0)
    np.testing.assert_array_equal(out[2 * K:2 * K + U * K, n:], np.repeat(cols[2 * K:2 * K + U * K, :1], 2, axis=1))


# ---------------------------------------------------------------------------
# refine


@pytest.mark.parametrize("objective", [CDP_OBJECTIVE, G2_OBJECTIVE])
def test_refine_never_below_warm_start_and_mostly_improves(park, objective):
    sc = park
    improved = 0
    runs = 3
    for seed in range(runs):
        pr = PlanningProblem.sample(sc, n_targets=300, n_guide=1, n_score=1, objective=objective, seed=seed)
        warm = ladder_plan(sc, use_prior=bool(seed % 2))
        res = refine(pr, warm, RefineSettings(max_iter=25))
        assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
        assert res.score >= res.warm_score
        assert res.score == pytest.approx(pr.score_plan(res.plan))
        if res.status is Status.NOT_IMPROVED:
            assert res.plan is warm
        improved += res.improved
    assert improved >= 2


def test_refine_falls_back_to_warm_start(park):
    """A one-iteration solve with a tiny footprint order still returns a plan no worse than the warm start."""
    pr = PlanningProblem.sample(park, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=7)
    warm = ladder_plan(park)
    res = refine(pr, warm, RefineSettings(max_iter=1, solver_options={"mu_init": 1e3}))
    assert res.score >= res.warm_score
    assert (res.status is Status.NOT_IMPROVED) == (res.plan is warm)


def test_refine_rejects_unflyable_warm_start(park):
    pr = PlanningProblem.sample(park, n_targets=50, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=7)
    warm = ladder_plan(park)
    bad = Plan.from_headings(park.vehicles, warm.headings * 0 + np.arange(park.n_steps) * 3.0, park.dt)
    with pytest.raises(ValueError, match="not flyable"):
        refine(pr, bad)


def test_planners_under_the_contract(park):
    pr = PlanningProblem.sample(park, n_targets=200, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=2)
    r = get_planner("nlp-refine", max_iter=15).plan(pr)
    assert check_plan(r.plan, park.vehicles, park.bounds, tol=1e-6).ok
    assert r.score == pytest.approx(pr.score_plan(r.plan))
    assert r.score >= pr.score_plan(ladder_plan(park))
    assert r.stats.planner == "nlp-refine" and isinstance(r.status, Status)
    r2 = get_planner("mpso-nlp", particles=4, iterations=1, max_iter=10, polish_evaluations=0,
                     confirm_targets=0).plan(pr, rng=1)
    assert check_plan(r2.plan, park.vehicles, park.bounds, tol=1e-6).ok
    assert r2.score >= r2.stats.extra["swarm_score"]
    assert r2.history[-1] == pytest.approx(r2.score)


def test_sqpmethod_backend_selectable(park):
    sc = park.replace(duration=30 * units.MIN)  # 31 steps: the back end is the point, not the size of the NLP
    pr = PlanningProblem.sample(sc, n_targets=60, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=4)
    warm = ladder_plan(sc)
    res = refine(pr, warm, RefineSettings(solver="sqpmethod", max_iter=3, max_guide_targets=60))
    assert isinstance(res.status, Status)
    assert res.score >= res.warm_score
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok


def test_mpso_nlp_never_below_its_best_pattern():
    """mpso-nlp refines the best of the swarm and the pattern plans: never below the best pattern."""
    from trajopt_sat.planning import PlanningProblem, get_planner
    from trajopt_sat import units
    from trajopt_sat.evaluation import CDP_OBJECTIVE
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("park", samples_per_hour=120).replace(duration=40 * units.MIN)
    prob = PlanningProblem.sample(sc, n_targets=150, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=4)
    trail = get_planner("trail").plan(prob, rng=0)
    ladder = get_planner("ladder").plan(prob, rng=0)
    res = get_planner("mpso-nlp", particles=3, iterations=1, max_iter=10, max_guide_targets=150,
                      polish_evaluations=0, confirm_targets=0).plan(prob, rng=0)
    assert res.score >= max(trail.score, ladder.score) - 1e-12
    assert res.stats.extra["refined_from"] in ("swarm", "ladder", "trail")
    import pytest as _pytest

    with _pytest.raises(ValueError, match="patterns"):
        get_planner("mpso-nlp", patterns=("pso",))
    # a pattern with options: named in the result, and its options checked when the planner is made
    res = get_planner("mpso-nlp", particles=3, iterations=1, max_iter=2, max_guide_targets=150, screen_iter=0,
                      polish_evaluations=0, confirm_targets=0, refine_starts=3,
                      patterns=(("ladder", {"quantile": 0.2}), "trail")).plan(prob, rng=0)
    core = get_planner("ladder", quantile=0.2).plan(prob, rng=0)
    assert res.score >= max(trail.score, core.score) - 1e-12
    assert res.stats.extra["refined_starts"].count("ladder(quantile=0.2)") == 1
    with _pytest.raises(ValueError, match=r"patterns: ladder\(quantile=0.7\).*quantile"):
        get_planner("mpso-nlp", patterns=(("ladder", {"quantile": 0.7}),))
    with _pytest.raises(ValueError, match="patterns: each entry"):
        get_planner("mpso-nlp", patterns=(("ladder", 0.2),))
    with _pytest.raises(ValueError, match="patterns must be a sequence.*mapping"):
        get_planner("mpso-nlp", patterns={"ladder": {"quantile": 0.1}})
    # a label never holds the comma that joins the starts in the stats
    from solvers.nlp import MPSONLPPlanner

    lab = MPSONLPPlanner.pattern_label("ladder", {"sweeps": np.float64(1.5), "quantile": 0.1})
    assert lab == "ladder(quantile=0.1; sweeps=1.5)" and "," not in lab


def test_mpso_nlp_swarm_uses_the_waypoint_attraction_unless_told() -> None:
    from trajopt_sat.planning import get_planner

    sw = get_planner("mpso-nlp")._swarm().options
    assert (sw.attraction, sw.max_velocity, sw.clip_attraction, sw.repair, sw.nlp_elites) == ("uncovered", 2.0, True, "nlp", 16)
    sw = get_planner("mpso-nlp", pso_options={"attraction": "path", "max_velocity": 1.0})._swarm().options
    assert (sw.attraction, sw.max_velocity, sw.clip_attraction) == ("path", 1.0, True)
    with pytest.raises(ValueError, match="particles"):
        get_planner("mpso-nlp", pso_options={"particles": 3})


def test_surrogate_ranks_small_moves_around_the_trail_plan_like_the_evaluator():
    """Where a refiner works: 3 km moves around a good plan (the park's trail path), Spearman >= 0.8 against the
    evaluator on the same targets; the single-look calibration of footprint order 2 does not reach it there."""
    from solvers.nlp import perturbed_flyable_positions
    from trajopt_sat.evaluation import score_batch

    sc = builtin_scenario("park").with_rate(120)
    pr = PlanningProblem.sample(sc, n_targets=300, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=0)
    plan = get_planner("trail").plan(pr, rng=0).plan
    ts, w = guide_targets(pr, 10 ** 6, np.random.default_rng(0))
    P = perturbed_flyable_positions(sc, plan, 60, 3000.0, np.random.default_rng(7))
    step = np.linalg.norm(np.diff(P, axis=2), axis=-1)  # chords of constant-speed arcs: never longer than v dt
    assert step.max() <= sc.vehicles[0].speed * sc.dt * (1 + 1e-9)
    xmin, xmax, ymin, ymax = sc.bounds
    assert P[..., 0].min() >= xmin and P[..., 0].max() <= xmax and P[..., 1].min() >= ymin and P[..., 1].max() <= ymax
    moved = np.sqrt(((P - plan.positions[None]) ** 2).sum(-1).mean(axis=(1, 2)))
    assert 500 < np.median(moved) < 10_000  # metres: small moves, not new paths
    ev = score_batch(P, sc, ts, objective=CDP_OBJECTIVE, seed=0, information=False).cdp
    rho = {}
    for order, cal in ((8, "pass"), (2, "look")):
        nlp = DEFAULT_MODELS.team(sc, kind="cdp", n_targets=ts.n, solver="ipopt", options={"max_iter": 1}, footprint_order=order)
        sur, _ = nlp.surrogate(P, target_columns(sc, ts, "cdp", footprint_order=order, calibration=cal), w,
                               gradient=False)
        rho[cal] = spearmanr(sur, ev)[0]
    assert rho["pass"] >= 0.8, rho
    assert rho["look"] < rho["pass"], rho


def test_models_are_built_once_per_cache_and_reused(park):
    from solvers.nlp_model import ModelCache
    from solvers.pso import waypoint_steps

    sc = park.replace(turn_margin=0.0)  # the planners plan on sc itself: the caches are keyed by it
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=2)
    warm = ladder_plan(sc, use_prior=True)
    models = ModelCache()
    s = RefineSettings(max_iter=3, rounds=1)
    a = refine(pr, warm, s, models=models)
    n = models.count(sc)
    assert a.build_time > 0 and n >= 1
    b = refine(pr, warm, s, models=models)
    assert b.build_time == 0.0 and models.count(sc) == n
    assert np.array_equal(a.plan.positions, b.plan.positions)
    # a planner owns its cache: its second plan builds nothing, another planner starts empty
    pl = get_planner("nlp-refine", max_iter=3, rounds=1)
    r1, r2 = pl.plan(pr, warm_start=warm), pl.plan(pr, warm_start=warm)
    assert r1.stats.extra["build_time"] > 0 and r2.stats.extra["build_time"] == 0.0
    assert pl.models.count(sc) == n and get_planner("nlp-refine").models.count(sc) == 0
    assert np.array_equal(r1.plan.positions, a.plan.positions)
    # repeated repairs reuse the per-UAV model
    steps = waypoint_steps(sc.n_steps, 6)
    wps = warm.positions[None][:, :, steps]
    repair_positions(sc, wps, steps, models=models)
    k = models.count(sc)
    assert k == n + 1
    repair_positions(sc, wps, steps, models=models)
    assert models.count(sc) == k
    # the swarm's NLP repairs build in the PSO planner's own cache
    swarm = get_planner("mpso", repair="nlp", particles=2, iterations=0)
    swarm.plan(pr, rng=0)
    assert swarm.models.count(sc) >= 1
    models.clear()
    assert models.count(sc) == 0


def test_trust_region_bounds_the_move_and_history_is_monotone(park):
    sc = park
    pr = PlanningProblem.sample(sc, n_targets=200, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=4)
    warm = ladder_plan(sc, use_prior=True)
    res = refine(pr, warm, RefineSettings(max_iter=20, rounds=1, trust_radius=800.0, confirm_every=5))
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert res.score >= res.warm_score
    # one round: every position stays in the box around the warm start (plus the re-integration's small drift)
    assert np.abs(res.plan.positions - warm.positions).max() <= 800.0 + 50.0
    assert res.rounds == 1 and res.confirmed >= 2 and 0 <= res.final_not_best <= 1
    res4 = refine(pr, warm, RefineSettings(max_iter=40, rounds=4, confirm_every=5))
    h = np.array(res4.history)
    assert h.size == res4.rounds and np.all(np.diff(h) >= 0) and h[-1] == pytest.approx(res4.score)
    assert res4.score >= res.score - 1e-12 or res4.score >= res4.warm_score


@pytest.mark.parametrize("name", ["park", "ch3"])
def test_cutoff_is_exact_against_a_brute_force_search_of_the_box(name, park, ch3):
    # every target visible_targets drops gets a smooth-footprint weight <= tail (so also no evaluator look) from
    # every point of every UAV's box; every target it keeps has a point of some box within its reach (up to the
    # brute force's grid spacing): the cut is conservative and not wider than the box needs
    from solvers.nlp import CUTOFF_TAIL, footprint_reach, perturbed_flyable_positions, visible_targets
    from solvers.nlp_model import default_footprint_order

    sc = {"park": park, "ch3": ch3}[name]
    pr = PlanningProblem.sample(sc, n_targets=300, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=5)
    ts, _ = guide_targets(pr, 10 ** 6, np.random.default_rng(0))
    warm = ladder_plan(sc, use_prior=True)
    centre = perturbed_flyable_positions(sc, warm, 1, 2000.0, np.random.default_rng(3))[0]
    order = default_footprint_order(sc)
    radius = 1500.0
    act = visible_targets(sc, ts, centre, radius)
    assert 0 < act.size < ts.n
    cols = target_columns(sc, ts, "cdp", footprint_order=order)  # the surrogate's own footprint radii
    U, K = centre.shape[:2]
    r = 1.0 / np.sqrt(cols[2 * K:2 * K + U * K].reshape(U, K, ts.n))  # km
    n = 9  # grid points per axis of each box
    xmin, xmax, ymin, ymax = sc.bounds
    g = np.linspace(-radius, radius, n)
    gx, gy = np.meshgrid(g, g)
    h = 2 * radius / (n - 1)
    tp = ts.positions.astype(float)
    worst = np.zeros(ts.n)  # largest footprint weight over every look from every grid point
    slack = np.full(ts.n, np.inf)  # smallest (grid distance - reach), m
    rho = footprint_reach(order)
    for u in range(U):
        for k in range(K):
            px = np.clip(centre[u, k, 0] + gx.ravel(), xmin, xmax)
            py = np.clip(centre[u, k, 1] + gy.ravel(), ymin, ymax)
            d = np.hypot(px[:, None] - tp[k, None, :, 0], py[:, None] - tp[k, None, :, 1]).min(axis=0)  # (N,) m
            rk = r[u, k] * 1000.0
            worst = np.maximum(worst, np.exp(-math.log(2.0) * (d / rk) ** (2 * order)))
            slack = np.minimum(slack, d - rho * rk)
    drop = np.setdiff1d(np.arange(ts.n), act)
    assert drop.size and worst[drop].max() <= CUTOFF_TAIL
    assert slack[drop].min() > 0  # in particular beyond the evaluator's footprint (rho >= 1)
    assert slack[act].max() < 1.0 + h / math.sqrt(2) + 1e-6


def test_footprint_reach():
    from solvers.nlp import footprint_reach

    for m in (1, 2, 8):
        rho = footprint_reach(m, 1e-9)
        assert math.exp(-math.log(2.0) * rho ** (2 * m)) == pytest.approx(1e-9, rel=1e-9)
    assert footprint_reach(2) == pytest.approx(2.34, abs=0.01) and footprint_reach(8) >= 1.0
    with pytest.raises(ValueError, match="tail"):
        footprint_reach(2, 0.6)


def test_mpso_nlp_polish_step_reports_and_stays_flyable(park):
    pr = PlanningProblem.sample(park, n_targets=150, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=6)
    opts = dict(particles=3, iterations=1, max_iter=5, max_guide_targets=150, polish_targets=400)
    a = get_planner("mpso-nlp", polish_evaluations=64, **opts).plan(pr, rng=3)
    b = get_planner("mpso-nlp", polish_evaluations=64, **opts).plan(pr, rng=3)
    assert check_plan(a.plan, park.vehicles, park.bounds, tol=1e-6).ok
    np.testing.assert_array_equal(a.plan.positions, b.plan.positions)  # deterministic for a seed
    ex = a.stats.extra
    assert ex["polish_evaluations"] > 0 and ex["polish_gain"] >= 0.0 and ex["polish_status"] in {s.value for s in Status}
    with pytest.raises(ValueError, match="polish_evaluations"):
        get_planner("mpso-nlp", polish_evaluations=-1)
    with pytest.raises(ValueError, match="polish_targets"):
        get_planner("nlp-refine", polish_targets=0)
    assert set(ex["refined_starts"].split(",")) <= {"swarm", "ladder", "trail"} and ex["confirm_targets"] == 5000
    with pytest.raises(ValueError, match="screen_iter"):
        get_planner("mpso-nlp", screen_iter=-1)
    with pytest.raises(ValueError, match="refine_starts"):
        get_planner("mpso-nlp", refine_starts=0)
    with pytest.raises(ValueError, match="confirm_targets"):
        get_planner("mpso-nlp", confirm_targets=-5)
    # the polish scored on a finer grid, with the waypoint move: the plan stays on the problem's grid
    c = get_planner("mpso-nlp", polish_evaluations=64, polish_upsample=2,
                    polish_moves=("shift", "waypoint"), **opts).plan(pr, rng=3)
    assert c.plan.positions.shape == a.plan.positions.shape
    assert check_plan(c.plan, park.vehicles, park.bounds, tol=1e-6).ok and c.stats.extra["polish_evaluations"] > 0
    # two runs, the second with the loop move, the better kept on a selection sample
    d = get_planner("mpso-nlp", polish_evaluations=32, polish_upsample=2, polish_runs=2, polish_select_targets=600,
                    polish_moves=[("shift", "waypoint"), ("shift", "loop")], **opts).plan(pr, rng=3)
    ex = d.stats.extra
    assert ex["polish_runs"] == 2 and len(ex["polish_select_scores"]) == 2 and ex["polish_evaluations"] == 64
    assert ex["polish_picked"] in (-1, 0, 1) and check_plan(d.plan, park.vehicles, park.bounds, tol=1e-6).ok
    with pytest.raises(ValueError, match="polish_upsample"):
        get_planner("mpso-nlp", polish_upsample=0)
    with pytest.raises(ValueError, match="polish_moves"):
        get_planner("nlp-refine", polish_moves=("wiggle",))


def test_polish_moves_option_takes_one_selection_or_one_per_run():
    from solvers.nlp import move_sets

    assert move_sets(None) == (("shift", "swing", "turn"),)
    assert move_sets("loop") == (("loop",),)
    assert move_sets(("shift", "loop")) == (("shift", "loop"),)
    assert move_sets([["shift"], ("swing", "loop"), ["turn"]]) == (("shift",), ("swing", "loop"), ("turn",))
    for bad in (("shift", ["loop"]), ("wiggle",), [["shift"], ["wiggle"]], 3, (), [{"shift": 1}], {"shift": 1}):
        with pytest.raises(ValueError, match="polish_moves"):
            move_sets(bad)
    with pytest.raises(ValueError, match="polish_runs"):
        get_planner("mpso-nlp", polish_runs=0)
    with pytest.raises(ValueError, match="polish_select_targets"):
        get_planner("nlp-refine", polish_select_targets=0)
    with pytest.raises(ValueError, match="polish_moves"):
        get_planner("mpso-nlp", polish_moves=[["shift"], ["wiggle"]])
    with pytest.raises(ValueError, match="polish_runs=1"):  # a selection that would never run
        get_planner("mpso-nlp", polish_moves=[["shift"], ["loop"]])
    get_planner("mpso-nlp", polish_moves=[["shift"], ["loop"]], polish_runs=2)


def test_polish_runs_pick_the_best_on_the_selection_sample(park):
    from solvers.nlp import _polish_step
    from solvers.polish import PolishSettings, polish, selection_scores

    sc = park.with_rate(60)
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=2)
    lad = ladder_plan(sc, use_prior=True)
    # one run: exactly the polish with the planner's stream
    one, info1 = _polish_step(pr, lad, 40, 300, 5, moves=("shift", "loop"))
    ref = polish(pr, lad, PolishSettings(n_targets=300, max_evaluations=40, moves=("shift", "loop")),
                 rng=np.random.default_rng([5, 0x9015]))
    np.testing.assert_array_equal(one.positions, ref.plan.positions)
    assert "polish_runs" not in info1
    # three runs, the moves cycled over them: run 0 is the one run; the pick is the best on the selection sample
    kw = dict(moves=[("shift",), ("shift", "loop")], runs=3, select_targets=900)
    plan, info = _polish_step(pr, lad, 40, 300, 5, **kw)
    again, info_b = _polish_step(pr, lad, 40, 300, 5, **kw)
    np.testing.assert_array_equal(plan.positions, again.positions)
    info.pop("polish_time"), info_b.pop("polish_time")
    assert info == info_b and info["polish_runs"] == 3 and len(info["polish_select_scores"]) == 3
    best = max(info["polish_select_scores"])
    j = info["polish_picked"]
    assert (j == -1 and info["polish_select_input"] >= best) or (
        info["polish_select_scores"][j] == best and best > info["polish_select_input"])
    assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    # the runs in two processes: the same plan and figures
    par, info_p = _polish_step(pr, lad, 40, 300, 5, workers=2, **kw)
    info_p.pop("polish_time")
    np.testing.assert_array_equal(plan.positions, par.positions)
    assert info_p == info
    # a last run with the loop move alone, kept only if it also wins on the selection sample
    fin, info_f = _polish_step(pr, lad, 40, 300, 5, finish=60, **kw)
    assert info_f["polish_select_scores"] == info["polish_select_scores"]  # the same runs and selection sample
    best = max(info["polish_select_scores"] + [info["polish_select_input"]])
    if info_f["polish_finish_kept"]:
        assert info_f["polish_finish_score"] > best and not np.array_equal(fin.positions, plan.positions)
    else:
        assert np.array_equal(fin.positions, plan.positions)
        assert info_f["polish_finish_score"] is None or info_f["polish_finish_score"] <= best
    assert check_plan(fin, sc.vehicles, sc.bounds, tol=1e-6).ok
    with pytest.raises(ValueError, match="polish_finish"):
        get_planner("mpso-nlp", polish_finish=-1)
    # a budget with limits: each process gets its share, the caller is charged what they spent
    from trajopt_sat.planning import Budget

    term = Budget(evaluations=20).start()
    _, info_t = _polish_step(pr, lad, 400, 300, 5, termination=term, workers=2, **kw)
    assert 3 <= info_t["polish_evaluations"] <= 3 * 40 < 3 * 400
    assert term.evaluations >= info_t["polish_evaluations"]
    # the selection sample: drawn in chunks with ids from the offset on, scored by the evaluator
    rng = np.random.default_rng(9)
    got = selection_scores(pr, [lad, plan], 500, rng, id_offset=50_000_000)
    ts = sc.sample_targets(500, np.random.default_rng(9), id_offset=50_000_000)
    want = score_batch(np.stack([lad.positions, plan.positions]), sc, ts, objective=CDP_OBJECTIVE, seed=pr.seed).cdp
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_polish_from_several_plans_cycles_the_runs_and_picks_among_all(park):
    """Two input plans and three runs: run i polishes plan i % 2 (run 0 is the one-plan run 0, to the bit); the
    pick is the best of both inputs and the three runs on the selection sample; bad combinations raise."""
    from solvers.nlp import _polish_step
    from solvers.polish import PolishSettings, polish, polish_best_of

    sc = park.with_rate(60)
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=2)
    a = ladder_plan(sc, use_prior=True)
    b = get_planner("trail").plan(pr, rng=0).plan
    st = [PolishSettings(n_targets=300, max_evaluations=30, moves=("shift",)) for _ in range(3)]
    rngs = [np.random.default_rng([5, i]) for i in range(3)]
    res = polish_best_of(pr, [a, b], st, rngs=rngs, select_rng=11, select_targets=800)
    for i, run in enumerate(res.runs):  # run i from plan i % 2
        want = polish(pr, (a, b)[i % 2], st[i], rng=np.random.default_rng([5, i]))
        np.testing.assert_array_equal(run.plan.positions, want.plan.positions)
    assert len(res.input_scores) == 2 and res.input_score == max(res.input_scores)
    assert res.input_picked == int(np.argmax(res.input_scores))
    everything = list(res.input_scores) + list(res.scores)
    picked_score = res.scores[res.picked] if res.picked >= 0 else res.input_scores[res.input_picked]
    assert picked_score == max(everything)
    want_plan = res.runs[res.picked].plan if res.picked >= 0 else (a, b)[res.input_picked]
    np.testing.assert_array_equal(res.plan.positions, want_plan.positions)
    # one input plan: the same as before (input_scores is that plan's score alone)
    one = polish_best_of(pr, a, st[:2], rngs=[np.random.default_rng([5, i]) for i in range(2)], select_rng=11,
                         select_targets=800)
    assert one.input_scores == (one.input_score,) and one.input_picked == 0
    np.testing.assert_array_equal(one.runs[0].plan.positions, res.runs[0].plan.positions)
    with pytest.raises(ValueError, match="needs a run"):
        polish_best_of(pr, [a, b, a], st[:2], rngs=rngs[:2], select_rng=11, select_targets=800)
    with pytest.raises(ValueError, match="Plan"):
        polish_best_of(pr, [], st[:1], rngs=rngs[:1], select_rng=11)
    with pytest.raises(ValueError, match="runs >= 2"):
        _polish_step(pr, [a, b], 30, 300, 5, runs=1)
    plan, info = _polish_step(pr, [a, b], 30, 300, 5, runs=2, select_targets=800)
    assert len(info["polish_select_inputs"]) == 2 and info["polish_input_picked"] in (0, 1)
    assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok


def test_extra_objectives_refine_again_and_polish_from_both(ch3):
    sc = ch3
    pr = PlanningProblem.sample(sc, n_targets=60, n_guide=1, n_score=1, objective=G1_OBJECTIVE, seed=1)
    opts = dict(particles=4, iterations=1, max_iter=4, screen_iter=2, confirm_targets=200, polish_evaluations=12,
                polish_targets=200, polish_select_targets=400, patterns=("ladder",))
    r = get_planner("mpso-nlp", extra_objectives=("g1info",), polish_runs=2, **opts).plan(pr, rng=3)
    ex = r.stats.extra
    assert ex["extra_objectives"] == ["g1info"] and len(ex["extra_refined_scores"]) == 1
    assert len(ex["polish_select_inputs"]) == 2 and len(ex["polish_select_scores"]) == 2
    assert check_plan(r.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    again = get_planner("mpso-nlp", extra_objectives=("g1info",), polish_runs=2, **opts).plan(pr, rng=3)
    np.testing.assert_array_equal(r.plan.positions, again.plan.positions)
    for bad, match in ((dict(extra_objectives=("g1info",)), "polish_runs >= 2"),
                       (dict(extra_objectives=("repair",), polish_runs=2), "extra_objectives"),
                       (dict(extra_objectives={"g1info": 1}, polish_runs=2), "extra_objectives"),
                       (dict(extra_objectives=("g1info",), polish_runs=2, polish_evaluations=0), "polish_evaluations")):
        with pytest.raises(ValueError, match=match):
            get_planner("mpso-nlp", **bad)


def test_the_finish_runs_the_moves_it_is_given(park, monkeypatch):
    import solvers.polish as sp
    from solvers.nlp import _polish_step

    sc = park.with_rate(60)
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=2)
    lad = ladder_plan(sc, use_prior=True)
    kw = dict(moves=("shift",), runs=2, select_targets=900, finish=40)
    base, info = _polish_step(pr, lad, 30, 300, 5, **kw)
    calls = []
    real = sp.polish

    def spy(problem, plan, settings, **k):
        calls.append((settings.moves, settings.max_evaluations))
        return real(problem, plan, settings, **k)

    monkeypatch.setattr(sp, "polish", spy)
    other, info_s = _polish_step(pr, lad, 30, 300, 5, finish_moves=("swing", "turn"), **kw)
    assert calls == [(("shift",), 30), (("shift",), 30), (("swing", "turn"), 40)]
    assert info["polish_select_scores"] == info_s["polish_select_scores"]  # the same runs before the finish
    assert check_plan(other, sc.vehicles, sc.bounds, tol=1e-6).ok
    for bad in ([["shift"], ["loop"]], ("wiggle",)):
        with pytest.raises(ValueError, match="polish_finish_moves"):
            get_planner("mpso-nlp", polish_finish_moves=bad)


def test_polish_rounds_go_on_from_the_plan_kept_so_far(park, monkeypatch):
    """Round r polishes the plan kept after round r - 1 (fresh streams), and keeps its best run only if it beats
    that plan on the one selection sample; workers do not change the result; one round is the former polish."""
    import solvers.polish as sp
    from solvers.nlp import _polish_step

    sc = park.with_rate(60)
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=2)
    lad = ladder_plan(sc, use_prior=True)
    kw = dict(moves=[("shift",), ("swing", "turn")], runs=2, select_targets=900)
    one, info1 = _polish_step(pr, lad, 30, 300, 5, **kw)
    starts = []
    real = sp.polish

    def spy(problem, plan, settings, **k):
        starts.append(plan.positions.copy())
        return real(problem, plan, settings, **k)

    monkeypatch.setattr(sp, "polish", spy)
    three, info = _polish_step(pr, lad, 30, 300, 5, rounds=3, **kw)
    monkeypatch.setattr(sp, "polish", real)
    assert info["polish_select_scores"] == info1["polish_select_scores"]  # round 1 is the former polish
    assert info["polish_rounds"] == 3 and len(info["polish_round_scores"]) == 2
    assert len(starts) == 6 and info["polish_evaluations"] == 6 * 30
    best = max([info["polish_select_input"]] + info["polish_select_scores"])
    kept = one.positions
    np.testing.assert_array_equal(starts[2], kept)  # round 2 starts from round 1's plan
    np.testing.assert_array_equal(starts[3], kept)
    for r, (scores, k) in enumerate(zip(info["polish_round_scores"], info["polish_round_picked"])):
        assert len(scores) == 2
        if k >= 0:
            assert scores[k] == max(scores) > best
            best = scores[k]
        else:
            assert max(scores) <= best
        if r == 0:  # round 3 starts from what round 2 kept
            nxt = starts[4]
            assert np.array_equal(nxt, kept) == (k < 0)
    assert check_plan(three, sc.vehicles, sc.bounds, tol=1e-6).ok
    par, info_p = _polish_step(pr, lad, 30, 300, 5, rounds=3, workers=2, **kw)
    np.testing.assert_array_equal(par.positions, three.positions)
    info.pop("polish_time"), info_p.pop("polish_time")
    assert info_p == info
    with pytest.raises(ValueError, match="polish_rounds"):
        get_planner("mpso-nlp", polish_rounds=0)
    from solvers.polish import PolishSettings, polish_best_of

    st = [PolishSettings(n_targets=100, max_evaluations=5, moves=("shift",))] * 2
    with pytest.raises(ValueError, match="in every round"):  # checked before any run
        polish_best_of(pr, lad, st, rngs=[1, 2], select_rng=3, round_rngs=[[4, 5], [6]])


def test_polish_step_skips_a_plan_that_crosses_a_threat():
    from solvers.nlp import _polish_step

    sc = builtin_scenario("ch3-threats").with_rate(60)
    pr = PlanningProblem.sample(sc, n_targets=60, n_guide=1, n_score=1, objective=G1_OBJECTIVE, seed=0)
    lad = ladder_plan(sc, use_prior=True)  # the ladder crosses kill radii on this map
    plan, info = _polish_step(pr, lad, 16, 100, 0)
    assert plan is lad and info["polish_status"] == "skipped"


def test_the_last_iterate_of_a_budget_limited_round_is_confirmed_once(park):
    # 10 iterations recorded every 5: iterates 5 and 10, and the solve stops at 10 -- the returned point is
    # iterate 10, so the round confirms two distinct plans, not three (the last one twice)
    import solvers.nlp_model as nm

    sc = park
    pr = PlanningProblem.sample(sc, n_targets=200, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=4)
    warm = ladder_plan(sc, use_prior=True)
    seen = []
    solve = nm.TeamNLP.solve

    def spy(self, *a, **k):
        sol = solve(self, *a, **k)
        seen.append(sol)
        return sol

    nm.TeamNLP.solve = spy
    try:
        res = refine(pr, warm, RefineSettings(max_iter=10, rounds=1, confirm_every=5))
    finally:
        nm.TeamNLP.solve = solve
    (sol,) = seen
    assert sol.iterations == 10 and [it for it, _ in sol.iterates] == [5]
    assert res.confirmed == 2
