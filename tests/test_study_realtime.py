"""studies.realtime: runs, pairs its cells and resumes."""

from __future__ import annotations

import json
import math

from studies.realtime.run import main


def test_quick_realtime_study_pairs_cells_and_resumes(tmp_path, capsys):
    out = tmp_path / "rt"
    argv = ["--quick", "--out", str(out), "--missions", "ch3_popup", "--horizons", "poisson", "none"]
    assert main(argv) == 0
    doc = json.loads((out / "results.json").read_text())
    s = doc["summary"]
    assert set(s) == {f"ch3_popup/mpso/b1/{lat}/{h}" for lat in ("none", "budget") for h in ("poisson", "none")}
    charged = s["ch3_popup/mpso/b1/budget/poisson"]
    assert "dG_latency_cost" in charged and "dG_poisson_vs_one_plan" in charged
    assert charged["latency_charged"]["mean"] >= 1.0 * (charged["replans"]["mean"] - 1) - 1e-9
    assert s["ch3_popup/mpso/b1/none/poisson"]["latency_charged"]["mean"] == 0.0
    for r in s.values():
        assert math.isfinite(r["real_time_factor"]["mean"]) and r["real_time_factor"]["mean"] > 0
    runs = sorted((out / "runs").rglob("*.json"))
    assert len(runs) == 8
    stamp = [p.stat().st_mtime_ns for p in runs]
    capsys.readouterr()
    assert main(argv) == 0  # resumed: nothing recomputed
    assert [p.stat().st_mtime_ns for p in runs] == stamp
    assert "[1/8]" not in capsys.readouterr().err
