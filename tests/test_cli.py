"""The command line: evaluate, plan, run, errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from solvers.patterns import ladder_plan
from trajopt_sat.cli import main
from trajopt_sat.planfile import read_plan
from trajopt_sat.planfile import plan_to_dict, save_plan


@pytest.fixture(scope="module")
def ladder_file(tmp_path_factory, ch3):
    p = tmp_path_factory.mktemp("plans") / "ladder.json"
    save_plan(ladder_plan(ch3, use_prior=True), p, length_unit="nmi")
    return p


def test_evaluate_prints_table(ladder_file, capsys, tmp_path):
    out = tmp_path / "m.json"
    assert main(["evaluate", str(ladder_file), "--targets", "200", "--runs", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for col in ("G1", "G2", "dets", "obs", "obs/target", "CDP"):
        assert col in text
    row = json.loads(out.read_text())
    assert row["runs"] == 3 and row["targets_per_run"] == 200
    assert 0 < row["cdp"] < 1


def test_evaluate_csv_plan(ch3, tmp_path, capsys):
    p = save_plan(ladder_plan(ch3, use_prior=False), tmp_path / "l.csv", length_unit="km")
    assert main(["evaluate", str(p), "--targets", "100", "--runs", "1"]) == 0
    assert "l.csv" in capsys.readouterr().out


@pytest.mark.parametrize("content", ["{not json", '{"uavs": []}', "uav,t,x\n"])
def test_bad_plan_file_exit_2(tmp_path, capsys, content):
    f = tmp_path / ("bad.csv" if content.startswith("uav") else "bad.json")
    f.write_text(content)
    assert main(["evaluate", str(f)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("trajopt-sat: error:")


def test_missing_plan_file_exit_2(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "nope.json")]) == 2
    assert "cannot be read" in capsys.readouterr().err


def test_unflyable_plan_exit_2(ch3, tmp_path, capsys):
    plan = ladder_plan(ch3)
    d = plan_to_dict(plan)
    d["uavs"][0]["x"][100] += 3000.0
    f = tmp_path / "jump.json"
    f.write_text(json.dumps(d))
    assert main(["evaluate", str(f), "--targets", "50", "--runs", "1"]) == 2
    assert "not flyable" in capsys.readouterr().err


def test_plan_ladder_and_unknown(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["plan", "--planner", "ladder", "--scenario", "ch3", "--out", str(out)]) == 0
    plan = read_plan(out)
    assert len(plan.paths) == 2 and len(plan.times) == 721 and plan.times[-1] == 7200.0
    assert main(["plan", "--planner", "no-such", "--out", str(out)]) == 2
    assert "unknown planner" in capsys.readouterr().err
    assert main(["plan", "--planner", "ladder", "--out", str(out), "--option", "colour=red"]) == 2
    assert "colour" in capsys.readouterr().err
    assert main(["plan", "--planner", "ladder", "--scenario", "mars", "--out", str(out)]) == 2
    assert "mars" in capsys.readouterr().err


def test_planners_lists_ladders(capsys):
    assert main(["planners"]) == 0
    names = capsys.readouterr().out.split()
    assert "ladder" in names and "ladder-noprior" in names
    assert main(["planners", "-v"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()}
    assert "solvers.pso.MPSOPlanner" in lines["mpso"] and "takes_initial_swarm" in lines["mpso"]
    assert "is_pattern" in lines["ladder"] and "anytime" not in lines["ladder"]


def test_run_no_planner_quick(tmp_path, capsys):
    assert main(["run", "--no-planner", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "ladder with prior" in out and "ladder without prior" in out
    for f in ("table.txt", "results.json", "map.png", "paths.png"):
        assert (tmp_path / f).stat().st_size > 0
    res = json.loads((tmp_path / "results.json").read_text())
    assert res["ladder with prior"]["G1"] > res["ladder without prior"]["G1"]


def test_console_entry_point():
    r = subprocess.run([sys.executable, "-m", "trajopt_sat.cli", "planners"], capture_output=True, text=True)
    assert r.returncode == 0 and "ladder" in r.stdout


def test_main_job_polishes_on_the_evaluation_grid():
    from trajopt_sat.cli import _main_job_options, _scenario

    ch3 = _scenario("ch3")  # looks every 10 s, planned at 120 samples/h (30 s)
    import os

    assert _main_job_options("mpso-nlp", ch3, rate=120) == {
        "polish_upsample": 3,
        "polish_moves": (("shift", "swing", "turn", "waypoint"), ("shift", "swing", "turn", "waypoint", "loop")),
        "polish_evaluations": 2000, "polish_targets": 20_000, "polish_runs": 2, "polish_rounds": 3,
        "polish_finish": 300, "polish_workers": min(2, os.cpu_count() or 1)}
    assert _main_job_options("mpso", ch3, rate=120) == {}  # no polish
    assert _main_job_options("mpso-nlp", ch3, rate=50) == {}  # 72 s: not a whole number of looks
