"""The Table 3.4 study in quick mode: keys, columns, threat clearance, ladder order, plan files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from studies.ch3_table34 import study
from trajopt_sat.evaluation import evaluate, kill_steps
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import check_plan, resample_plan
from trajopt_sat.planfile import read_plan
from trajopt_sat.planfile import plan_to_dict

SEED_KEYS = ("mpso-alpha1", "mpso-decaying", "mpso-threats", "ladder-prior", "ladder-noprior")
COLUMNS = ("G1", "G2", "detections", "observations", "obs_per_target")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch3_table34")
    code = study.main(["--quick", "--out", str(out), "--workers", "2"])
    return code, out, json.loads((out / "results.json").read_text())


def test_quick_study_runs_and_writes_its_outputs(quick):
    code, out, res = quick
    assert code == 0
    assert res["study"] == "ch3_table34" and res["quick"] is True
    for name in ("results.json", "table.md", "timings.json"):
        assert (out / name).is_file()
    text = json.dumps(res)
    assert "wall_time" not in text and "stage_s" not in text  # timings live in timings.json
    assert "total_s" in (out / "timings.json").read_text()
    figs = {p.name for p in (out / "figures").glob("*.png")}
    for f in ("fig_3_7_terrain", "fig_3_8_altitude", "fig_3_9_prior", "fig_3_10_sigma"):
        assert f"{f}.png" in figs
    for key in SEED_KEYS:
        assert any(name.endswith(f"_{key}.png") for name in figs), key


def test_rows_keys_and_columns(quick):
    _, _, res = quick
    rows = {r["key"]: r for r in res["rows"]}
    for key in SEED_KEYS + ("mpso-threats-seedGm",):
        assert key in rows
    cfg = study.QUICK
    from trajopt_sat.planning import available_planners

    nlp_keys = [f"{cfg.nlp_planner}-{s}" for s in ("alpha1", "decaying", "threats")]
    if cfg.nlp_planner in available_planners():
        assert all(k in rows for k in nlp_keys)
    else:
        assert sorted(m["path_set"] for m in res["missing_path_sets"]) == sorted(nlp_keys)
    for key, r in rows.items():
        for c in COLUMNS:
            assert math.isfinite(r[c]) and math.isfinite(r[f"{c}_se"]) and r[f"{c}_se"] >= 0, (key, c)
        assert r["runs"] == cfg.eval_chunks * cfg.runs_per_chunk
        assert r["targets_per_run"] == cfg.targets_per_run
        assert isinstance(r["uavs_lost"], int)
        if r["scenario"] == "ch3-threats":
            assert math.isfinite(r["G_s"]) and r["G_s"] <= r["G1"]
            assert r["G_s"] == pytest.approx(r["G1"] - 20_000.0 * r["uavs_lost"], rel=1e-12, abs=1e-6)
        else:
            assert r["G_s"] is None
        assert r["obs_per_target"] >= 1.0 and r["observations"] >= r["detections"] > 0
    assert set(res["seed_table_3_4"]) == set(study.SEED_TABLE_3_4)
    assert res["seed_table_3_4"]["opt_alpha1"]["G1"] == 5.2e12
    assert res["seed_table_3_4"]["ladder_noprior"]["observations"] == 663
    assert "g1_ratio_best_vs_ladder_prior" in res["checks"]


@pytest.mark.parametrize("key", ["mpso-threats", f"{study.QUICK.nlp_planner}-threats"])
def test_threat_aware_plan_never_enters_a_kill_radius(quick, key):
    _, out, res = quick
    if key not in {r["key"] for r in res["rows"]}:
        pytest.skip(f"{key} was not run (planner not registered)")
    sc = builtin_scenario("ch3-threats")
    plan = read_plan(out / "plans" / f"{key}.json")
    assert check_plan(plan, sc.vehicles, sc.bounds).ok
    fine = resample_plan(plan, sc.vehicles, 20)  # exact arcs every 0.5 s
    pos = fine.positions
    assert len(sc.threats) == 6
    for th in sc.threats:
        d = np.hypot(pos[..., 0] - th.position[0], pos[..., 1] - th.position[1])
        assert d.min() > th.radius
    ks, cost = kill_steps(plan.positions[None], sc, plan.times)
    assert (ks == plan.times.size).all() and cost.sum() == 0
    row = {r["key"]: r for r in res["rows"]}[key]
    assert row["uavs_lost"] == 0 and row["threat_clearance"]["min_margin_m"] > 0
    assert res["checks"][f"{key}: no UAV enters a kill radius"]["holds"]


def test_ladder_with_prior_beats_ladder_without(quick):
    _, _, res = quick
    rows = {r["key"]: r for r in res["rows"]}
    a, b = rows["ladder-prior"], rows["ladder-noprior"]
    for c in ("G1", "G2", "detections", "observations"):
        assert a[c] > b[c] + 2 * math.hypot(a[f"{c}_se"], b[f"{c}_se"]), c


def test_plan_files_are_flyable_on_the_evaluation_grid(quick):
    _, out, res = quick
    for r in res["rows"]:
        sc = builtin_scenario(r["scenario"])
        plan = read_plan(out / "plans" / f"{r['key']}.json")
        assert plan.times.size == sc.n_steps
        assert np.allclose(plan.times, sc.times)
        assert check_plan(plan, sc.vehicles, sc.bounds).ok


def test_eval_task_is_the_evaluator_on_the_chunk_targets():
    from solvers.patterns import ladder_plan

    sc = builtin_scenario("ch3")
    plan = ladder_plan(sc, use_prior=True)
    kw = dict(scenario="ch3", rate=360.0, duration_h=2.0, runs=2, targets_per_run=150, target_seed=123,
              crn_seed=9)
    got = study.eval_task(plan=plan_to_dict(plan), chunk=1, **kw)
    targets = sc.sample_targets(300, np.random.default_rng(123), id_offset=300)
    e = evaluate(plan, sc, targets, runs=2, seed=9)
    assert got["G1"] == e.per_run["G1"].tolist()
    assert got["G2"] == e.per_run["G2"].tolist()
    assert got["detections"] == e.per_run["detections"].tolist()
    # another chunk draws other targets
    other = study.eval_task(plan=plan_to_dict(plan), chunk=2, **kw)
    assert other["G1"] != got["G1"]
    agg = study.aggregate([other, got])
    assert agg["runs"] == 4
    assert agg["G1"] == pytest.approx(np.mean(got["G1"] + other["G1"]))
    assert agg["obs_per_target"] == pytest.approx(
        sum(got["observations"] + other["observations"]) / sum(got["detections"] + other["detections"]))


def test_config_validation():
    with pytest.raises(ValueError, match="whole number"):
        study.StudyConfig(opt_rate=100.0, eval_rate=360.0)
    with pytest.raises(ValueError, match="particles"):
        study.StudyConfig(particles=0)
