"""``solver_comparison --planner NAME [--option k=v] [--scenario S]``: the rows' tasks and the argument errors."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from studies.solver_comparison import run as study
from trajopt_sat.planning import Planner, get_planner, register, unregister


class Tour(Planner):
    """The ladder under another name (a planner outside the toolkit's packages)."""

    name = "test-tour"
    is_pattern = True

    @dataclass(frozen=True)
    class Options:
        legs: int = 3

    def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
        return get_planner("ladder").plan(problem)


Tour.__module__ = "test_tour_package.planners"  # as if another package defined it


@pytest.fixture
def tour():
    register(Tour)
    yield Tour
    unregister(Tour.name)


def _tasks(cfg):
    cache = {("bound", s): 0.9 for s in cfg.scenarios}
    return study.row_tasks(cfg, study.Path("out"), cache)


def test_a_planner_is_added_beside_the_built_in_ones_with_its_provenance_in_the_fingerprint(tour, monkeypatch):
    cfg = study.with_planner(study.quick_config(), "test-tour", {"legs": 5})
    assert cfg.budgets["test-tour"] == [("legs=5", {"legs": 5})] and "ladder" in cfg.budgets
    tasks = {t.key: t for t in _tasks(cfg)}
    mine = [t for k, t in tasks.items() if "__test-tour__" in k]
    assert sorted(t.key for t in mine) == ["park__test-tour__legs=5__s0", "park__test-tour__legs=5__s1"]
    prov = mine[0].kwargs["provenance"]
    assert prov["planner"] == "test-tour" and prov["class"] == "test_tour_package.planners:Tour"
    assert prov["distribution"] is None  # registered at run time: no distribution
    # the built-in planners' rows carry none (their code is in every row's code fingerprint)
    assert "provenance" not in tasks["park__ladder__-__s0"].kwargs
    # other options, another version or other code of the planner: another task
    d0 = mine[0].digest()
    other = {t.key: t for t in _tasks(study.with_planner(study.quick_config(), "test-tour", {"legs": 6}))}
    assert other["park__test-tour__legs=6__s0"].digest() != d0
    monkeypatch.setattr(study, "_provenance", lambda name: {**prov, "version": "0.2"} if name == "test-tour" else None)
    again = {t.key: t for t in _tasks(cfg)}
    assert again["park__test-tour__legs=5__s0"].digest() != d0
    monkeypatch.undo()
    assert {t.key: t for t in _tasks(cfg)}["park__test-tour__legs=5__s0"].digest() == d0  # and the same: the same


MODULE = """
from dataclasses import dataclass
from trajopt_sat.planning import Planner, get_planner


class Copy(Planner):
    name = "test-ladder-copy"
    is_pattern = True

    @dataclass(frozen=True)
    class Options:
        pass

    def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
        return get_planner("ladder").plan(problem)
"""


def test_a_worker_that_does_not_find_the_planner_by_name_imports_its_class(tmp_path, monkeypatch):
    """What a worker process does for a planner its parent added by register(): import it from its provenance."""
    import math

    from trajopt_sat.planning import available_planners

    (tmp_path / "test_copy_module.py").write_text(MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "test-ladder-copy" not in available_planners()
    prov = {"planner": "test-ladder-copy", "class": "test_copy_module:Copy", "distribution": None,
            "version": None, "code": "0"}
    try:
        row = study.row_task("park", "test-ladder-copy", "-", {}, 0, 50, 200, 120.0, 360.0, 0.9, str(tmp_path),
                             provenance=prov)
    finally:
        unregister("test-ladder-copy")
    assert row["planner"] == "test-ladder-copy" and math.isfinite(row["score"]) and 0.0 <= row["cdp"] <= 1.0
    assert (tmp_path / row["plan_file"]).is_file()


def test_a_scenario_file_goes_through_get_scenario_and_its_digest_into_the_fingerprint(tmp_path):
    import math

    from trajopt_sat.scenario import get_scenario

    f = tmp_path / "my_valley.toml"
    f.write_text(get_scenario("park").replace(duration=1800.0).to_toml())
    cfg = study.with_scenario(study.quick_config(), str(f))
    assert cfg.scenarios == (str(f.resolve()),)
    tasks = _tasks(cfg)
    assert tasks and all(t.key.startswith("my_valley__") for t in tasks)
    sha = tasks[0].kwargs["scenario_sha256"]
    f.write_text(get_scenario("park").replace(duration=1200.0).to_toml())  # an edited file: other rows
    assert _tasks(cfg)[0].kwargs["scenario_sha256"] != sha
    row = study.row_task(str(f.resolve()), "ladder", "-", {}, 0, 50, 200, 120.0, 360.0, 0.9, str(tmp_path))
    assert row["scenario"] == "my_valley" and row["key"] == "my_valley__ladder__-__s0"
    assert math.isfinite(row["score"]) and row["objective"] == "CDP"  # the park's objective, as planned
    assert (tmp_path / "plans" / "my_valley__ladder__-__s0.json").is_file()


@pytest.mark.parametrize("argv, message", [
    (["--planner", "no-such-planner"], "unknown planner 'no-such-planner'"),
    (["--planner", "ladder", "--option", "no_such=1"], "unknown option(s) ['no_such']"),
    (["--planner", "mpso", "--option", "particles=0"], "particles must be a positive integer, got 0"),
    (["--option", "particles=3"], "--option needs a --planner"),
    (["--planner", "ladder", "--option", "spacing"], "--option expects KEY=VALUE, got 'spacing'"),
    (["--scenario", "no-such-scenario"], "no-such-scenario"),
])
def test_bad_arguments_exit_2_naming_them_before_any_work(argv, message, tmp_path, capsys):
    assert study.main([*argv, "--quick", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
    assert not (tmp_path / "o").exists()


def test_options_are_parsed_as_numbers_booleans_and_text():
    assert study._parse_options(["a=3", "b=0.5", "c=true", "d=none", "e=lagrangian"]) == {
        "a": 3, "b": 0.5, "c": True, "d": None, "e": "lagrangian"}
    assert study.options_label({"b": 2, "a": 1}) == "a=1,b=2" and study.options_label({}) == "-"
    assert study.scenario_label("/x/y/my_valley.toml") == "my_valley" and study.scenario_label("park") == "park"
