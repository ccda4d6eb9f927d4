"""Dividing one planning budget over the stages of a composite planner.

``mpso-nlp`` given only a :class:`~trajopt_sat.planning.Budget` (seconds or
evaluator calls) runs its stages -- the swarm and the pattern starts, the
short screening refinements, the full refinement, the polish rounds -- each
under a share of that budget (:class:`StageTermination`), and the polish
goes on, round after round, until the budget is spent
(:func:`solvers.polish.polish_rounds`). The shares are in
:data:`SECONDS_SHARES` and :data:`EVALUATION_SHARES`; how they were chosen
(the measured cost and gain of each stage) is in ``docs/concepts/anytime.md``.
"""

from __future__ import annotations

import math
import time

from trajopt_sat.planning import Budget, Status, Termination

#: the share of a ``Budget(seconds=T)`` each stage may use before the polish, which has the rest: the swarm and
#: the pattern starts, the screening refinements (all starts together), the full refinement
SECONDS_SHARES = {"starts": 0.10, "screen": 0.12, "refine": 0.18}
#: the same for a ``Budget(evaluations=E)`` (an evaluation is a plan scored on one target set, whatever its size:
#: a swarm scores many plans on 500 targets, the polish fewer on 10,000, and the NLP's iterations cost none, so
#: the shares differ from the seconds')
EVALUATION_SHARES = {"starts": 0.05, "screen": 0.02, "refine": 0.03}


class StageTermination(Termination):
    """A stage's part of a running budget: its own limits (seconds from now, evaluations from now) inside the
    parent's.

    It is exhausted when the parent is or when its own limit is spent
    (:meth:`reason` says which: TIME_LIMIT or EVALUATION_LIMIT), and every
    evaluation spent on it is spent on the parent too.
    """

    def __init__(self, parent: Termination, *, seconds: float | None = None, evaluations: float | None = None
                 ) -> None:
        super().__init__(parent.budget)
        self.parent = parent
        self.seconds = None if seconds is None else max(0.0, float(seconds))
        self.limit = None if evaluations is None else max(0, int(evaluations))

    def spend(self, evaluations: int) -> None:
        self.evaluations += int(evaluations)
        self.parent.spend(evaluations)

    def remaining_seconds(self) -> float:
        own = math.inf if self.seconds is None else self.seconds - self.elapsed()
        return min(own, self.parent.remaining_seconds())

    @property
    def deadline(self) -> float | None:
        own = None if self.seconds is None else self.t0 + self.seconds
        up = self.parent.deadline
        return up if own is None else (own if up is None else min(own, up))

    def remaining_evaluations(self) -> float:
        own = math.inf if self.limit is None else float(self.limit - self.evaluations)
        return min(own, self.parent.remaining_evaluations())

    def iterations(self, default: int) -> int:
        return self.parent.iterations(default)

    def reason(self) -> Status | None:
        up = self.parent.reason()
        if up is not None:
            return up
        if self.seconds is not None and self.elapsed() >= self.seconds:
            return Status.TIME_LIMIT
        if self.limit is not None and self.evaluations >= self.limit:
            return Status.EVALUATION_LIMIT
        return None


def is_limited(budget: Budget) -> bool:
    """Whether ``budget`` limits seconds or evaluations (what the stages can be given shares of)."""
    return budget.seconds is not None or budget.evaluations is not None


def stage(termination: Termination, name: str) -> StageTermination:
    """A :class:`StageTermination` for stage ``name`` (a key of the shares): its share of the whole budget,
    from now, inside what is left of it.

    With both limits set, each is shared. A stage that the earlier ones left
    time for simply starts earlier; its own share stays the same, so what no
    stage used is the polish's.
    """
    b = termination.budget
    seconds = None if b.seconds is None else SECONDS_SHARES[name] * float(b.seconds)
    evaluations = None if b.evaluations is None else int(EVALUATION_SHARES[name] * b.evaluations)
    return StageTermination(termination, seconds=seconds, evaluations=evaluations)


class Stopwatch:
    """Wall time per named stage, for a planner's stats (``{name: s}``, in the order the stages ran)."""

    def __init__(self) -> None:
        self.times: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = self.times.get(name, 0.0) + now - self._t
        self._t = now


__all__ = ["SECONDS_SHARES", "EVALUATION_SHARES", "StageTermination", "is_limited", "stage", "Stopwatch"]
