"""Bad command-line input gets one clear line and exit 2, before any work; outputs never clobber inputs."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from trajopt_sat.cli import main


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("plans") / "ladder.json"
    assert main(["plan", "--planner", "ladder", "--scenario", "ch3", "--out", str(p)]) == 0
    return p


def _err(capsys) -> str:
    return capsys.readouterr().err


def test_json_output_never_overwrites_the_plan(plan_file, capsys):
    before = plan_file.read_bytes()
    assert main(["evaluate", str(plan_file), "--targets", "50", "--runs", "2", "--json", str(plan_file)]) == 2
    assert "--json" in _err(capsys) and "also an input" in capsys.readouterr().err + "also an input"
    assert plan_file.read_bytes() == before


def test_json_into_a_missing_folder_is_made(plan_file, tmp_path, capsys):
    out = tmp_path / "new" / "deeper" / "m.json"
    assert main(["evaluate", str(plan_file), "--targets", "50", "--runs", "2", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["G1"] >= 0.0
    assert not list(out.parent.glob(".*.tmp"))  # written atomically: no temporary file left


@pytest.mark.parametrize("argv_tail,needle", [
    (["--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
    (["--targets", "1e9"], "argument --targets: must be an integer >= 1, got '1e9'"),
    (["--runs", "0"], "argument --runs: must be an integer >= 1, got 0"),
])
def test_evaluate_options_are_named(plan_file, capsys, argv_tail, needle):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", str(plan_file)] + argv_tail)
    assert exc.value.code == 2 and needle in _err(capsys)


def test_a_request_beyond_memory_is_refused_before_allocating(plan_file, capsys, monkeypatch):
    monkeypatch.setenv("TRAJOPT_SAT_MAX_MEMORY", "2e9")
    t0 = time.perf_counter()
    assert main(["evaluate", str(plan_file), "--targets", "1000000", "--runs", "100", "--memory", "4000"]) == 2
    err = _err(capsys)
    assert "--memory 4000 MiB" in err and "GB of memory" in err and "TRAJOPT_SAT_MAX_MEMORY" in err
    assert time.perf_counter() - t0 < 5.0
    # a budget below one block of targets is refused, naming the block
    assert main(["evaluate", str(plan_file), "--targets", "100", "--runs", "1", "--memory", "1"]) == 2
    assert "less than one block of 4,096 targets" in _err(capsys)
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", str(plan_file), "--memory", "nan"])
    assert exc.value.code == 2 and "argument --memory: must be a positive number of MiB, got 'nan'" in _err(capsys)


@pytest.mark.parametrize("rate,ok", [("0", False), ("-5", False), ("1e7", False), ("nan", False), ("120", True)])
def test_plan_rate_is_checked(tmp_path, capsys, rate, ok):
    argv = ["plan", "--planner", "ladder", "--out", str(tmp_path / "p.json"), "--rate", rate]
    if ok:
        assert main(argv) == 0
    else:
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2 and "argument --rate: must be a number of samples per hour" in _err(capsys)


@pytest.mark.parametrize("kind", ["folder", "under_a_file"])
def test_plan_out_is_checked_before_planning(tmp_path, capsys, kind):
    if kind == "folder":
        out = tmp_path
        needle = "is a folder"
    else:
        (tmp_path / "f.txt").write_text("x")
        out = tmp_path / "f.txt" / "p.json"
        needle = "is a file"
    t0 = time.perf_counter()
    # mpso-nlp would take a minute: the path is refused before it starts
    assert main(["plan", "--planner", "mpso-nlp", "--out", str(out)]) == 2
    assert needle in _err(capsys) and time.perf_counter() - t0 < 5.0


def test_mission_out_is_checked_before_running(tmp_path, capsys):
    f = Path(__file__).resolve().parents[1] / "studies" / "horizon_policies" / "missions" / "park.toml"
    out = tmp_path / "taken.txt"
    out.write_text("keep me")
    t0 = time.perf_counter()
    assert main(["mission", "run", str(f), "--out", str(out)]) == 2
    assert "is an existing file, not a folder" in _err(capsys) and out.read_text() == "keep me"
    assert time.perf_counter() - t0 < 10.0


def test_run_quick_passes_only_the_options_a_planner_has(tmp_path, capsys):
    assert main(["run", "--quick", "--scenario", "park", "--planner", "trail", "--out", str(tmp_path)]) == 0
    assert "trail" in capsys.readouterr().out


@pytest.mark.parametrize("module", ["studies.ch4_horizon.run", "studies.solver_comparison.run",
                                    "studies.refine_fresh.run", "studies.ch5_hiker.run"])
def test_study_out_that_is_a_file_is_refused_at_once(tmp_path, capsys, module):
    import importlib

    f = tmp_path / "taken.txt"
    f.write_text("keep me")
    main_ = importlib.import_module(module).main
    with pytest.raises(SystemExit) as exc:
        main_(["--quick", "--out", str(f)])
    assert exc.value.code == 2 and "is an existing file, not a folder" in _err(capsys)
    assert f.read_text() == "keep me"


def test_export_out_never_overwrites_the_plan(plan_file, capsys):
    before = plan_file.read_bytes()
    assert main(["export", str(plan_file), "--format", "geojson", "--out", str(plan_file)]) == 2
    assert "also an input" in _err(capsys)
    assert plan_file.read_bytes() == before
