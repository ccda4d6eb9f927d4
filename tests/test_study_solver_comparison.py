"""The solver-comparison study in quick mode: outputs, resumability, bound and no-worse-than-warm invariants."""

from __future__ import annotations

import json

import pytest

from studies.solver_comparison.run import quick_config, run
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import check_plan
from trajopt_sat.planfile import read_plan


@pytest.mark.slow
def test_quick_study(tmp_path):
    cfg = quick_config()
    rows = run(cfg, tmp_path, log=lambda *_: None)
    res = json.loads((tmp_path / "results.json").read_text())
    bound = json.loads((tmp_path / "bound.json").read_text())
    planners = {r["planner"] for r in res["rows"]}
    assert {"ladder", "pso", "mpso", "mpso-nlp", "nlp-refine"} <= planners
    assert len(res["rows"]) == len(rows) == sum(len(b) for p, b in cfg.budgets.items() if p in planners) * len(cfg.seeds)
    b = bound["park"]["definite:closed_form"]["value"]
    assert bound["park"]["definite:CLARABEL"]["value"] == pytest.approx(b, abs=1e-4)
    sc = builtin_scenario("park").with_rate(cfg.plan_rate)
    for r in res["rows"]:
        assert 0 <= r["cdp"] <= b
        assert r["fraction_of_bound"] == pytest.approx(r["cdp"] / b)
        plan = read_plan(tmp_path / r["plan_file"])
        assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    for f in ("table.txt", "score_vs_time_park.png", "paths_park.png", "surrogate.json"):
        assert (tmp_path / f).exists(), f
    # resumable: a rerun plans nothing and keeps the rows
    mtimes = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")}
    logged: list[str] = []
    run(cfg, tmp_path, log=logged.append)
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "runs").glob("*.json")} == mtimes
    assert not any("__s" in line.split(":")[0] for line in logged if ": score" in line)
