"""Benchmarks of the PSO planners (pytest-benchmark; skipped unless ``--benchmark-enable``/``--benchmark-only``).

Run: ``pytest tests/bench/bench_pso.py --benchmark-only``. Budgets stated in the
project: the hiker study's 200 particles x 25 iterations for both variants
within ~20 s; Chapter 3 (120 samples/h, 2 UAVs, 2 h) with 256 particles x 20
iterations and 500-target sets within ~20 s. A failed solve is never timed as
a fast one: each run checks its status and flyability after timing.
"""

from __future__ import annotations

import numpy as np
import pytest

from trajopt_sat.planning import PlanningProblem, get_planner
from solvers.pso import initial_swarm
from trajopt_sat.evaluation import CDP_OBJECTIVE
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import check_plan


def _both(problem: PlanningProblem, particles: int, iterations: int) -> list:
    swarm = initial_swarm(problem, particles, np.random.default_rng(1))
    return [get_planner(name, particles=particles, iterations=iterations).plan(problem, rng=2, initial=swarm)
            for name in ("pso", "mpso")]


def _check(results, problem: PlanningProblem) -> None:
    sc = problem.scenario
    for r in results:
        assert r.success
        assert check_plan(r.plan, sc.vehicles, sc.bounds).ok
        assert r.history[-1] >= r.history[0]


@pytest.mark.benchmark(group="pso")
def test_bench_hiker_both_variants(benchmark) -> None:
    sc = builtin_scenario("park").with_rate(120)
    problem = PlanningProblem.sample(sc, n_targets=500, objective=CDP_OBJECTIVE, seed=0)
    results = benchmark.pedantic(_both, args=(problem, 200, 25), rounds=1, iterations=1)
    _check(results, problem)


@pytest.mark.benchmark(group="pso")
@pytest.mark.parametrize("name", ["pso", "mpso"])
def test_bench_ch3(benchmark, name) -> None:
    sc = builtin_scenario("ch3").with_rate(120)
    problem = PlanningProblem.sample(sc, n_targets=500, seed=0)
    planner = get_planner(name, particles=256, iterations=20, init_seed=1)
    result = benchmark.pedantic(planner.plan, args=(problem,), kwargs={"rng": 2}, rounds=1, iterations=1)
    _check([result], problem)
