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

The loop keeps the team in safe states at the ends of its windows
(:func:`safe_window_end`), so the last fallback cannot fail.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..paths import Path, Plan, check_plan
from ..planning import Planner, PlanningProblem
from ..steering import loiter, loiter_direction
from ..vehicles import Vehicle


@dataclass(frozen=True)
class Planned:
    """A window's plan on the mission grid, and what made it.

    status : the planner's status, or ``"solver_error"`` for a fallback;
    score : the planner's (evaluator) score, the ladder's on the same
    problem, None for the other fallbacks; error : None, or ``{"error":
    exception type, "message": its first line, "fallback": "current_plan" |
    "ladder" | "loiter"}``.
    """

    plan: Plan
    status: str
    score: float | None
    resteered: bool = False
    error: dict | None = None


def _message(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def plan_or_fall_back(planner: Planner, problem: PlanningProblem, *, rng, warm_start: Plan | None,
                      remainder: Plan | None, fine: Callable[[Plan], tuple[Plan, bool]], dt: float) -> Planned:
    """The planner's plan for ``problem`` on the mission grid, or a fallback with the planner's error.

    remainder : the plan the team is flying, from now on, on the mission
        grid (None when nothing of it is left); fine : the planning grid's
        plan onto the mission grid (the loop's exact resampling); dt : the
        mission grid's step (s).
    """
    try:
        res = planner.plan(problem, rng=rng, warm_start=warm_start)
        plan, resteered = fine(res.plan)
        return Planned(plan, res.status.value, float(res.score), resteered)
    except Exception as exc:  # noqa: BLE001 - any planner failure: logged, the mission goes on
        err = {"error": type(exc).__name__, "message": _message(exc)}
    sc = problem.scenario
    if remainder is not None and len(remainder.times) >= 2:
        return Planned(remainder, "solver_error", None, False, {**err, "fallback": "current_plan"})
    try:
        from ..planning import get_planner

        res = get_planner("ladder").plan(problem)
        plan, resteered = fine(res.plan)
        if check_plan(plan, sc.vehicles, sc.bounds).ok:
            return Planned(plan, "solver_error", float(res.score), resteered, {**err, "fallback": "ladder"})
    except Exception:  # noqa: BLE001 - the ladder too failed: loiter
        pass
    n = int(round(sc.duration / dt)) + 1
    paths = tuple(loiter(v, n, dt, sc.bounds) for v in sc.vehicles)
    return Planned(Plan(paths, tuple(v.name for v in sc.vehicles)), "solver_error", None, False,
                   {**err, "fallback": "loiter"})


def remainder_plan(seg_pos: np.ndarray, seg_head: np.ndarray, times: np.ndarray, offset: int,
                   names: tuple[str, ...]) -> Plan | None:
    """The rest of the plan being flown, from its sample ``offset`` on, at ``times`` (the mission grid's
    from now on); None when fewer than two samples are left."""
    pos, head = seg_pos[:, offset:], seg_head[:, offset:]
    n = min(pos.shape[1], len(times))
    if n < 2:
        return None
    return Plan(tuple(Path(times[:n], pos[i, :n], head[i, :n]) for i in range(pos.shape[0])), names)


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


__all__ = ["Planned", "plan_or_fall_back", "remainder_plan", "safe_window_end"]
