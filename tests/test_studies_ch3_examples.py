"""The Section 3.5 examples study reproduces the seed's numbers and orderings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from studies.ch3_examples import main

SEED_EARLY, SEED_LATE = 16848.0, 16057.0


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("ch3_examples")
    assert main(["--out", str(out)]) == 0
    return json.loads((out / "results.json").read_text()), out


def test_early_vs_late_match_seed(results: tuple[dict, Path]) -> None:
    res, _ = results
    ev = res["early_vs_late"]
    assert ev["early"] == pytest.approx(SEED_EARLY, rel=5e-3)
    assert ev["late"] == pytest.approx(SEED_LATE, rel=5e-3)
    assert ev["early"] > ev["late"]
    assert res["seed"]["early_vs_late"] == {"early": SEED_EARLY, "late": SEED_LATE}
    assert len(res["p0"]["matrix"]) == 4


def test_orderings_as_in_seed(results: tuple[dict, Path]) -> None:
    res, _ = results
    assert res["time_factor"]["late"] > res["time_factor"]["early"]
    assert res["two_vs_one"]["two_targets"] > res["two_vs_one"]["one_target"]
    imp, imp1 = res["importance"], res["importance_alpha_1"]
    assert len(imp) == 2 and len(imp1) == 2
    assert imp1["one_target_continuous"] > imp1["two_targets_brief"]
    assert imp["two_targets_brief"] > imp["one_target_continuous"]


def test_figures_written(results: tuple[dict, Path]) -> None:
    _, out = results
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert len(pngs) == 6
    for name in pngs:
        assert (out / name).stat().st_size > 1000
