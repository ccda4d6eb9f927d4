"""The per-UAV stage-wise repair NLP (solvers.nlp_repair) behind repair_positions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from trajopt_sat.planning import UnknownOptionError
from solvers.nlp import _clear_of_threats, repair_positions
from solvers.nlp_repair import UavRepairNLP, compiler_available
from solvers.pso import initial_swarm, repair_geometric, waypoint_steps
from trajopt_sat import units
from trajopt_sat.scenario import Threat, builtin_scenario
from trajopt_sat.paths import Plan, check_plan


@pytest.fixture(scope="module")
def park():
    return builtin_scenario("park").with_rate(60)  # 121 samples: small and quick


@pytest.fixture(scope="module")
def park_threat(park):
    # a threat on the pursuit path of the first test swarm's first UAV, half way through the mission
    wps, steps = _swarm(park, 4, 2, spread=2500.0)
    Pg, _ = repair_geometric(park, wps, steps)
    c = Pg[0, 0, park.n_steps // 2]
    return park.with_threats([Threat((float(c[0]), float(c[1])), radius=1.0 * units.MILE)])


def _swarm(sc, n, seed, spread=1500.0):
    steps = waypoint_steps(sc.n_steps, 6)
    sw = initial_swarm(sc, n, seed) + np.random.default_rng(seed + 1).normal(0, spread, (n, 2, steps.size, 2))
    return sw, steps


def _check(sc, wps, steps, pos, head):
    Pg, _ = repair_geometric(sc, wps, steps)
    for b in range(wps.shape[0]):
        plan = Plan.from_headings(sc.vehicles, head[b], sc.dt)
        assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok
        np.testing.assert_allclose(plan.positions, pos[b], atol=1e-6)
        assert _clear_of_threats(sc, pos[b:b + 1])
        r = ((pos[b][:, steps] - wps[b]) ** 2).sum()
        r_geo = ((Pg[b][:, steps] - wps[b]) ** 2).sum()
        if _clear_of_threats(sc, Pg[b:b + 1]):
            assert r <= r_geo * (1 + 1e-9)
    return Pg


def test_block_flyable_and_nearer_than_pursuit(park):
    wps, steps = _swarm(park, 6, 0)
    pos, head = repair_positions(park, wps, steps)
    Pg = _check(park, wps, steps, pos, head)
    r = ((pos[:, :, steps] - wps) ** 2).sum(axis=(1, 2, 3))
    r_geo = ((Pg[:, :, steps] - wps) ** 2).sum(axis=(1, 2, 3))
    assert np.all(r < 0.8 * r_geo)  # the NLP does much better than pursuit here


def test_same_optimum_as_the_team_nlp(park):
    # the repair NLP is separable over UAVs: the per-UAV solves reach the team NLP's optimum
    wps, steps = _swarm(park, 3, 4)
    pos_u, _ = repair_positions(park, wps, steps)
    pos_t, _ = repair_positions(park, wps, steps, method="team")
    r_u = ((pos_u[:, :, steps] - wps) ** 2).sum(axis=(1, 2, 3))
    r_t = ((pos_t[:, :, steps] - wps) ** 2).sum(axis=(1, 2, 3))
    np.testing.assert_allclose(r_u, r_t, rtol=1e-2)


def test_threat_block_flyable_and_clear(park, park_threat):
    sc = park_threat
    wps, steps = _swarm(park, 4, 2, spread=2500.0)  # drawn without the threat
    Pg, _ = repair_geometric(sc, wps, steps)
    assert not all(_clear_of_threats(sc, Pg[b:b + 1]) for b in range(4))  # pursuit crosses the threat
    pos, head = repair_positions(sc, wps, steps)
    _check(sc, wps, steps, pos, head)


def test_ch3_threats_flyable_and_clear():
    sc = builtin_scenario("ch3-threats").with_rate(60)
    wps, steps = _swarm(sc, 2, 5)
    pos, head = repair_positions(sc, wps, steps)
    _check(sc, wps, steps, pos, head)


def test_deterministic_and_independent_of_the_batch(park, park_threat):
    sc = park_threat
    wps, steps = _swarm(park, 4, 2, spread=2500.0)
    a = repair_positions(sc, wps, steps)
    b = repair_positions(sc, wps, steps)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # a candidate's result (and whether it is flyable) does not depend on the batch it is repaired in
    for part in (wps[1:2], wps[2:4], wps[::-1]):
        c = repair_positions(sc, part, steps)
        for i in range(part.shape[0]):
            j = next(k for k in range(4) if np.array_equal(wps[k], part[i]))
            assert np.array_equal(a[0][j], c[0][i]) and np.array_equal(a[1][j], c[1][i])


@pytest.mark.skipif(not compiler_available(), reason="needs a C compiler")
def test_compiled_and_interpreted_models_agree(park):
    wps, steps = _swarm(park, 2, 9)
    pj, hj = repair_positions(park, wps, steps, jit=True)
    pi, hi = repair_positions(park, wps, steps, jit=False)
    _check(park, wps, steps, pi, hi)
    np.testing.assert_allclose(pj, pi, atol=1.0)  # metres


def test_other_back_end_on_the_same_model(park):
    wps, steps = _swarm(park, 1, 3)
    pos, head = repair_positions(park, wps, steps, solver="ipopt", jit=False)
    _check(park, wps, steps, pos, head)


def test_bad_options_are_named(park):
    wps, steps = _swarm(park, 1, 0)
    with pytest.raises(ValueError, match="method='blocky'"):
        repair_positions(park, wps, steps, method="blocky")
    for bad in ("yes", 1, 0.5):
        with pytest.raises(ValueError, match="jit"):
            repair_positions(park, wps, steps, jit=bad)
    with pytest.raises(UnknownOptionError, match="no_such_option"):
        repair_positions(park, wps, steps, options={"no_such_option": 1})
    with pytest.raises(ValueError, match="no_such_solver"):
        repair_positions(park, wps, steps, solver="no_such_solver")
    with pytest.raises(ValueError, match="waypoint steps"):
        UavRepairNLP(park, [5, 5], jit=False)


def test_compiled_repair_writes_nothing_to_the_working_directory(tmp_path, monkeypatch):
    """The JIT's generated C file and library go to a private temporary folder, never the user's directory."""
    if not compiler_available():
        pytest.skip("no C compiler: the interpreted model is used and nothing is compiled")
    sc = builtin_scenario("park").with_rate(60)
    monkeypatch.chdir(tmp_path)
    UavRepairNLP(sc, tuple(range(6, sc.n_steps, 6)), jit=True)
    wps, steps = _swarm(sc, 3, 2)
    repair_positions(sc, wps, steps, jit=True)  # solves too: derivative functions compile at their first call
    assert list(tmp_path.iterdir()) == []
    assert Path.cwd() == tmp_path
