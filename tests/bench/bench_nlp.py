"""Timing of the CasADi NLP (pytest-benchmark; skipped in normal runs).

Run with::

    python -m pytest tests/bench/bench_nlp.py --benchmark-only -p no:cacheprovider -s

The reference size: 2 UAVs x 240 steps (2 h at 120 samples/h) x 500 guide
targets, the CDP surrogate with L-BFGS, IPOPT/MUMPS, from a ladder warm
start, 100 iterations at most. Aims: build <= 10 s once, solve <= 10 s.
A solve is only timed when it returns a usable status (never a failed solve).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from trajopt_sat.planning import PlanningProblem
from solvers.nlp import guide_targets, repair_positions
from solvers.nlp_model import TeamNLP, starts_of, target_columns
from solvers.patterns import ladder_plan
from solvers.pso import initial_swarm, waypoint_steps
from trajopt_sat.evaluation import CDP_OBJECTIVE, G1_OBJECTIVE
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import Plan, check_plan

pytestmark = pytest.mark.benchmark


def _setup(name: str, objective):
    sc = builtin_scenario(name).with_rate(120)
    pr = PlanningProblem.sample(sc, n_targets=500, n_guide=1, n_score=1, objective=objective, seed=0)
    ts, w = guide_targets(pr, 500, np.random.default_rng(0))
    return sc, pr, ts, w


@pytest.mark.parametrize("name,objective,kind", [("park", CDP_OBJECTIVE, "cdp"), ("ch3", G1_OBJECTIVE, "g1")])
def test_build(benchmark, name, objective, kind):
    sc, pr, ts, w = _setup(name, objective)
    nlp = benchmark.pedantic(lambda: TeamNLP(sc, kind, n_targets=ts.n, options={"max_iter": 100}),
                             rounds=1, iterations=1)
    print(f"\n{name} {kind}: build {nlp.build_time:.2f} s (2 UAVs x {sc.n_steps} steps x {ts.n} targets)")


@pytest.mark.parametrize("name,objective,kind", [("park", CDP_OBJECTIVE, "cdp"), ("ch3", G1_OBJECTIVE, "g1")])
def test_solve(benchmark, name, objective, kind):
    sc, pr, ts, w = _setup(name, objective)
    nlp = TeamNLP(sc, kind, n_targets=ts.n, options={"max_iter": 100})
    cols = target_columns(sc, ts, kind)
    warm = ladder_plan(sc)
    s0 = float(nlp.surrogate(warm.positions[None], cols, w, gradient=False)[0][0])
    p = nlp.params(starts_of(sc), columns=cols, weights=w, scale=100.0 / s0)
    w0 = nlp.layout.pack(warm.headings, warm.positions)
    sol = nlp.solve(w0, p)
    assert sol.status.ok, sol.return_status
    out = benchmark.pedantic(lambda: nlp.solve(w0, p), rounds=2, iterations=1)
    assert out.status.ok
    print(f"\n{name} {kind}: solve {out.solve_time:.2f} s, {out.iterations} iterations ({out.return_status}), "
          f"{1000 * out.solve_time / max(out.iterations, 1):.0f} ms/iteration")


@pytest.mark.parametrize("name", ["park", "ch3-threats"])
def test_repair_per_candidate(benchmark, name):
    # 128 particles perturbed like a PSO swarm; the model is built (and compiled) before timing
    sc = builtin_scenario(name).with_rate(120)
    steps = waypoint_steps(sc.n_steps, 6)
    B = 128
    swarm = initial_swarm(sc, B, 0) + np.random.default_rng(1).normal(0, 1500, (B, len(sc.vehicles), steps.size, 2))
    t0 = time.perf_counter()
    repair_positions(sc, swarm[:1], steps)
    build = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    pos, head = benchmark.pedantic(lambda: repair_positions(sc, swarm, steps), rounds=1, iterations=1)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    ok = sum(check_plan(Plan.from_headings(sc.vehicles, head[b], sc.dt), sc.vehicles, sc.bounds, tol=1e-6).ok
             for b in range(B))
    print(f"\n{name} repair: {B} particles in {wall:.2f} s ({1000 * wall / B:.1f} ms per particle, CPU {cpu:.2f} s; "
          f"build {build:.2f} s once), {ok}/{B} flyable (2 UAVs x {sc.n_steps} steps, {steps.size} waypoints)")
    assert ok == B
