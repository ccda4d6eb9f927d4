"""studies.anytime: the quick run end to end (resumable, flyable plans), the paired summary, bad input."""

from __future__ import annotations

import importlib.util
import json
import math

import numpy as np
import pytest

if importlib.util.find_spec("cma") is None:
    pytest.skip("the peers extra is not installed", allow_module_level=True)

from studies.anytime.run import main, summary  # noqa: E402
from trajopt_sat.paths import check_plan  # noqa: E402
from trajopt_sat.planfile import read_plan  # noqa: E402
from trajopt_sat.scenario import get_scenario  # noqa: E402


def _row(scenario, planner, budget, seed, score, wall=1.0):
    return {"scenario": scenario, "planner": planner, "budget": budget, "seed": seed,
            "metric": "CDP" if scenario == "park" else "G1", "score": score, "wall_time": wall, "status": "time_limit"}


def test_summary_pairs_on_seeds_and_divides_by_the_ladder():
    rows = [_row("ch3", "ladder", None, s, g) for s, g in ((0, 2.0), (1, 4.0), (2, 5.0))]
    rows += [_row("ch3", "mpso-nlp", 10.0, s, g) for s, g in ((0, 3.0), (1, 6.0), (2, 7.5))]  # 1.5, 1.5, 1.5
    rows += [_row("ch3", "cma-es", 10.0, s, g, wall=11.0) for s, g in ((0, 2.8), (1, 6.4), (2, 7.0))]  # 1.4, 1.6, 1.4
    rows += [_row("park", "cma-es", 10.0, 0, 0.5), _row("park", "mpso-nlp", 10.0, 0, 0.6)]
    cells = {(c["scenario"], c["planner"]): c for c in summary(rows)}
    c = cells[("ch3", "cma-es")]
    assert c["mean"] == pytest.approx(4.4 / 3)
    d = np.array([1.4, 1.6, 1.4]) - 1.5
    assert c["diff"] == pytest.approx(d.mean())
    assert c["diff_se"] == pytest.approx(d.std(ddof=1) / math.sqrt(3))
    assert c["wall_mean"] == pytest.approx(11.0) and c["paired_n"] == 3
    assert cells[("ch3", "mpso-nlp")]["diff"] == 0.0
    p = cells[("park", "cma-es")]
    assert p["mean"] == pytest.approx(50.0) and p["diff"] == pytest.approx(-10.0) and math.isnan(p["diff_se"])


def test_quick_run_writes_outputs_resumes_and_every_plan_is_flyable(tmp_path, capsys):
    out = tmp_path / "anytime"
    argv = ["--quick", "--budgets", "2", "--planners", "mpso-nlp,cma-es", "--scenarios", "park", "--out", str(out)]
    assert main(argv) == 0
    first = capsys.readouterr().out
    assert "[2/2]" in first
    for name in ("results.json", "results.csv", "table.txt", "table.md", "score_vs_time.png"):
        assert (out / name).stat().st_size > 0
    data = json.loads((out / "results.json").read_text())
    rows = {r["planner"]: r for r in data["rows"]}
    assert set(rows) == {"mpso-nlp", "cma-es"}
    sc = get_scenario("park").with_rate(120.0)
    for r in rows.values():
        assert r["budget"] == 2.0 and r["wall_time"] > 0 and 0 <= r["cdp"] <= 1
        rep = check_plan(read_plan(out / "plans" / f"{r['key']}.json"), sc.vehicles, sc.bounds, tol=1e-6)
        assert rep.ok, rep.summary()
    cell = next(c for c in data["summary"] if c["planner"] == "cma-es")
    assert cell["diff"] == pytest.approx(100 * (rows["cma-es"]["score"] - rows["mpso-nlp"]["score"]))
    assert main(argv) == 0  # resumed: nothing planned again
    assert "[2/2]" not in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["--budgets", "-1"], "budgets"), (["--planners", "nope"], "nope"), (["--scenarios", "nowhere"], "nowhere"),
])
def test_bad_input_exits_2_naming_it(tmp_path, capsys, argv, words):
    assert main(["--quick", "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("python -m studies.anytime: error:") and words in err
