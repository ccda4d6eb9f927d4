"""The peer baselines (solvers.peers): flyable plans, budgets, seeds, the evaluator's score, options."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap

import numpy as np
import pytest

# found, not imported: importing pyswarms outside a peer writes report.log into the working directory
if any(importlib.util.find_spec(m) is None for m in ("cma", "nevergrad", "pyswarms")):
    pytest.skip("the peers extra is not installed", allow_module_level=True)

from solvers import peers  # noqa: E402
from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE  # noqa: E402
from trajopt_sat.paths import check_plan  # noqa: E402
from trajopt_sat.planning import (Budget, PlanningProblem, Status, UnknownOptionError, get_planner,  # noqa: E402
                                  planner_class)
from trajopt_sat.scenario import get_scenario  # noqa: E402

PEERS = ("cma-es", "ngopt", "pyswarms", "de")
CLASSES = {"cma-es": peers.CMAESPlanner, "ngopt": peers.NGOptPlanner, "pyswarms": peers.PySwarmsPlanner,
           "de": peers.DEPlanner}


@pytest.fixture(scope="module")
def problems():
    """park (CDP) and Chapter 3 (G1) at 120 samples/h, small target sets."""
    out = {}
    for name, obj in (("park", CDP_OBJECTIVE), ("ch3", G1_OBJECTIVE)):
        sc = get_scenario(name).with_rate(120.0)
        out[name] = PlanningProblem.sample(sc, n_targets=60, n_guide=1, n_score=2, objective=obj, seed=0)
    return out


def _flyable(pr, res):
    sc = pr.scenario
    rep = check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6)
    assert rep.ok, rep.summary()
    assert np.asarray(res.plan.positions).shape == (len(sc.vehicles), sc.n_steps, 2)


@pytest.mark.parametrize("name", PEERS)
def test_registered_through_entry_points(name):
    assert planner_class(name) is CLASSES[name]
    assert planner_class(name).anytime and planner_class(name).takes_warm_start


@pytest.mark.parametrize("scenario", ["park", "ch3"])
@pytest.mark.parametrize("name", PEERS)
def test_evaluation_budget_flyable_plan_scored_by_the_evaluator(problems, scenario, name):
    pr = problems[scenario]
    res = get_planner(name, patterns=("ladder",)).plan(pr, rng=1, budget=Budget(evaluations=160))
    _flyable(pr, res)
    assert res.status is Status.EVALUATION_LIMIT
    # counted in plans x score sets; checked before every chunk of at most 128 plans
    assert 160 <= res.stats.evaluations - 1 <= 160 + 2 * peers.Search.chunk
    # the score is the evaluator's on the problem's score sets, the best of the history, never below the start
    assert res.score == pytest.approx(pr.score_plan(res.plan), rel=1e-12)
    assert res.score == pytest.approx(res.history[-1], rel=1e-12)
    assert np.all(np.diff(res.history) >= 0)
    ladder = get_planner("ladder").plan(pr)
    assert res.history[0] == pytest.approx(ladder.score, rel=1e-12)
    assert res.stats.extra["start"] == "ladder"


@pytest.mark.parametrize("name", PEERS)
def test_time_budget_stops_with_time_limit(problems, name):
    pr = problems["ch3"]
    res = get_planner(name, patterns=("ladder",)).plan(pr, rng=2, budget=Budget(seconds=1.5))
    _flyable(pr, res)
    assert res.status is Status.TIME_LIMIT
    assert res.score == pytest.approx(pr.score_plan(res.plan), rel=1e-12)


@pytest.mark.parametrize("name", ["cma-es", "ngopt", "pyswarms"])
def test_iteration_budget_stops_with_max_iterations(problems, name):
    pr = problems["park"]
    res = get_planner(name, patterns=("ladder",), **({"particles": 6} if name == "pyswarms" else {})).plan(
        pr, rng=0, budget=Budget(iterations=2))
    _flyable(pr, res)
    assert res.status is Status.MAX_ITERATIONS
    assert res.stats.iterations == 2


def test_de_iteration_option_stops_with_max_iterations(problems):
    pr = problems["park"]
    res = get_planner("de", patterns=("ladder",), popsize=1, iterations=2).plan(pr, rng=0)
    _flyable(pr, res)
    assert res.status is Status.MAX_ITERATIONS
    assert res.stats.iterations == 3  # the initial population and two generations


@pytest.mark.parametrize("name", PEERS)
def test_same_seed_same_plan_and_the_global_random_state_is_restored(problems, name):
    pr = problems["ch3"]
    np.random.seed(12345)
    np.random.random(3)
    before = np.random.get_state()
    plans = [get_planner(name, patterns=("ladder",)).plan(pr, rng=7, budget=Budget(evaluations=120)).plan
             for _ in range(2)]
    assert np.array_equal(plans[0].positions, plans[1].positions)
    after = np.random.get_state()
    assert np.array_equal(after[1], before[1]) and after[2:] == before[2:]


def test_ngopt_batches_and_its_choice_is_recorded(problems):
    pr = problems["ch3"]
    res = get_planner("ngopt", patterns=("ladder",), num_workers=8).plan(pr, rng=0, budget=Budget(evaluations=200))
    assert res.stats.extra["num_workers"] == 8
    assert res.stats.extra["ngopt_budget"] == (200 - 2) // 2  # the evaluations left after the start, over 2 sets
    assert isinstance(res.stats.extra["algorithm"], str) and res.stats.extra["algorithm"]


def test_default_start_is_the_best_pattern_plan(problems):
    """On the park the trail pattern beats the ladder on the score sets and is the start."""
    pr = problems["park"]
    res = get_planner("cma-es").plan(pr, rng=0, budget=Budget(evaluations=60))
    _flyable(pr, res)
    trail = get_planner("trail").plan(pr, rng=0)  # the peer's Generator of seed 0, no draw before it
    ladder = get_planner("ladder").plan(pr)
    assert trail.score > ladder.score
    assert res.stats.extra["start"] == "trail"
    assert res.history[0] == pytest.approx(trail.score, rel=1e-12)


def test_warm_start_competes_with_the_patterns(problems):
    pr = problems["ch3"]
    ladder = get_planner("ladder").plan(pr)
    res = get_planner("pyswarms", patterns=(), particles=4).plan(pr, rng=0, warm_start=ladder.plan,
                                                                 budget=Budget(iterations=1))
    assert res.stats.extra["start"] == "warm_start"
    assert res.history[0] == pytest.approx(ladder.score, rel=1e-12)
    with pytest.raises(ValueError, match="no start"):
        get_planner("pyswarms", patterns=()).plan(pr, rng=0, budget=Budget(iterations=1))


def test_no_network_and_no_files_written(tmp_path):
    """In a fresh process (the libraries imported by the peers themselves), nothing is downloaded while
    planning and no file (pycma's outcmaes/, PySwarms' report.log) lands in the working directory."""
    script = textwrap.dedent("""
        import socket

        def refuse(*a, **k):
            raise AssertionError("a peer opened a network connection")

        socket.socket.connect = refuse
        from trajopt_sat.planning import Budget, PlanningProblem, get_planner
        from trajopt_sat.scenario import get_scenario

        pr = PlanningProblem.sample(get_scenario("park").with_rate(120.0), n_targets=40, n_guide=1, n_score=1)
        for name, opts in (("cma-es", {}), ("ngopt", {}), ("pyswarms", {"particles": 4}), ("de", {"popsize": 1})):
            get_planner(name, patterns=("ladder",), **opts).plan(pr, rng=0, budget=Budget(evaluations=30))
        print("planned")
    """)
    r = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "planned" in r.stdout, r.stderr[-2000:]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", PEERS)
def test_unknown_option_raises(name):
    with pytest.raises(UnknownOptionError, match="bogus"):
        get_planner(name, bogus=1)


@pytest.mark.parametrize("name, option, value", [
    ("cma-es", "sigma0", -1.0), ("cma-es", "sigma0", 0.0), ("ngopt", "sigma", float("nan")),
    ("ngopt", "num_workers", 0), ("pyswarms", "particles", 0), ("pyswarms", "c1", -0.5), ("de", "popsize", 0),
    ("de", "waypoint_every", 0), ("cma-es", "iterations", 0), ("cma-es", "patterns", ("mpso",)),
    ("cma-es", "patterns", (3,)), ("cma-es", "patterns", (("ladder", {}, 1),)),
])
def test_bad_option_value_names_the_option(name, option, value):
    with pytest.raises(ValueError, match=option if option != "patterns" else "patterns"):
        get_planner(name, **{option: value})


@pytest.mark.parametrize("name, module", [("cma-es", "cma"), ("ngopt", "nevergrad"), ("pyswarms", "pyswarms")])
def test_missing_library_names_the_extra(name, module, monkeypatch):
    real = peers.importlib.util.find_spec
    monkeypatch.setattr(peers.importlib.util, "find_spec", lambda m, *a: None if m == module else real(m, *a))
    with pytest.raises(peers.MissingExtraError, match=r"trajopt_sat\[peers\]") as exc:
        get_planner(name)
    assert module in str(exc.value) and isinstance(exc.value, ValueError)
