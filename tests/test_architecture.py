"""The house rules: layers, no import cycles, and extension from outside the package.

* ``trajopt_sat`` (the domain) never imports ``solvers`` or ``studies``;
  ``solvers`` never imports ``studies``; no module imports itself back
  through any chain, counting imports inside functions too.
* A planner and a scenario installed by another distribution (entry points
  ``trajopt_sat.planners`` / ``trajopt_sat.scenarios``) are found by name and
  run through a study (the solver comparison, in worker processes) and a
  mission, like the built-in ones.
"""

from __future__ import annotations

import ast
import importlib
import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("trajopt_sat", "solvers", "studies")
LAYER = {"trajopt_sat": 0, "solvers": 1, "studies": 2}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = f
    return mods


def import_graph() -> dict[str, set[str]]:
    """Module -> the project's modules it imports (every import statement, also inside functions)."""
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for mod, f in mods.items():
        base = mod.split(".") if f.name == "__init__.py" else mod.split(".")[:-1]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    stem = base[: len(base) - (node.level - 1)]
                    target = ".".join(stem + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            deps.update(n for n in names if n in mods and n != mod)
        graph[mod] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def test_the_graph_walker_sees_imports_inside_functions_and_finds_cycles():
    g = import_graph()
    # known edges, one of them inside a function (solvers.pso imports solvers.nlp on demand)
    assert "trajopt_sat.evaluation" in g["trajopt_sat.planning"]
    assert "solvers.nlp" in g["solvers.pso"]
    assert "trajopt_sat.mission.spec" in g["trajopt_sat.mission.loop"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_layers_point_down_only():
    up = sorted((a, b) for a, deps in import_graph().items() for b in deps
                if LAYER[b.split(".")[0]] > LAYER[a.split(".")[0]])
    assert up == [], f"imports against the layers (trajopt_sat -> solvers -> studies): {up}"


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_builtin_planners_come_from_entry_points_with_declared_abilities():
    from trajopt_sat.planning import available_planners, planner_class

    names = available_planners()
    assert {"ladder", "ladder-noprior", "trail", "pso", "mpso", "nlp-refine", "mpso-nlp", "polish"} <= set(names)
    patterns = {n for n in names if planner_class(n).is_pattern}
    assert patterns == {"ladder", "ladder-noprior", "trail"}
    assert planner_class("mpso").takes_initial_swarm and planner_class("mpso").uses_guide_sets
    assert not planner_class("pso").uses_guide_sets
    assert planner_class("nlp-refine").takes_warm_start and not planner_class("ladder").takes_warm_start


# ---------------------------------------------------------------------------
# a plug-in distribution, installed by putting it on the path

PLUGIN = '''
"""A plug-in: a planner, a sensor and a scenario defined outside trajopt_sat."""
from dataclasses import dataclass
import time

import numpy as np

from trajopt_sat.planning import Planner, PlanResult, Status
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.paths import Plan
from trajopt_sat.steering import follow_route


class RandomTour(Planner):
    """Fly each UAV through ``legs`` waypoints drawn from a guide set (the best of ``tries`` tours)."""

    name = "tp-tour"
    uses_guide_sets = True
    anytime = True
    iteration_unit = "tour"

    @dataclass(frozen=True)
    class Options:
        legs: int = 4
        tries: int = 6

    def _validate(self, o):
        if not (isinstance(o.legs, int) and o.legs >= 1):
            raise ValueError(f"option legs must be a positive integer, got {o.legs!r}")

    def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
        t0 = time.perf_counter()
        sc = problem.scenario
        gen = np.random.default_rng(rng)
        pts = problem.guide_sets[0].positions[0]
        best, best_score, hist, status = None, -np.inf, [], Status.SUCCESS
        for i in range(termination.iterations(self.options.tries)):
            if termination.exhausted:
                status = termination.reason()
                break
            paths = tuple(follow_route(v, pts[gen.integers(len(pts), size=self.options.legs)], sc.n_steps, sc.dt,
                                       sc.bounds) for v in sc.vehicles)
            plan = Plan(paths, tuple(v.name for v in sc.vehicles))
            s = problem.score_plan(plan)
            termination.spend(len(problem.score_sets))
            if s > best_score:
                best, best_score = plan, s
            hist.append(best_score)
        return self._finish(self.name, problem, best, status, hist, t0, len(hist), len(hist))


@dataclass(frozen=True)
class FadingSensor:
    """A sensor of the plug-in's own (subclassing nothing): P_D 0.6 on every terrain within ``radius`` m,
    position noise ``sigma0`` m."""

    radius: float = 2500.0
    sigma0: float = 20.0

    def visible(self, d, dalt):
        return np.asarray(d, dtype=float) < self.radius

    def detection_probability(self, terrain, on_road):
        return np.full(np.shape(terrain), 0.6)

    def sigma(self, dalt):
        return np.full(np.shape(dalt), self.sigma0)

    def detection_range(self, dalt):
        return np.full(np.shape(dalt), self.radius)

    def max_range(self, uav_altitude, min_terrain_altitude):
        return float(self.radius)

    def with_parameters(self, values, *, length_factor=1.0):
        from dataclasses import replace
        bad = sorted(set(values) - {"radius", "sigma0"})
        if bad:
            raise ValueError(f"FadingSensor has no parameter(s) {bad}")
        v = dict(values)
        if "radius" in v:
            v["radius"] = float(v["radius"]) * length_factor
        return replace(self, **v)


def small_park(*, samples_per_hour=120.0, duration_h=1.0):
    """The park, one hour, with the plug-in's own sensor."""
    sc = builtin_scenario("park", samples_per_hour=samples_per_hour, duration_h=duration_h)
    return sc.replace(name="tp-park", sensor=FadingSensor())
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    site = tmp_path / "site"
    (site / "tp_plugin").mkdir(parents=True)
    (site / "tp_plugin" / "__init__.py").write_text(textwrap.dedent(PLUGIN))
    dist = site / "tp_plugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: tp-plugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[trajopt_sat.planners]\ntp-tour = tp_plugin:RandomTour\n\n"
        "[trajopt_sat.scenarios]\ntp-park = tp_plugin:small_park\n")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", str(site) + ":" + str(ROOT))  # worker processes see it too
    importlib.invalidate_caches()
    yield site
    sys.modules.pop("tp_plugin", None)


def test_plugin_planner_and_scenario_through_a_study_and_a_mission(plugin, tmp_path):
    from studies.solver_comparison.run import Config, run
    from trajopt_sat.executor import LocalExecutor
    from trajopt_sat.mission import load_mission, run_mission
    from trajopt_sat.planning import Budget, PlanningProblem, available_planners, get_planner
    from trajopt_sat.scenario import available_scenarios, get_scenario
    from trajopt_sat.paths import check_plan
    from trajopt_sat.planfile import read_plan

    assert "tp-tour" in available_planners() and "tp-park" in available_scenarios()
    sc = get_scenario("tp-park")
    assert sc.name == "tp-park" and sc.n_steps == 121
    assert type(sc.sensor).__name__ == "FadingSensor" and type(sc.sensor).__mro__[1] is object

    # the budget reaches the plug-in like any planner
    pr = PlanningProblem.sample(sc, n_targets=100, n_guide=1, n_score=1, seed=0)
    r = get_planner("tp-tour", tries=9).plan(pr, rng=1, budget=Budget(iterations=3))
    assert r.stats.iterations == 3 and r.status.value == "success"
    with pytest.raises(ValueError, match="takes no warm start"):
        get_planner("tp-tour").plan(pr, warm_start=r.plan)

    # a study: two worker processes find the plug-in through its entry points
    out = tmp_path / "study"
    cfg = Config(scenarios=("tp-park",), seeds=(0, 1), n_targets=100, n_eval=500, surrogate_paths=10,
                 budgets={"ladder": [("-", {})], "tp-tour": [("-", {"tries": 4})]})
    with LocalExecutor(workers=2) as ex:
        rows = run(cfg, out, executor=ex, log=lambda *a: None)
    got = {(row["planner"], row["seed"]) for row in rows}
    assert got == {("ladder", 0), ("ladder", 1), ("tp-tour", 0), ("tp-tour", 1)}
    for row in rows:
        assert np.isfinite(row["score"]) and 0.0 <= row["cdp"] <= 1.0
        plan = read_plan(out / row["plan_file"])
        assert check_plan(plan, sc.vehicles, sc.bounds, tol=1e-6).ok
    assert json.loads((out / "results.json").read_text())["config"]["scenarios"] == ["tp-park"]

    # a mission on the plug-in's scenario, planned by the plug-in's planner
    mf = tmp_path / "m.toml"
    mf.write_text(textwrap.dedent("""\
        [mission]
        duration = 1800.0
        dt = 30.0
        seed = 2
        [scenario]
        name = "tp-park"
        [planner]
        name = "tp-tour"
        targets = 80
        options = { legs = 3, tries = 3 }
        [horizon]
        policy = "fixed"
        tau = 600.0
        [targets]
        count = 4
        """))
    res = run_mission(load_mission(mf))
    assert any(e["type"] == "replan" and e["planner"] == "tp-tour" for e in res.log)
    assert type(res.scenario.sensor).__name__ == "FadingSensor"
    assert check_plan(res.flown, res.scenario.vehicles, res.scenario.bounds, tol=1e-6).ok
    # the truth simulator looked with the plug-in's sensor exactly as the evaluator does
    ev = res.evaluation
    assert res.metrics["detections"] == ev.detections and res.metrics["observations"] == ev.observations

    # and the same from Python, with the sensor's mission-file parameters changed
    sc2 = get_scenario("tp-park", samples_per_hour=120.0, duration_h=0.5)
    sc2 = sc2.replace(sensor=sc2.sensor.with_parameters({"radius": 3.0}, length_factor=1000.0))
    m2 = run_mission(sc2, get_planner("tp-tour", legs=2, tries=2), "greedy", targets=3, seed=4)
    assert m2.scenario.sensor.radius == 3000.0 and m2.metrics["replans"] >= 1
