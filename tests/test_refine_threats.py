"""Threat-aware refinement: the iterates the NLP keeps out of kill radii are confirmed clear of them."""

from __future__ import annotations

import numpy as np

from solvers.nlp import RefineSettings, _clear_of_threats, refine, repair_plan
from solvers.patterns import ladder_plan
from trajopt_sat.evaluation import G1_OBJECTIVE
from trajopt_sat.paths import check_plan
from trajopt_sat.planning import PlanningProblem
from trajopt_sat.scenario import Threat, builtin_scenario


def test_most_iterates_on_a_threat_map_are_confirmed():
    """Chapter 3's six SAM sites widened by 250 m as Table 3.4 plans with them, at 60 samples/h: the solver's
    iterates before convergence do not meet the arc constraints, and re-integrated from their headings they
    drift into kill radii their positions keep out of (on Table 3.4's planning grid 2 of 8 survived that way).
    Confirmed as their positions repaired under the NLP's keep-out, at least 3 in 4 survive here, every plan
    kept is flyable and clear of every (widened) kill radius."""
    base = builtin_scenario("ch3-threats").with_rate(60)
    sc = base.with_threats([Threat(t.position, t.radius + 250.0, 1e12, t.appears_at) for t in base.threats])
    pr = PlanningProblem.sample(sc, n_targets=150, objective=G1_OBJECTIVE, seed=0)
    warm = repair_plan(sc, ladder_plan(sc).positions)  # the ladder crosses kill radii; its repair does not
    assert _clear_of_threats(sc, warm.positions[None])
    res = refine(pr, warm, RefineSettings(max_iter=24, rounds=2, confirm_every=3, max_guide_targets=450))
    recorded, confirmed = sum(res.recorded_per_round), sum(res.confirmed_per_round)
    assert recorded >= 8 and res.confirmed == confirmed
    assert confirmed >= 0.75 * recorded, (res.recorded_per_round, res.confirmed_per_round)
    assert sum(res.repaired_per_round) >= 1  # the repair is what kept some of them
    assert check_plan(res.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert _clear_of_threats(sc, res.plan.positions[None])
    assert res.score >= res.warm_score
    assert np.isfinite(res.score)
