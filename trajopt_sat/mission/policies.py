r"""Horizon policies: how long a receding-horizon window is.

At every replan the loop (:func:`trajopt_sat.mission.run_mission`) asks its
policy for the window. The policy sees the current estimate of the
replanning-event rate :math:`\hat\lambda` (1/s: the belief's expected
detection rate, :meth:`trajopt_sat.mission.belief.Belief.event_rate`, plus
the policy's ``extra_rate`` for other events, combined by
:func:`trajopt_sat.horizon.combined_rate`), the planning step ``dt_p`` (s)
and the mission time left (s), and returns the window it asks for, ``rule``
(s), and the shortest window it accepts, ``shortest`` (s). The loop clamps
the window to ``[shortest, remaining]`` and rounds it to whole planning
steps (at least 2).

Built-in policies (the names mission files use):

* :class:`PoissonHorizon` (``poisson``): :math:`\tau = \rho/\hat\lambda`,
  ρ by default :func:`trajopt_sat.horizon.optimal_horizon_factor` (≈ 1.1462),
  at least ``min_steps`` planning steps;
* :class:`FixedHorizon` (``fixed``): :math:`\tau` = ``tau`` s, at least
  ``min_steps`` planning steps;
* :class:`GreedyHorizon` (``greedy``): ``steps`` planning steps;
* :class:`NoHorizon` (``none``): one plan over the whole mission, never
  ended early by an event.

A policy of one's own subclasses :class:`HorizonPolicy` and implements
:meth:`HorizonPolicy.window`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True)
class HorizonPolicy:
    """Base class of horizon policies.

    extra_rate : 1/s, the rate of replanning events other than detections
        (pop-up threats, losses...), added to the belief's detection rate.
    """

    name: ClassVar[str] = "policy"
    #: whether an event may end a window early (``NoHorizon``: never)
    replans_on_events: ClassVar[bool] = True
    extra_rate: float = 0.0

    def __post_init__(self) -> None:
        r = self.extra_rate
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not (math.isfinite(r) and r >= 0):
            raise ValueError(f"policy extra_rate must be a rate >= 0 (1/s), got {r!r}")

    def window(self, rate: float, dt_p: float, remaining: float) -> tuple[float, float]:
        """(rule, shortest) in s: the window asked for at event rate ``rate`` (1/s) and the shortest accepted."""
        raise NotImplementedError

    def log_fields(self) -> dict:
        """Figures of the policy written into every ``replan`` log entry (besides its name)."""
        return {"rho": None}


def _min_steps(value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 2:
        raise ValueError(f"policy min_steps must be an integer >= 2, got {value!r}")
    return value


@dataclass(frozen=True)
class PoissonHorizon(HorizonPolicy):
    """τ = ρ/λ̂ (the seed's Poisson horizon), at least ``min_steps`` planning steps."""

    name: ClassVar[str] = "poisson"
    rho: float | None = None
    min_steps: int = 3

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.rho is None:
            from ..horizon import optimal_horizon_factor

            object.__setattr__(self, "rho", float(optimal_horizon_factor()))
        if isinstance(self.rho, bool) or not isinstance(self.rho, (int, float)) or not (
                math.isfinite(self.rho) and self.rho > 0):
            raise ValueError(f"policy rho must be a positive number, got {self.rho!r}")
        _min_steps(self.min_steps)

    def window(self, rate: float, dt_p: float, remaining: float) -> tuple[float, float]:
        return (self.rho / rate if rate > 0 else math.inf), self.min_steps * dt_p

    def log_fields(self) -> dict:
        return {"rho": self.rho}


@dataclass(frozen=True)
class FixedHorizon(HorizonPolicy):
    """A window of ``tau`` seconds, at least ``min_steps`` planning steps."""

    name: ClassVar[str] = "fixed"
    tau: float = 600.0
    min_steps: int = 3

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.tau, bool) or not isinstance(self.tau, (int, float)) or not (
                math.isfinite(self.tau) and self.tau > 0):
            raise ValueError(f"policy tau must be a positive time (s), got {self.tau!r}")
        _min_steps(self.min_steps)

    def window(self, rate: float, dt_p: float, remaining: float) -> tuple[float, float]:
        return float(self.tau), self.min_steps * dt_p


@dataclass(frozen=True)
class GreedyHorizon(HorizonPolicy):
    """A very short window: ``steps`` planning steps."""

    name: ClassVar[str] = "greedy"
    steps: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 2:
            raise ValueError(f"policy steps must be an integer >= 2, got {self.steps!r}")

    def window(self, rate: float, dt_p: float, remaining: float) -> tuple[float, float]:
        return self.steps * dt_p, dt_p


@dataclass(frozen=True)
class NoHorizon(HorizonPolicy):
    """One plan over the whole mission, flown to the end."""

    name: ClassVar[str] = "none"
    replans_on_events: ClassVar[bool] = False

    def window(self, rate: float, dt_p: float, remaining: float) -> tuple[float, float]:
        return remaining, dt_p


#: the policies mission files name
POLICIES: dict[str, type[HorizonPolicy]] = {p.name: p for p in (PoissonHorizon, FixedHorizon, GreedyHorizon,
                                                                  NoHorizon)}


def clamp_window(policy: HorizonPolicy, rate: float, dt_p: float, remaining: float) -> dict:
    """The window the loop flies: the policy's, clamped to ``[shortest, remaining]``, in planning steps.

    Returns ``tau_rule`` (s, the policy's), ``tau`` (s, clamped), ``clamped``
    (None, ``"min_steps"`` or ``"mission_end"``) and ``plan_steps`` (at least 2).
    """
    rule, lo = policy.window(rate, dt_p, remaining)
    tau, clamped = rule, None
    if tau < lo:
        tau, clamped = lo, "min_steps"
    if tau > remaining:
        tau, clamped = remaining, "mission_end"
    W = min(max(1, int(round(tau / dt_p))), int(math.ceil(remaining / dt_p - 1e-9)))
    W = max(W, 2)  # a planning grid has at least 2 steps; any excess past the mission's end is not flown
    return {"tau_rule": rule, "tau": tau, "clamped": clamped, "plan_steps": W}


__all__ = ["HorizonPolicy", "PoissonHorizon", "FixedHorizon", "GreedyHorizon", "NoHorizon", "POLICIES",
           "clamp_window"]
