"""The horizon-policies study: quick run, results layout, intervals, resuming."""

from __future__ import annotations

import json

import pytest

from studies.horizon_policies import main
from studies.horizon_policies.run import MISSIONS, POLICIES, interval


def test_interval_known_answer():
    r = interval([1.0, 2.0, 3.0])
    # mean 2, s = 1, t_{0.975, 2} = 4.302653
    assert r["mean"] == 2.0 and r["n"] == 3
    assert r["hi"] - 2.0 == pytest.approx(4.302653 / 3 ** 0.5, rel=1e-6)
    assert 2.0 - r["lo"] == pytest.approx(r["hi"] - 2.0)


def test_quick_study_writes_results_and_resumes(tmp_path, capsys):
    out = tmp_path / "hp"
    assert main(["--quick", "--out", str(out), "--workers", "1"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["quick"] and doc["seeds"] == [1, 2]
    runs = sorted((out / "runs").glob("*.json"))
    assert len(runs) == len(MISSIONS) * len(POLICIES) * 2
    for mission in MISSIONS:
        rows = doc["summary"][mission]["policies"]
        assert set(rows) == set(POLICIES)
        for p, r in rows.items():
            for k in ("G", "detections"):
                assert r[k]["lo"] <= r[k]["mean"] <= r[k]["hi"]
            if p == "poisson":
                assert r["minus_poisson"]["G"]["mean"] == 0.0
        # "none" flies one plan; greedy replans at every short window
        assert rows["none"]["replans"]["mean"] == 1.0
        assert rows["greedy"]["replans"]["mean"] > rows["fixed-10min"]["replans"]["mean"]
        assert 1 <= doc["summary"][mission]["poisson_rank"] <= len(POLICIES)
    for key, r in doc["runs"].items():
        if r["evaluator_G"] is not None:
            assert r["G"] == pytest.approx(r["evaluator_G"], rel=1e-8), key
    # resume: nothing is recomputed, and a deleted run comes back identical
    stamps = {p.name: p.stat().st_mtime_ns for p in runs}
    victim = runs[3]
    before = json.loads(victim.read_text())["result"]
    victim.unlink()
    capsys.readouterr()
    assert main(["--quick", "--out", str(out), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert err.count("] ") == 1, err  # one task ran
    assert json.loads(victim.read_text())["result"] == before
    for p in runs:
        if p != victim:
            assert p.stat().st_mtime_ns == stamps[p.name]
    assert json.loads((out / "results.json").read_text())["runs"] == doc["runs"]
