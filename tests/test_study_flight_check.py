"""The flight-check study (quick, one plan): exported, flown in JSBSim in three conditions, tabled, resumable."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("jsbsim", reason="the flight check needs the flight extra (pip install 'trajopt_sat[flight]')")
pytest.importorskip("pymavlink", reason="the flight check needs the flight extra")
pytest.importorskip("pyproj", reason="the flight check needs the geo extra")

from studies.flight_check.run import CONDITIONS, main  # noqa: E402


def test_flight_check_quick_trail(tmp_path, capsys):
    out = tmp_path / "fc"
    assert main(["--quick", "--only", "park-trail", "--out", str(out)]) == 0
    r = json.loads((out / "results.json").read_text())["plans"]["park-trail"]
    assert set(CONDITIONS) <= set(r)
    still = r["still"]
    assert still["exported"] and still["value"]["metric"] == "cdp"
    assert still["retained"] == pytest.approx(still["value"]["flown"] / still["value"]["planned"], rel=1e-12)
    assert still["retained"] >= 0.95 and still["cross_track_max_m"] < 200.0
    assert r["wind"]["wind"] == [5.0, 270.0] and r["wind-ground"]["ground_speed"] is True
    for c in CONDITIONS:
        assert (out / "flights" / f"park-trail_{c}" / "summary.json").exists()
    # every format exports; the routes written, read back as lines, are within the tolerance (+ 2 m: the plan's
    # track is resampled 4 times for the measure, the export's own measure on its thinning's samples)
    fm = r["formats"]
    assert all(fm[f]["exported"] for f in ("qgc", "wpl", "geojson", "kml")) and fm["qgc"]["files"] == 2
    for f in ("qgc", "wpl", "geojson"):
        assert max(fm[f]["deviation_m"]) <= fm[f]["tolerance_m"] + 2.0, (f, fm[f])
    assert fm["qgc"]["deviation_m"] == pytest.approx(fm["wpl"]["deviation_m"], abs=0.05)
    table = (out / "table.md").read_text()
    assert table.startswith("| plan |") and "| park-trail |" in table
    # a second run resumes: every task is read from the store, the table is the same
    capsys.readouterr()
    assert main(["--quick", "--only", "park-trail", "--out", str(out)]) == 0
    assert "[" not in capsys.readouterr().out.split("| plan |")[0]  # no task ran again
    assert (out / "table.md").read_text() == table
