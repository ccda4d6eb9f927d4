"""``trajopt-sat evaluate`` says what it is doing: a measured estimate up front and progress on stderr; --quiet."""

from __future__ import annotations

import pytest

from solvers.patterns import ladder_plan
from trajopt_sat import cli
from trajopt_sat.planfile import save_plan


@pytest.fixture(scope="module")
def ladder_file(tmp_path_factory, ch3):
    p = tmp_path_factory.mktemp("plans") / "ladder.json"
    save_plan(ladder_plan(ch3, use_prior=True), p, length_unit="nmi")
    return p


@pytest.fixture
def long_work(monkeypatch):
    """Every evaluation counts as long work, measured on a sample of 64 targets (timings are not asserted)."""
    monkeypatch.setattr(cli, "PROGRESS_AFTER_S", 0.0)
    monkeypatch.setattr(cli, "ESTIMATE_TARGETS", 64)


def test_long_evaluation_prints_its_estimate_and_progress(ladder_file, long_work, capsys):
    assert cli.main(["evaluate", str(ladder_file), "--runs", "3", "--targets", "200"]) == 0
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert lines[0].startswith("evaluate: 600 targets (3 runs x 200): about ")
    assert "targets/s measured on 64 of them" in lines[0]
    assert lines[-1].startswith("evaluate: chunk 1/1 (100 %)") and "s left" in lines[-1]
    assert "CDP" in out or "cdp" in out.lower()  # the table itself is on stdout, unchanged


def test_quiet_silences_estimate_and_progress(ladder_file, long_work, capsys):
    assert cli.main(["evaluate", str(ladder_file), "--runs", "3", "--targets", "200", "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert err == "" and "(3 runs x 200 targets" in out


def test_small_evaluation_prints_nothing_on_stderr(ladder_file, capsys):
    assert cli.main(["evaluate", str(ladder_file), "--runs", "2", "--targets", "100"]) == 0
    assert capsys.readouterr().err == ""
