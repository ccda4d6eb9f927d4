"""The evaluator-level polish: flyable, threat-clear, never worse, reproducible, and it finds a missed cluster."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajopt_sat.planning import PlanningProblem, Status
from solvers.nlp import _clear_of_threats
from solvers.nlp_model import starts_of
from solvers.polish import (LOOP_SIZES, PolishPlanner, PolishSettings, _integrate, _loop_cuts, _loop_increments,
                            _turn_limits, polish, polish_sample)
from trajopt_sat import units
from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE, score_batch
from trajopt_sat.scenario import Threat, builtin_scenario
from trajopt_sat.targets import TargetSet
from trajopt_sat.paths import Plan, check_plan


@pytest.fixture(scope="module")
def tiny_park():
    """The park cut to 20 minutes at 120 samples/h (41 samples)."""
    return builtin_scenario("park", samples_per_hour=120).replace(duration=20 * units.MIN)


def straight_plan(sc) -> Plan:
    h = np.array([[v.heading] * sc.n_steps for v in sc.vehicles])
    plan = Plan.from_headings(sc.vehicles, h, sc.dt)
    assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    return plan


def cluster(template: TargetSet, centre, n: int = 100, spread: float = 300.0, seed: int = 0,
            id_offset: int = 7_000_000) -> TargetSet:
    """``n`` stationary targets scattered (uniform, +-spread m) around ``centre``, on ``template``'s grid."""
    rng = np.random.default_rng(seed)
    xy = np.asarray(centre, float) + rng.uniform(-spread, spread, size=(n, 2))
    K = template.n_steps
    pos = np.broadcast_to(xy.astype(np.float32), (K, n, 2)).copy()
    return TargetSet(template.times, pos, np.zeros((K, n), dtype=np.int8), np.zeros(n, dtype=bool),
                     id_offset + np.arange(n, dtype=np.int64), np.zeros(n))


def beside_track(sc, plan: Plan, uav: int, step: int, offset: float) -> np.ndarray:
    """A point ``offset`` m to the left of UAV ``uav``'s track at sample ``step``."""
    p = plan.positions[uav, step]
    h = plan.headings[uav, step]
    return p + offset * np.array([-math.sin(h), math.cos(h)])


def cdp_problem(sc, seed: int = 0) -> PlanningProblem:
    return PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, objective=CDP_OBJECTIVE, seed=seed)


# ---------------------------------------------------------------------------
# behaviour


def test_moves_the_track_to_a_missed_cluster(tiny_park):
    sc = tiny_park
    plan = straight_plan(sc)
    pb = cdp_problem(sc)
    r = sc.sensor.radius
    ts = cluster(pb.score_sets[0], beside_track(sc, plan, 0, sc.n_steps // 2, 1.4 * r))
    before = score_batch(plan.positions[None], sc, ts, objective=CDP_OBJECTIVE).cdp[0]
    assert before == 0.0
    res = polish(pb, plan, targets=ts, rng=1, max_evaluations=400)
    assert res.initial_score == 0.0
    assert res.score > 0.9  # (nearly) the whole cluster is now in view
    assert res.accepted >= 1 and res.status is not Status.NOT_IMPROVED
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    after = score_batch(res.plan.positions[None], sc, ts, objective=CDP_OBJECTIVE, seed=pb.seed).cdp[0]
    assert after == pytest.approx(res.score)
    assert res.history[0] == 0.0 and res.history[-1] == res.score
    assert all(b >= a for a, b in zip(res.history, res.history[1:]))


def test_never_worse_and_deterministic(tiny_park):
    sc = tiny_park
    pb = cdp_problem(sc, seed=3)
    plan = straight_plan(sc)
    a = polish(pb, plan, n_targets=1500, max_evaluations=160, rng=5)
    b = polish(pb, plan, n_targets=1500, max_evaluations=160, rng=np.random.default_rng(5))
    assert a.score >= a.initial_score
    assert a.evaluations <= 160
    assert np.array_equal(a.plan.positions, b.plan.positions)
    assert a.history == b.history and a.accepted == b.accepted
    assert check_plan(a.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    c = polish(pb, plan, n_targets=1500, max_evaluations=160, rng=6)
    assert c.initial_score != a.initial_score  # another rng: another polish sample


def test_not_improved_returns_the_input(tiny_park):
    sc = tiny_park
    pb = cdp_problem(sc)
    plan = straight_plan(sc)
    far = cluster(pb.score_sets[0], (sc.bounds[1] - 1000.0, sc.bounds[3] - 1000.0))  # out of reach in 20 min
    res = polish(pb, plan, targets=far, max_evaluations=100)
    assert res.status is Status.NOT_IMPROVED
    assert res.plan is plan and res.accepted == 0 and res.score == res.initial_score == 0.0


def test_wall_time_budget_stops_between_rounds(tiny_park):
    pb = cdp_problem(tiny_park)
    plan = straight_plan(tiny_park)
    res = polish(pb, plan, n_targets=200, max_seconds=1e-9)  # spent on scoring the input
    assert res.rounds == 0 and res.evaluations == 1
    assert res.status is Status.NOT_IMPROVED and "time_limit" in res.message and res.plan is plan


def test_threats_are_never_entered(tiny_park):
    # a threat beside the track with the targets inside it: the polish is drawn towards it
    sc0 = tiny_park
    plan = straight_plan(sc0)
    centre = beside_track(sc0, plan, 0, sc0.n_steps // 2, 4000.0)
    sc = sc0.with_threats([Threat(tuple(centre), radius=2500.0, cost=0.0)])
    pb = cdp_problem(sc)
    ts = cluster(pb.score_sets[0], centre, spread=1500.0)
    res = polish(pb, plan, targets=ts, rng=2, max_evaluations=300)
    assert res.rejected > 0
    assert res.score >= res.initial_score
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert _clear_of_threats(sc, res.plan.positions)


def test_ch3_threats_g1():
    sc = builtin_scenario("ch3-threats", samples_per_hour=120).replace(duration=20 * units.MIN)
    pb = PlanningProblem.sample(sc, n_targets=200, n_guide=1, n_score=1, objective=G1_OBJECTIVE, seed=1)
    plan = straight_plan(sc)
    assert _clear_of_threats(sc, plan.positions)
    res = polish(pb, plan, n_targets=1000, max_evaluations=120, rng=0)
    assert res.score >= res.initial_score
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert _clear_of_threats(sc, res.plan.positions)


def test_waypoint_moves_reach_a_missed_cluster(tiny_park):
    sc = tiny_park
    plan = straight_plan(sc)
    pb = cdp_problem(sc)
    ts = cluster(pb.score_sets[0], beside_track(sc, plan, 0, sc.n_steps // 2, 1.4 * sc.sensor.radius))
    res = polish(pb, plan, targets=ts, rng=1, max_evaluations=400, moves=("waypoint",), waypoint_every=4)
    assert res.initial_score == 0.0 and res.score > 0.5
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    after = score_batch(res.plan.positions[None], sc, ts, objective=CDP_OBJECTIVE, seed=pb.seed).cdp[0]
    assert after == pytest.approx(res.score)


def test_waypoint_moves_never_worse_deterministic_and_clear_of_threats(tiny_park):
    sc0 = tiny_park
    plan = straight_plan(sc0)
    centre = beside_track(sc0, plan, 0, sc0.n_steps // 2, 4000.0)
    sc = sc0.with_threats([Threat(tuple(centre), radius=2500.0, cost=0.0)])
    pb = cdp_problem(sc, seed=2)
    ts = cluster(pb.score_sets[0], centre, spread=1500.0)
    kw = dict(targets=ts, max_evaluations=300, moves=("shift", "waypoint"), waypoint_every=3)
    a = polish(pb, plan, rng=4, **kw)
    b = polish(pb, plan, rng=np.random.default_rng(4), **kw)
    assert np.array_equal(a.plan.positions, b.plan.positions) and a.history == b.history
    assert a.score >= a.initial_score
    assert check_plan(a.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert _clear_of_threats(sc, a.plan.positions)


def _one_uav(sc, inc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (K, 2) and headings (K,) of UAV 0 flying the heading increments ``inc``."""
    lim = _turn_limits(sc)
    both = np.stack([inc] + [np.zeros_like(inc)] * (len(sc.vehicles) - 1))
    pos, hd = _integrate(sc, both[None], starts_of(sc), lim)
    return pos[0, 0], hd[0, 0]


def test_loop_insert_delays_the_track_and_the_cut_undoes_it():
    sc = builtin_scenario("ch3", samples_per_hour=120).replace(duration=40 * units.MIN)
    K, lim = sc.n_steps, float(_turn_limits(sc)[0])
    inc = 0.3 * lim * np.sin(np.arange(K - 1) / 5.0)
    pos, _ = _one_uav(sc, inc)
    c0 = 10
    for size, f in enumerate(LOOP_SIZES):
        n = int(math.ceil(2 * math.pi / lim * (1 + 1e-9) * f))
        ins = _loop_increments(inc, c0, size, True, lim, 0.0, pos)
        assert ins.shape == inc.shape and np.all(np.abs(ins) <= lim)
        assert abs(ins[c0:c0 + n].sum() - 2 * math.pi) < 1e-9  # one whole turn at a constant rate
        p2, _ = _one_uav(sc, ins)
        # the loop closes where it began, and the rest is the same track n steps later
        assert np.allclose(p2[:c0 + 1], pos[:c0 + 1], atol=1e-9)
        assert np.allclose(p2[c0 + n:], pos[c0:K - n], atol=1e-6)
        # cutting the loop gives the track back, the freed steps circling at the limit at the end
        cut = _loop_increments(ins, c0, size, False, lim, 1.0, p2)
        assert np.allclose(cut[:K - 1 - n], inc[:K - 1 - n], atol=1e-9)
        assert np.allclose(np.abs(cut[K - 1 - n:]), lim)
        p3, _ = _one_uav(sc, cut)
        assert np.allclose(p3[:K - n], pos[:K - n], atol=1e-6)
        # the cut starts the move may draw: the inserted loop's, and only steps whose cut closes within the chord
        starts = _loop_cuts(ins, p2, 1.0)
        assert c0 in starts
        for c in starts:
            assert _loop_increments(ins, int(c), size, False, lim, 1.0, p2) is not None
        for c in sorted(set(range(K - 1)) - set(starts.tolist())):
            assert _loop_increments(ins, c, size, False, lim, 1.0, p2) is None
    assert _loop_cuts(inc, pos, 1e9).size == 0  # no whole turn anywhere


def test_loop_cut_needs_a_whole_turn_within_the_chord():
    sc = builtin_scenario("ch3", samples_per_hour=120).replace(duration=40 * units.MIN)
    K, lim = sc.n_steps, float(_turn_limits(sc)[0])
    gentle = 0.3 * lim * np.sin(np.arange(K - 1) / 5.0)  # never a whole turn
    pos, _ = _one_uav(sc, gentle)
    assert _loop_increments(gentle, 5, 0, False, lim, 1e9, pos) is None
    # a whole turn that does not close: half at the limit, half at half the limit (a chord of km)
    spiral = np.zeros(K - 1)
    spiral[5:8] = lim
    spiral[8:14] = 0.5 * lim
    pos, _ = _one_uav(sc, spiral)
    chord = float(np.hypot(*(pos[14] - pos[5])))
    assert chord > 1000.0
    assert _loop_increments(spiral, 5, 0, False, lim, 0.5 * chord, pos) is None
    cut = _loop_increments(spiral, 5, 0, False, lim, 2 * chord, pos)
    assert cut is not None and cut.shape == spiral.shape and np.all(np.abs(cut) <= lim)
    # the rest of the track keeps its headings (mod 2 pi) and comes 8 or 9 steps earlier
    h_old = np.cumsum(spiral)
    h_new = np.cumsum(cut)
    freed = K - 1 - np.flatnonzero(np.abs(cut) < lim * 0.999).max() - 1
    assert freed in (8, 9)
    assert np.allclose(np.angle(np.exp(1j * (h_new[14 - freed:K - 1 - freed] - h_old[14:]))), 0.0, atol=1e-9)


def test_loop_moves_loiter_over_a_cluster_never_worse_and_flyable(tiny_park):
    """On G1 a loop over a cluster on the track keeps it in view longer: the loop move finds that gain."""
    sc = tiny_park
    plan = straight_plan(sc)
    pb = PlanningProblem.sample(sc, n_targets=50, n_guide=1, n_score=1, objective=G1_OBJECTIVE, seed=0)
    ts = cluster(pb.score_sets[0], plan.positions[0, 8], spread=200.0)
    kw = dict(targets=ts, max_evaluations=200, moves=("loop",))
    a = polish(pb, plan, rng=3, **kw)
    b = polish(pb, plan, rng=np.random.default_rng(3), **kw)
    assert np.array_equal(a.plan.positions, b.plan.positions) and a.history == b.history
    assert a.accepted >= 1 and a.score > 1.05 * a.initial_score
    assert check_plan(a.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    after = score_batch(a.plan.positions[None], sc, ts, objective=G1_OBJECTIVE, seed=pb.seed).g[0]
    assert after == pytest.approx(a.score)


def test_check_sample_gates_acceptance(tiny_park):
    sc = tiny_park
    pb = cdp_problem(sc, seed=3)
    plan = straight_plan(sc)
    kw = dict(n_targets=1500, max_evaluations=160, check_targets=1500)
    a = polish(pb, plan, rng=5, **kw)
    b = polish(pb, plan, rng=5, **kw)
    assert np.array_equal(a.plan.positions, b.plan.positions) and a.history == b.history
    assert a.score >= a.initial_score
    assert check_plan(a.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    # without the check the polish sample and the moves are the same streams: same input score
    c = polish(pb, plan, rng=5, n_targets=1500, max_evaluations=160)
    assert c.initial_score == a.initial_score


def test_min_z_gates_acceptance(tiny_park):
    sc = tiny_park
    pb = cdp_problem(sc, seed=3)
    plan = straight_plan(sc)
    a = polish(pb, plan, n_targets=1500, max_evaluations=160, rng=5, min_z=2.0)
    assert a.score >= a.initial_score and check_plan(a.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    loose = polish(pb, plan, n_targets=1500, max_evaluations=160, rng=5)
    assert a.initial_score == loose.initial_score  # the same polish sample
    none = polish(pb, plan, n_targets=1500, max_evaluations=160, rng=5, min_z=1e9)
    assert none.status is Status.NOT_IMPROVED and none.plan is plan


def test_polish_sample_ids_are_apart(tiny_park):
    pb = cdp_problem(tiny_park)
    ts = polish_sample(pb, 300, np.random.default_rng(0))
    own = np.concatenate([s.ids for s in pb.guide_sets + pb.score_sets])
    assert ts.n == 300 and ts.n_steps == tiny_park.n_steps
    assert ts.ids.min() > own.max()


def test_planner(tiny_park):
    pb = cdp_problem(tiny_park)
    res = PolishPlanner(max_evaluations=60, n_targets=500, warm="ladder").plan(pb, rng=0)
    assert res.success and res.stats.planner == "polish"
    assert check_plan(res.plan, tiny_park.vehicles, tiny_park.bounds, tol=1e-6).ok


def test_upsampled_positions_are_the_exact_resampled_plan(tiny_park):
    from solvers.polish import upsampled
    from trajopt_sat.paths import resample_plan

    sc = tiny_park
    plan = polish(cdp_problem(sc), straight_plan(sc), n_targets=300, max_evaluations=60, rng=2).plan  # turns
    fine = resample_plan(plan, sc.vehicles, 3)
    P = upsampled(sc, plan.headings[None], 3)[0]
    assert P.shape == fine.positions.shape and np.abs(P - fine.positions).max() < 1e-6
    assert np.abs(upsampled(sc, plan.headings[None], 1)[0] - plan.positions).max() < 1e-6


def test_upsample_scores_on_the_finer_grid(tiny_park):
    from trajopt_sat.paths import resample_plan

    sc = tiny_park
    pb = cdp_problem(sc)
    plan = straight_plan(sc)
    fine = sc.replace(dt=sc.dt / 3)
    r = sc.sensor.radius
    ts = cluster(fine.sample_targets(10, np.random.default_rng(0)), beside_track(sc, plan, 0, sc.n_steps // 2, 1.4 * r))
    res = polish(pb, plan, targets=ts, rng=1, max_evaluations=300, upsample=3)
    assert res.initial_score == 0.0 and res.score > 0.9
    assert res.plan.positions.shape == plan.positions.shape  # the result stays on the problem's grid
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    after = score_batch(resample_plan(res.plan, sc.vehicles, 3).positions[None], fine, ts, objective=CDP_OBJECTIVE,
                        seed=pb.seed).cdp[0]
    assert after == pytest.approx(res.score)
    with pytest.raises(ValueError, match="steps"):  # targets on the problem's grid, scored on the finer one
        polish(pb, plan, targets=pb.score_sets[0], upsample=3)


def test_resampled_polish_is_never_worse_on_its_last_sample_and_deterministic(tiny_park):
    sc = tiny_park
    pb = cdp_problem(sc, seed=3)
    plan = straight_plan(sc)
    a = polish(pb, plan, n_targets=1500, max_evaluations=200, rng=5, resample_every=1)
    b = polish(pb, plan, n_targets=1500, max_evaluations=200, rng=5, resample_every=1)
    assert a.score >= a.initial_score and a.evaluations <= 200 + 1
    assert np.array_equal(a.plan.positions, b.plan.positions) and a.history == b.history
    assert check_plan(a.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    with pytest.raises(ValueError, match="resample_every"):
        polish(pb, plan, targets=pb.score_sets[0], resample_every=2)


# ---------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("field, value", [
    ("n_targets", 0), ("n_targets", True), ("batch_size", 2.5), ("max_evaluations", -1),
    ("max_seconds", 0.0), ("max_seconds", float("nan")), ("initial_step", float("inf")),
    ("min_step", -1.0), ("max_step", "big"), ("grow", 1.0), ("shrink", 1.5), ("shrink", 0.0),
    ("widths", ()), ("widths", (300.0, -1.0)), ("moves", ("wiggle",)), ("moves", ()),
    ("combine", 0), ("min_gain", -0.1), ("restarts", -1), ("waypoint_every", 0), ("waypoint_every", 1.5),
    ("check_targets", -1), ("check_targets", 2.0), ("check_top", 0), ("min_z", -1.0), ("min_z", float("nan")),
    ("upsample", 0), ("upsample", 1.5), ("resample_every", -1), ("resample_every", True),
])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        PolishSettings(**{field: value})


def test_bad_input(tiny_park):
    sc = tiny_park
    pb = cdp_problem(sc)
    plan = straight_plan(sc)
    with pytest.raises(ValueError, match="initial_step"):
        PolishSettings(initial_step=10.0, min_step=20.0)
    with pytest.raises(ValueError, match="unknown polish setting"):
        polish(pb, plan, batchsize=4)
    with pytest.raises(ValueError, match="max_evaluations"):
        polish(pb, plan, max_evaluations=0)
    bad = Plan.from_headings(sc.vehicles, plan.headings + np.arange(sc.n_steps) * 4.0, sc.dt)  # 4 rad a step: too fast
    with pytest.raises(ValueError, match="not flyable"):
        polish(pb, bad)
    coarse = builtin_scenario("park", samples_per_hour=60).replace(duration=20 * units.MIN)
    with pytest.raises(ValueError, match="steps"):
        polish(pb, plan, targets=coarse.sample_targets(10, np.random.default_rng(0)))
    centre = plan.positions[0, 10]
    threatened = PlanningProblem(sc.with_threats([Threat(tuple(centre), radius=500.0)]), pb.guide_sets,
                                 pb.score_sets, CDP_OBJECTIVE, 0)
    with pytest.raises(ValueError, match="threat"):
        polish(threatened, plan)
