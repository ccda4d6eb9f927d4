"""Plan a mission window, or fall back when the planner fails: a mission never stops for a planner's error.

:func:`plan_or_fall_back` calls the planner; when it raises (any exception),
the error is returned with the plan the team flies instead:

1. ``current_plan`` -- the rest of the plan it is flying, when at least one
   step of it is left (the window ended early, on an event);
2. ``ladder`` -- the built-in ladder pattern from the team's current states
   (found through the planner registry), when it is flyable and inside;
3. ``loiter`` -- each UAV circles at its full turn rate on a circle inside the
   region (:func:`trajopt_sat.steering.loiter`), which exists from every
   *safe* state (:func:`trajopt_sat.steering.loiter_direction`).

The loop ends its windows in safe states (:func:`safe_window_end`), so the
team starts every window from one and the last fallback cannot fail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..paths import Plan, check_plan
from ..planning import Budget, Planner, PlanningProblem, PlanResult, Status
from ..steering import loiter, loiter_direction
from ..vehicles import Vehicle


@dataclass(frozen=True)
class Planned:
    """A window's plan on the problem's grid, and what made it.

    result : the planner's :class:`~trajopt_sat.planning.PlanResult`, None
    when it raised; status : its status, or ``"solver_error"``; score : the
    evaluator's score of ``plan`` on the problem's score sets; error : None,
    or ``{"error": the exception's type, "message": its first line,
    "fallback": "current_plan" | "ladder" | "loiter"}``.
    """

    plan: Plan
    status: str
    score: float
    result: PlanResult | None = None
    error: dict | None = None


def _message(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def plan_or_fall_back(planner: Planner, problem: PlanningProblem, *, rng, warm_start: Plan | None,
                      budget: Budget | None, current: Plan | None) -> Planned:
    """The planner's plan for ``problem``, or a fallback with the planner's error (module docstring).

    current : the rest of the plan the team is flying, on the problem's grid
        from its start states (None when nothing of it is left to fly).
    """
    try:
        res = planner.plan(problem, rng=rng, warm_start=warm_start, budget=budget)
        return Planned(res.plan, res.status.value, float(res.score), res)
    except Exception as exc:  # noqa: BLE001 - any planner failure: logged, the mission goes on
        err = {"error": type(exc).__name__, "message": _message(exc)}
    sc = problem.scenario
    if current is not None:
        return Planned(current, Status.SOLVER_ERROR.value, problem.score_plan(current), None,
                       {**err, "fallback": "current_plan"})
    try:
        from ..planning import get_planner

        plan = get_planner("ladder").plan(problem).plan
        if check_plan(plan, sc.vehicles, sc.bounds).ok:
            return Planned(plan, Status.SOLVER_ERROR.value, problem.score_plan(plan), None,
                           {**err, "fallback": "ladder"})
    except Exception:  # noqa: BLE001 - the ladder failed too: loiter
        pass
    plan = Plan(tuple(loiter(v, sc.n_steps, sc.dt, sc.bounds) for v in sc.vehicles),
                tuple(v.name for v in sc.vehicles))
    return Planned(plan, Status.SOLVER_ERROR.value, problem.score_plan(plan), None, {**err, "fallback": "loiter"})


def safe_window_end(pos: np.ndarray, head: np.ndarray, vehicles: tuple[Vehicle, ...], bounds, k_end: int) -> int:
    """The last sample ``<= k_end`` of a window (``pos`` (U, L, 2), ``head`` (U, L), from the window's start)
    at which every UAV is in a safe state, ``k_end`` when it is, when none is or when only the start is.

    Cutting a window there keeps the team able to stay inside the region
    whatever the next planner does (a loiter from there always is).
    """
    def safe(j: int) -> bool:
        return all(loiter_direction(float(pos[i, j, 0]), float(pos[i, j, 1]), float(head[i, j]),
                                    v.turn_radius, bounds) != 0 for i, v in enumerate(vehicles))

    for j in range(k_end, 0, -1):
        if safe(j):
            return j
    return k_end


__all__ = ["Planned", "plan_or_fall_back", "safe_window_end"]
