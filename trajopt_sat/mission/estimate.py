"""How long one replan of a mission takes: from its budget, or measured on its first window.

With a ``[planner] budget`` the answer is the budget (a planner stops at
it, overshooting by at most one of its steps). Without one, the planner is
run on the mission's first planning problem capped at one and at n of its
iterations (``Budget(iterations=...)``, n doubled until the difference is
measurable); the difference is the cost of n − 1 iterations, the first run
the fixed cost, and the count of iterations its options ask for (what the
planner passes to :meth:`~trajopt_sat.planning.Termination.iterations`)
gives the whole::

    seconds ≈ t(1) + (t(n) − t(1)) · (N − 1) / (n − 1)

A composite planner (a swarm, then an NLP, then a polish) asks for several
counts; each stage is then extrapolated from its own count in the same
way, which is rough (say so when you quote it). A planner without
iterations is simply timed. The probes run on this machine: an onboard
computer is ``latency_scale`` times slower.
"""

from __future__ import annotations

import time

from ..planning import Budget, Termination


class _Counting(Termination):
    """A termination that records the iteration counts the planner's options ask for."""

    def __init__(self, budget: Budget) -> None:
        super().__init__(budget)
        self.asked: list[int] = []

    def iterations(self, default: int) -> int:
        self.asked.append(int(default))
        return super().iterations(default)


def _probe(planner, problem, iterations: int | None) -> tuple[float, list[int]]:
    term = _Counting(Budget(iterations=iterations))
    t0 = time.perf_counter()
    planner.plan(problem, rng=0, termination=term)
    return time.perf_counter() - t0, term.asked


def estimate_replan_seconds(planner, problem, *, min_span: float = 0.25, max_probe: float = 10.0) -> dict:
    """Measured estimate of one ``planner.plan(problem)`` without a budget (module docstring).

    The second probe's iteration cap doubles (2, 4, 8, ...) until it takes
    ``min_span`` seconds longer than the first, reaches the count asked for
    (then it is the real run, timed), or the probes have used ``max_probe``
    seconds.
    """
    if planner.iteration_unit is None:
        t, _ = _probe(planner, problem, None)
        return {"seconds": t, "source": "timed", "iterations": None}
    t1, asked = _probe(planner, problem, 1)
    top = max(asked, default=1)
    n, tn, spent = 1, t1, t1
    while n < top and tn - t1 < min_span and spent < max_probe:
        n = min(2 * n, top)
        tn, _ = _probe(planner, problem, n)
        spent += tn
    if n >= top:
        return {"seconds": tn, "source": "timed", "iterations": asked}
    per = max(tn - t1, 0.0) / ((n - 1) * max(len(asked), 1))
    extra = sum(max(c - 1, 0) for c in asked)
    return {"seconds": t1 + per * extra, "source": "extrapolated", "iterations": asked, "probe_iterations": n}


def mission_planning_estimate(spec) -> dict:
    """Seconds one replan of the mission file ``spec`` is expected to take, and how that was found."""
    if spec.planner.budget is not None:
        return {"seconds": float(spec.planner.budget), "source": "budget", "iterations": None}
    from .loop import first_window_problem
    from .setup import mission_arguments

    args = mission_arguments(spec)
    problem = first_window_problem(**args)
    return estimate_replan_seconds(args["planner"], problem)


__all__ = ["estimate_replan_seconds", "mission_planning_estimate"]
