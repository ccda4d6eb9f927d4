"""The planner contract page's example, installed as a package of its own, in the solver comparison; iteration units."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import types
from pathlib import Path

import numpy as np
import pytest

from trajopt_sat import cli
from trajopt_sat.planning import Planner, available_planners, planner_class, register, unregister

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "reference" / "planner-contract.md"


def _block(lang: str, contains: str) -> str:
    blocks = re.findall(rf"```{lang}\n(.*?)```", PAGE.read_text(), flags=re.S)
    found = [b for b in blocks if contains in b]
    assert len(found) == 1, f"{PAGE.name}: expected one ```{lang} block with {contains!r}, found {len(found)}"
    return found[0]


def example_module() -> str:
    return _block("python", "class RandomWaypoints(Planner)")


def example_pyproject() -> str:
    return _block("toml", "[build-system]")


def test_the_example_is_about_forty_lines_and_plans_flyably_within_its_budget(park, monkeypatch):
    from trajopt_sat.paths import check_plan
    from trajopt_sat.planning import Budget, PlanningProblem, Status, UnknownOptionError

    code = example_module()
    assert 35 <= len(code.strip().splitlines()) <= 60
    mod = types.ModuleType("random_waypoints")
    monkeypatch.setitem(sys.modules, "random_waypoints", mod)  # dataclasses look their module up
    exec(compile(code, "random_waypoints.py", "exec"), mod.__dict__)
    cls = mod.RandomWaypoints
    sc = park.with_rate(120.0)
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=2, seed=0)
    r = cls(rounds=3, batch=4).plan(pr, rng=5)
    assert r.status is Status.SUCCESS and r.stats.iterations == 3 and len(r.history) == 3
    assert check_plan(r.plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert r.score == pytest.approx(pr.score_plan(r.plan), rel=1e-12) and r.score == pytest.approx(r.history[-1])
    assert cls(rounds=3, batch=4).plan(pr, rng=5).score == r.score  # one seed, one plan
    # the budget: 2 rounds of 4 plans on 2 score sets = 16 evaluations, then it stops
    b = cls(rounds=10, batch=4).plan(pr, rng=5, budget=Budget(evaluations=16))
    assert b.status is Status.EVALUATION_LIMIT and b.stats.iterations == 2
    assert cls(rounds=10, batch=4).plan(pr, rng=5, budget=Budget(iterations=1)).stats.iterations == 1
    with pytest.raises(UnknownOptionError, match="unknown option"):
        cls(round=3)
    with pytest.raises(ValueError, match="batch must be a positive integer, got 0"):
        cls(batch=0)


def _run(cmd, cwd, env, timeout=1800):
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{' '.join(map(str, cmd))} failed ({out.returncode}):\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


@pytest.fixture(scope="module")
def venv_with_plugin(tmp_path_factory):
    """A venv with trajopt_sat installed from a copy of this checkout (not editable) and the page's example
    installed as the package ``random-waypoints``; the dependencies come from this interpreter's
    site-packages (a ``.pth`` file), so nothing is downloaded and nothing is built in isolation."""
    base = tmp_path_factory.mktemp("contract")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    host = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (purelib / "host-packages.pth").write_text("".join(p + "\n" for p in sorted(host)))
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    for name in ("trajopt_sat", "solvers", "studies"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    plug = base / "plugin"
    plug.mkdir()
    (plug / "random_waypoints.py").write_text(example_module())
    (plug / "pyproject.toml").write_text(example_pyproject())
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["MPLBACKEND"] = "Agg"
    pip = [str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index"]
    _run(pip + [str(src)], base, env)
    _run(pip + [str(plug)], base, env)
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    return py, env, elsewhere, purelib


def test_the_installed_studies_and_planner_are_found_outside_the_repository(venv_with_plugin):
    py, env, cwd, purelib = venv_with_plugin
    code = ("import json, studies, trajopt_sat; from trajopt_sat.planning import planner_provenance as p; "
            "print(json.dumps([studies.__file__, trajopt_sat.__file__, p('random-waypoints')]))")
    studies_file, pkg_file, prov = json.loads(_run([str(py), "-c", code], cwd, env).stdout)
    assert Path(studies_file).is_relative_to(purelib) and Path(pkg_file).is_relative_to(purelib)
    assert prov["distribution"] == "random-waypoints" and prov["version"] == "0.1.0"
    assert prov["class"] == "random_waypoints:RandomWaypoints" and len(prov["code"]) == 16
    for data in ("geo_example/mission.toml", "horizon_policies/missions/park.toml"):  # the studies' data ship too
        assert (purelib / "studies" / data).is_file(), data
    listed = _run([str(py), "-m", "trajopt_sat.cli", "planners", "-v"], cwd, env).stdout
    assert "random-waypoints" in listed and "Budget.iterations counts: rounds" in listed


@pytest.mark.slow
def test_solver_comparison_with_the_separately_installed_planner(venv_with_plugin):
    """From a folder outside the repository: ``python -m studies.solver_comparison --planner NAME --quick``."""
    from trajopt_sat.paths import check_plan
    from trajopt_sat.planfile import read_plan
    from trajopt_sat.scenario import get_scenario

    py, env, cwd, purelib = venv_with_plugin
    out = cwd / "cmp"

    def installed():
        return {p.relative_to(purelib) for p in (purelib / "studies").rglob("*") if "__pycache__" not in p.parts}

    before = installed()
    _run([str(py), "-m", "studies.solver_comparison", "--planner", "random-waypoints", "--option", "rounds=4",
          "--quick", "--out", str(out), "--workers", "2"], cwd, env)
    rows = json.loads((out / "results.json").read_text())["rows"]
    mine = [r for r in rows if r["planner"] == "random-waypoints"]
    assert {r["seed"] for r in mine} == {0, 1} and {r["budget"] for r in mine} == {"rounds=4"}
    assert {"ladder", "mpso", "nlp-refine"} <= {r["planner"] for r in rows}  # beside the built-in ones
    sc = get_scenario("park").with_rate(120.0)
    for r in mine:
        assert math.isfinite(r["score"]) and 0.0 <= r["cdp"] <= 1.0 and r["iterations"] == 4
        assert check_plan(read_plan(out / r["plan_file"]), sc.vehicles, sc.bounds, tol=1e-6).ok
    assert installed() == before  # the study wrote into --out only, nothing into its installed package
    table = (out / "table.txt").read_text()
    assert re.search(r"park\s+random-waypoints\s+rounds=4\s+2\s", table)
    # resumable like the other rows: a rerun computes none of them again
    stored = {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}
    again = _run([str(py), "-m", "studies.solver_comparison", "--planner", "random-waypoints", "--option", "rounds=4",
                  "--quick", "--out", str(out), "--workers", "2"], cwd, env)
    assert {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")} == stored
    assert "] park__" not in again.stdout  # no "[i/n] key: score ..." line: nothing was planned


# ---------------------------------------------------------------------------
# iteration units: singular and plural as declared, never an "s" glued on


def test_every_registered_planner_words_its_iterations_as_declared(capsys):
    assert cli.main(["planners", "-v"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()}
    for name in available_planners():
        cls = planner_class(name)
        one, many = cls.iteration_unit, cls.iteration_units
        if one is None:
            assert cls.iterations_text() is None and "Budget.iterations" not in lines[name]
            continue
        assert cls.iterations_text(1) == f"1 {one}"
        if many is not None:
            assert cls.iterations_text() == many and cls.iterations_text(3) == f"3 {many}"
        else:
            assert cls.iterations_text() == f"iterations, each one {one}" and cls.iterations_text(3) == f"3 x {one}"
        assert lines[name].endswith(f"Budget.iterations counts: {cls.iterations_text()}")
        if cls.__module__.startswith("solvers."):
            assert many is not None, f"built-in planner {name!r} declares no plural of {one!r}"


def test_a_unit_without_a_declared_plural_is_not_pluralised(capsys):
    from dataclasses import dataclass

    class Tried(Planner):
        name = "test-ladder-tried"
        iteration_unit = "ladder tried"

        @dataclass(frozen=True)
        class Options:
            pass

    register(Tried)
    try:
        assert cli.main(["planners", "-v"]) == 0
        out = capsys.readouterr().out
    finally:
        unregister(Tried.name)
    line = next(ln for ln in out.splitlines() if ln.startswith("test-ladder-tried"))
    assert line.endswith("Budget.iterations counts: iterations, each one ladder tried") and "trieds" not in out
    assert Tried.iterations_text(2) == "2 x ladder tried"
