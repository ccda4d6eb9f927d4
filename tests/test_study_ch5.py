"""The Chapter 5 hiker study runs in quick mode, writes its results and resumes."""

from __future__ import annotations

import json

from studies.ch5_hiker import main
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import check_plan
from trajopt_sat.planfile import read_plan


def test_quick_study(tmp_path) -> None:
    out = tmp_path / "hiker"
    assert main(["--quick", "--out", str(out), "--seeds", "1", "--seed", "3"]) == 0
    res = json.loads((out / "results.json").read_text())
    for v in ("modified_pso", "pso", "handmade"):
        c = res["cdp"][v]
        assert 0.0 < c["mean"] <= 1.0 and set(c["per_seed"]) == {"3"} and "std" in c
        assert res["seed_reported"][v] in (0.670, 0.585, 0.847)
    for v in ("modified_pso", "pso"):
        h = res["history"][v]["per_seed"]["3"]
        assert len(h) == res["config"]["iterations"] + 1 and h == sorted(h)
    assert set(res["claims"]) and all(isinstance(x, dict) for x in res["claims"].values())
    park = builtin_scenario("park")
    for v, files in res["plans"].items():
        plan = read_plan(out / files["3"])
        assert check_plan(plan, park.vehicles, park.bounds).ok, v
    for f in ("fig5_1_map.png", "fig5_5_cdp_vs_iteration.png"):
        assert (out / f).stat().st_size > 0
    before = (out / "runs" / "seed3_pso.json").stat().st_mtime_ns
    assert main(["--quick", "--out", str(out), "--seeds", "1", "--seed", "3", "--no-figures"]) == 0
    assert (out / "runs" / "seed3_pso.json").stat().st_mtime_ns == before  # resumed, not rerun
    assert json.loads((out / "results.json").read_text())["cdp"] == res["cdp"]


def test_study_options_recorded_and_checked(tmp_path, capsys) -> None:
    import pytest

    out = tmp_path / "hiker"
    assert main(["--quick", "--out", str(out), "--seeds", "1", "--no-figures",
                 "--turn-sigma", "0.15", "1.0", "--max-velocity", "1.5"]) == 0
    cfg = json.loads((out / "results.json").read_text())["config"]
    assert cfg["turn_sigma"] == [0.15, 1.0] and cfg["max_velocity"] == 1.5
    for bad, word in ((["--turn-sigma", "0.5", "0.1"], "--turn-sigma"), (["--max-velocity", "0"], "--max-velocity")):
        with pytest.raises(SystemExit):
            main(["--quick", "--out", str(tmp_path / "x"), *bad])
        assert word in capsys.readouterr().err
