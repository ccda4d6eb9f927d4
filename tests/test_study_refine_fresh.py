"""The refiner-on-fresh-targets study runs in quick mode, writes its rows and resumes."""

from __future__ import annotations

import json

import pytest

from studies.refine_fresh import main


def test_quick_study_and_resume(tmp_path) -> None:
    out = tmp_path / "rf"
    assert main(["--quick", "--out", str(out)]) == 0
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert {r["config"] for r in rows} == {"refine-g500", "mpso-nlp"}
    for r in rows:
        assert r["scenario"] == "park" and 0.0 < r["fresh_start"] <= 1.0 and 0.0 < r["fresh"] <= 1.0
        assert r["fresh_gain"] == pytest.approx(r["fresh"] - r["fresh_start"])
        assert r["paired_se"] >= 0.0
    assert "final<best" in (out / "table.txt").read_text()
    files = sorted((out / "runs").glob("*.json"))
    assert len(files) == 2
    stamp = [f.stat().st_mtime_ns for f in files]
    assert main(["--quick", "--out", str(out)]) == 0  # nothing recomputed
    assert [f.stat().st_mtime_ns for f in files] == stamp


def test_bad_arguments() -> None:
    with pytest.raises(SystemExit):
        main(["--seeds", "0"])
    with pytest.raises(SystemExit):
        main(["--only", "no-such-config"])
