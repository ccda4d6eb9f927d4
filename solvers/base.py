"""The planner contract: one problem type, one result type, one registry.

A planner is constructed with its options (validated: an unknown option
raises :class:`UnknownOptionError` naming it) and called as
``planner.plan(problem, rng=..., warm_start=...)``. It returns a
:class:`PlanResult` with the plan, a canonical :class:`Status`, the score
history per iteration (scored by :func:`trajopt_sat.evaluation.score_batch`,
never by a planner's own surrogate), the best plan even on failure, and
:class:`SolveStats`.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass, field, fields
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from trajopt_sat.evaluation import G1_OBJECTIVE, Objective, score_batch
from trajopt_sat.scenario import Scenario
from trajopt_sat.targets import TargetSet
from trajopt_sat.paths import Plan, check_plan


class Status(str, enum.Enum):
    """Canonical planner statuses."""

    SUCCESS = "success"  # converged / finished its budget normally
    MAX_ITERATIONS = "max_iterations"  # stopped at the iteration limit without meeting a tolerance
    TIME_LIMIT = "time_limit"
    NOT_IMPROVED = "not_improved"  # a local solve did not beat its warm start; the warm start is returned
    INFEASIBLE = "infeasible"
    SOLVER_ERROR = "solver_error"

    @property
    def ok(self) -> bool:
        return self in (Status.SUCCESS, Status.MAX_ITERATIONS, Status.TIME_LIMIT, Status.NOT_IMPROVED)


class UnknownOptionError(TypeError, ValueError):
    """An option a planner does not know (a TypeError, and a ValueError for CLI handling)."""


@dataclass(frozen=True)
class SolveStats:
    planner: str
    wall_time: float
    evaluations: int
    iterations: int
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """What to plan (immutable).

    scenario : the mission, on the time grid the planner works on (e.g.
        120 samples/h while optimising).
    guide_sets : target sets a planner may use to *generate* paths (the
        modified PSO's attraction, NLP surrogates).
    score_sets : target sets used to *score* candidates with the evaluator;
        must be different samples from the guide sets (the seed: guiding
        and scoring with the same sample over-fits).
    objective : the value maximised (G / G_s or CDP).
    seed : common-random-number seed of the evaluator's detection draws.
    """

    scenario: Scenario
    guide_sets: tuple[TargetSet, ...]
    score_sets: tuple[TargetSet, ...]
    objective: Objective = G1_OBJECTIVE
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "guide_sets", tuple(self.guide_sets))
        object.__setattr__(self, "score_sets", tuple(self.score_sets))
        if not self.score_sets:
            raise ValueError("problem needs at least one score set")
        K = self.scenario.n_steps
        for name, sets in (("guide_sets", self.guide_sets), ("score_sets", self.score_sets)):
            for i, s in enumerate(sets):
                if s.n_steps != K:
                    raise ValueError(f"{name}[{i}] has {s.n_steps} steps, the scenario grid has {K}")
        for gi, g in enumerate(self.guide_sets):
            for si, s in enumerate(self.score_sets):
                if g is s or (g.n == s.n and np.array_equal(g.ids, s.ids) and np.array_equal(g.positions[0], s.positions[0])):
                    raise ValueError(
                        f"guide_sets[{gi}] is the same sample as score_sets[{si}]: guide and score targets must be "
                        "different samples (guiding and scoring with one sample over-fits the plan to it)")

    @classmethod
    def sample(cls, scenario: Scenario, *, n_targets: int = 500, n_guide: int = 3, n_score: int = 3,
               objective: Objective = G1_OBJECTIVE, seed: int = 0) -> "PlanningProblem":
        """The seed's scheme: ``n_guide`` + ``n_score`` independent sets of ``n_targets`` targets."""
        ss = np.random.SeedSequence(seed)
        children = ss.spawn(n_guide + n_score)
        sets = [scenario.sample_targets(n_targets, np.random.default_rng(c), id_offset=i * n_targets)
                for i, c in enumerate(children)]
        return cls(scenario, tuple(sets[:n_guide]), tuple(sets[n_guide:]), objective, seed)

    def score_positions(self, positions: np.ndarray, set_index: int | None = None) -> np.ndarray:
        """Evaluator scores (B,) of candidate positions (B, U, K, 2): mean over score sets, or one set."""
        need_info = self.objective.metric != "CDP"
        sets = self.score_sets if set_index is None else (self.score_sets[set_index],)
        tot = np.zeros(positions.shape[0])
        for s in sets:
            sc = score_batch(positions, self.scenario, s, objective=self.objective, seed=self.seed,
                             information=need_info)
            tot += sc.score(self.objective)
        return tot / len(sets)

    def score_plan(self, plan: Plan) -> float:
        return float(self.score_positions(plan.positions[None])[0])


@dataclass(frozen=True, eq=False)
class PlanResult:
    """What a planner returns (never written into its inputs).

    plan : the best flyable plan found (also on failure; at worst the warm
    start or the initial guess); score : its evaluator score on the
    problem's score sets; history : best score after each iteration
    (iteration 0 = the initial population/guess).
    """

    plan: Plan
    status: Status
    score: float
    history: tuple[float, ...]
    stats: SolveStats
    message: str = ""

    @property
    def success(self) -> bool:
        return self.status.ok


class Planner:
    """Base class: subclasses declare ``name`` and an ``Options`` dataclass."""

    name: ClassVar[str] = "planner"

    @dataclass(frozen=True)
    class Options:
        pass

    def __init__(self, **options: Any) -> None:
        known = {f.name for f in fields(self.Options)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise UnknownOptionError(
                f"planner {self.name!r}: unknown option(s) {unknown}; known options: {sorted(known)}")
        self.options = self.Options(**options)
        self._validate(self.options)

    def _validate(self, options) -> None:  # pragma: no cover - overridden
        pass

    def plan(self, problem: PlanningProblem, *, rng: np.random.Generator | int | None = None,
             warm_start: Plan | None = None, progress: Callable[[int, float], None] | None = None) -> PlanResult:
        raise NotImplementedError

    # helpers for subclasses -------------------------------------------------
    @staticmethod
    def _finish(name: str, problem: PlanningProblem, plan: Plan, status: Status, history: Sequence[float],
                t0: float, evaluations: int, iterations: int, message: str = "", **extra) -> PlanResult:
        feas = check_plan(plan, problem.scenario.vehicles, problem.scenario.bounds, tol=1e-6)
        if not feas.ok:
            raise AssertionError(f"planner {name!r} produced a plan that is not flyable: {feas.summary()}")
        score = problem.score_plan(plan)
        return PlanResult(plan=plan, status=status, score=score, history=tuple(float(h) for h in history),
                          stats=SolveStats(name, time.perf_counter() - t0, evaluations + 1, iterations, dict(extra)),
                          message=message)


def positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"option {name} must be a positive integer, got {value!r}")
    return int(value)


def nonnegative_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"option {name} must be an integer >= 0, got {value!r}")
    return int(value)


def nonnegative(name: str, value: Any) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"option {name} must be a non-negative number, got {value!r}")
    return v


# ---------------------------------------------------------------------------
# registry

_REGISTRY: dict[str, type[Planner]] = {}


def register(cls: type[Planner]) -> type[Planner]:
    _REGISTRY[cls.name] = cls
    return cls


def _load_builtin() -> None:
    # importing the modules registers their planners
    from . import patterns  # noqa: F401
    for mod in ("pso", "trail", "nlp", "polish"):
        try:
            __import__(f"solvers.{mod}")
        except ModuleNotFoundError as exc:  # a module not present in this build
            if exc.name != f"solvers.{mod}":
                raise


def available_planners() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def get_planner(name: str, **options: Any) -> Planner:
    """A planner by name, constructed with ``options``."""
    _load_builtin()
    try:
        cls = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown planner {name!r}; available: {sorted(_REGISTRY)}") from None
    return cls(**options)
