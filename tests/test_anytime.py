"""The anytime default: mpso-nlp given only a Budget divides it over its stages (solvers.anytime)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from solvers.anytime import StageTermination, stage
from trajopt_sat.paths import check_plan
from trajopt_sat.planning import Budget, PlanningProblem, Status, Termination, get_planner

#: options that only make the planner's samples small, so a test runs in seconds (the budget still divides)
SMALL = {"confirm_targets": 1000, "polish_targets": 2000, "polish_select_targets": 4000, "max_guide_targets": 300}


def test_stage_termination_counts_in_the_parent_and_names_its_own_limit():
    parent = Termination(Budget(evaluations=100))
    st = StageTermination(parent, evaluations=10)
    st.spend(4)
    assert (st.evaluations, parent.evaluations) == (4, 4)
    assert st.reason() is None and st.remaining_evaluations() == 6
    st.spend(6)
    assert st.reason() is Status.EVALUATION_LIMIT and parent.reason() is None
    # the parent's limit binds a stage whose own is looser
    parent.spend(95)
    loose = StageTermination(parent, evaluations=50)
    assert loose.remaining_evaluations() == -5 and loose.reason() is Status.EVALUATION_LIMIT
    timed = StageTermination(Termination(Budget(seconds=100.0)), seconds=1e-9)
    assert timed.reason() is Status.TIME_LIMIT and timed.deadline <= time.perf_counter()
    # a stage's share is of the whole budget, its deadline inside the parent's
    whole = Termination(Budget(seconds=50.0, evaluations=1000))
    s = stage(whole, "refine")
    assert s.seconds == pytest.approx(0.18 * 50.0) and s.limit == 30 and s.deadline <= whole.deadline


def test_budget_split_is_checked():
    with pytest.raises(ValueError, match="budget_split"):
        get_planner("mpso-nlp", budget_split="sometimes")


def test_seconds_budget_is_honoured_and_named(ch3_short):
    """A test of the limit, not a timing benchmark: the plan comes within a generous slack of the budget (a
    stage stops at its next step: a swarm iteration, an NLP iteration, a polish batch, a model build)."""
    problem = PlanningProblem.sample(ch3_short, n_targets=100, seed=0)
    T, slack = 12.0, 45.0
    t0 = time.perf_counter()
    res = get_planner("mpso-nlp", **SMALL).plan(problem, rng=0, budget=Budget(seconds=T))
    elapsed = time.perf_counter() - t0
    assert elapsed <= T + slack
    assert res.status is Status.TIME_LIMIT
    assert check_plan(res.plan, ch3_short.vehicles, ch3_short.bounds, tol=1e-6).ok
    times = res.stats.extra["stage_times"]
    assert set(times) == {"starts", "refine", "polish"} and sum(times.values()) <= elapsed + 1e-6
    assert res.stats.extra["budget_seconds"] == T


def test_evaluation_budget_gives_one_plan_per_seed(ch3_short):
    problem = PlanningProblem.sample(ch3_short, n_targets=100, seed=1)
    b = Budget(evaluations=900)
    a = get_planner("mpso-nlp", **SMALL).plan(problem, rng=3, budget=b)
    c = get_planner("mpso-nlp", **SMALL).plan(problem, rng=3, budget=b)
    assert np.array_equal(a.plan.positions, c.plan.positions) and a.score == c.score
    assert a.stats.extra["polish_round_scores"] == c.stats.extra["polish_round_scores"]
    assert a.stats.extra["polish_rounds"] >= 1  # the polish had its share
    assert a.status is Status.EVALUATION_LIMIT and a.stats.evaluations <= 900 + 300  # one step's overshoot at most
    assert check_plan(a.plan, ch3_short.vehicles, ch3_short.bounds, tol=1e-6).ok
    d = get_planner("mpso-nlp", **SMALL).plan(problem, rng=4, budget=b)
    assert not np.array_equal(a.plan.positions, d.plan.positions)  # the seed matters


def test_no_budget_keeps_the_stages_of_the_options(ch3_short):
    """Without a budget (or with ``budget_split="off"``) the stages are the options' (no polish rounds)."""
    problem = PlanningProblem.sample(ch3_short, n_targets=60, seed=0)
    opts = dict(SMALL, particles=4, iterations=1, max_iter=4, screen_iter=2, polish_evaluations=0)
    res = get_planner("mpso-nlp", **opts).plan(problem, rng=0)
    off = get_planner("mpso-nlp", budget_split="off", **opts).plan(problem, rng=0,
                                                                     budget=Budget(evaluations=10**6))
    assert "stage_times" not in res.stats.extra and "stage_times" not in off.stats.extra
    assert np.array_equal(res.plan.positions, off.plan.positions)


def test_cli_budget_is_checked(tmp_path, capsys):
    from trajopt_sat.cli import main

    for bad in ("0", "-3", "nan", "inf", "soon"):
        with pytest.raises(SystemExit) as exc:
            main(["plan", "--planner", "ladder", "--out", str(tmp_path / "p.json"), "--budget", bad])
        assert exc.value.code == 2 and "argument --budget: must be a positive number of seconds" in \
            capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["run", "--budget", "-1", "--out", str(tmp_path)])
    assert exc.value.code == 2


def test_cli_plan_passes_the_budget(tmp_path, capsys):
    """``plan --budget`` is a Budget(seconds=...): a swarm of many iterations stops at it, and says so."""
    from trajopt_sat.cli import main
    from trajopt_sat.planfile import read_plan

    out = tmp_path / "p.json"
    argv = ["plan", "--planner", "pso", "--scenario", "ch3", "--out", str(out), "--budget", "1",
            "--iterations", "100000", "--particles", "8"]
    assert main(argv) == 0
    assert "status time_limit" in capsys.readouterr().out
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("ch3")
    assert check_plan(read_plan(out), sc.vehicles, sc.bounds).ok


def test_main_job_gives_an_anytime_planner_the_budget_alone(ch3):
    from trajopt_sat.cli import MAIN_JOB_EVALUATIONS, _main_job_options, _main_job_plan

    assert _main_job_plan("mpso-nlp", ch3, quick=False, seconds=None) == ({}, Budget(evaluations=MAIN_JOB_EVALUATIONS))
    assert _main_job_plan("mpso-nlp", ch3, quick=False, seconds=150.0) == ({}, Budget(seconds=150.0))
    # a planner that does not divide a budget keeps the main job's options, and gets the seconds as its limit
    opts, b = _main_job_plan("nlp-refine", ch3, quick=False, seconds=60.0)
    assert opts == _main_job_options("nlp-refine", ch3, rate=120) and b == Budget(seconds=60.0)
    assert _main_job_plan("mpso", ch3, quick=True, seconds=None) == ({"iterations": 3, "particles": 32}, None)


def test_polish_rounds_keep_a_round_only_when_it_wins_on_the_selection_sample(ch3_short):
    from solvers.patterns import ladder_plan
    from solvers.polish import PolishSettings, polish_rounds

    problem = PlanningProblem.sample(ch3_short, n_targets=60, seed=2)
    lad = ladder_plan(ch3_short)
    st = [PolishSettings(n_targets=800, max_evaluations=70), PolishSettings(n_targets=800, max_evaluations=70,
                                                                          moves=("shift", "loop"))]
    out = polish_rounds(problem, lad, st, round_rng=lambda r: [np.random.default_rng([r, i]) for i in range(2)],
                        select_rng=np.random.default_rng(9), select_targets=3000, max_rounds=3)
    assert len(out.round_scores) == 3 and out.stopped is Status.MAX_ITERATIONS
    assert out.score >= out.input_score and out.evaluations <= 3 * 2 * 70
    best = out.input_score
    for sc_r, k in zip(out.round_scores, out.round_kept):  # a round is kept only if it beats the plan kept so far
        assert (k >= 0) == (max(sc_r) > best)
        best = max(best, max(sc_r))
    assert out.score == pytest.approx(best, rel=1e-12)
    assert check_plan(out.plan, ch3_short.vehicles, ch3_short.bounds, tol=1e-6).ok
    with pytest.raises(ValueError, match="select_targets"):
        polish_rounds(problem, lad, st, round_rng=lambda r: [0, 1], select_rng=np.random.default_rng(0),
                      select_targets=0)
