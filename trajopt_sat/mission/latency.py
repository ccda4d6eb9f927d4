"""Planning latency: how much mission time a replan costs while the team flies on.

A replan triggered at mission time ``t`` is computed while the team keeps
flying its current plan; the new plan takes over at ``t + L``, from the
state the current plan reaches there (continuously: position and heading).
The latency ``L`` is one of

* ``"none"`` — planning is instantaneous (``L = 0``), the team plans from
  its state at ``t``;
* a number of seconds — a fixed latency;
* ``"budget"`` — the planner's per-replan time budget
  (``PlanningSettings.budget``, the mission file's ``[planner] budget``);
* ``"measured"`` — the planner's measured wall time times ``scale`` (for an
  onboard computer faster or slower than this one). The start state must be
  chosen before the planner runs, so the plan starts at ``t + L̂``, ``L̂`` the
  budget if there is one, else the last replan's charged latency. A plan
  that is ready sooner waits until ``t + L̂``; a plan that is late takes
  over at ``t + L`` and the team joins it by steering through its later
  samples (the log says ``late``). Measured runs are not repeatable to the
  bit: the wall time varies.

Switch times are rounded up to the mission grid. The first plan of a
mission is made before take-off and charged nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: the named latency modes (a number of seconds is the fourth kind)
LATENCY_MODES = ("none", "budget", "measured")


@dataclass(frozen=True)
class Latency:
    """A latency rule (module docstring): ``mode`` one of :data:`LATENCY_MODES` or ``"fixed"``."""

    mode: str = "none"
    seconds: float = 0.0  # the fixed latency, s
    scale: float = 1.0  # multiplies measured wall time

    @classmethod
    def parse(cls, value, *, scale: float = 1.0, budget: float | None = None) -> "Latency":
        """``"none"``, ``"budget"``, ``"measured"`` or seconds >= 0; ``budget`` is the planner's (checked for ``"budget"``)."""
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"latency_scale must be a positive number, got {scale!r}")
        if isinstance(value, str):
            if value not in LATENCY_MODES:
                raise ValueError(f"latency must be one of {', '.join(LATENCY_MODES)} or a number of seconds, "
                                 f"got {value!r}")
            if value == "budget" and budget is None:
                raise ValueError("latency 'budget' charges the planner's budget: give the planner a budget "
                                 "(PlanningSettings.budget, [planner] budget in a mission file)")
            return cls(value, 0.0, float(scale))
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
            raise ValueError(f"latency must be one of {', '.join(LATENCY_MODES)} or a number of seconds >= 0, "
                             f"got {value!r}")
        return cls("fixed", float(value), float(scale)) if value > 0 else cls("none", 0.0, float(scale))

    @property
    def name(self) -> str:
        return f"{self.seconds:g}" if self.mode == "fixed" else self.mode

    def estimate(self, budget: float | None, last: float) -> float:
        """Seconds between the trigger and the switch the plan is made for (known before planning)."""
        if self.mode == "none":
            return 0.0
        if self.mode == "fixed":
            return self.seconds
        if self.mode == "budget":
            return float(budget)
        return float(budget) if budget is not None else float(last)

    def charged(self, estimate: float, wall: float) -> float:
        """Seconds of mission time the replan costs, given its estimate and its measured wall time."""
        if self.mode != "measured":
            return estimate
        return max(estimate, wall * self.scale)


def steps_for(seconds: float, dt: float) -> int:
    """Mission-grid steps covering ``seconds`` (rounded up; exact multiples are not rounded)."""
    return int(math.ceil(seconds / dt - 1e-9)) if seconds > 0 else 0


__all__ = ["LATENCY_MODES", "Latency", "steps_for"]
