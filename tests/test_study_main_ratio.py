"""The main-job ratio study runs in quick mode, writes its rows and resumes."""

from __future__ import annotations

import json

import pytest

from studies.main_ratio import main
from studies.main_ratio.run import VARIANTS


def test_quick_study_and_resume(tmp_path) -> None:
    out = tmp_path / "mr"
    assert main(["--quick", "--out", str(out)]) == 0
    rows = json.loads((out / "results.json").read_text())["rows"]
    assert {r["variant"] for r in rows} == {"anytime", "defaults", "nlp-200"}
    for r in rows:
        assert r["G1"] > 0 and r["ladder_G1"] > 0
        assert r["ratio"] == pytest.approx(r["G1"] / r["ladder_G1"], rel=1e-12)
        assert r["ratio_se"] >= 0.0 and r["options"] == VARIANTS[r["variant"]]
    files = sorted((out / "runs").glob("*.json"))
    assert len(files) == 3
    stamp = [f.stat().st_mtime_ns for f in files]
    assert main(["--quick", "--out", str(out)]) == 0  # nothing recomputed
    assert [f.stat().st_mtime_ns for f in files] == stamp
    assert "refined from" in (out / "table.txt").read_text()


def test_bad_arguments() -> None:
    with pytest.raises(SystemExit):
        main(["--seeds", "0"])
    with pytest.raises(SystemExit):
        main(["--only", "no-such-variant"])
