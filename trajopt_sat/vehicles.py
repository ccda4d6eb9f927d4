"""Vehicles: fixed-wing UAVs (constant speed and altitude, bounded turn rate) and a team view of them.

Paths and plans are in :mod:`trajopt_sat.paths`, steering in
:mod:`trajopt_sat.steering`, plan files in :mod:`trajopt_sat.planfile`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np


def _finite_positive(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


@dataclass(frozen=True)
class Vehicle:
    """A fixed-wing UAV (immutable).

    speed : m/s (constant); max_turn_rate : rad/s; altitude : m above sea
    level (constant); start : (x, y) m; heading : rad.
    """

    name: str
    speed: float
    max_turn_rate: float
    altitude: float
    start: tuple[float, float]
    heading: float = math.pi / 2

    def __post_init__(self) -> None:
        _finite_positive(f"vehicle {self.name!r} speed", self.speed)
        _finite_positive(f"vehicle {self.name!r} max_turn_rate", self.max_turn_rate)
        if not math.isfinite(float(self.altitude)):
            raise ValueError(f"vehicle {self.name!r} altitude must be finite, got {self.altitude!r}")
        s = tuple(float(c) for c in self.start)
        if len(s) != 2 or not all(math.isfinite(c) for c in s):
            raise ValueError(f"vehicle {self.name!r} start must be two finite coordinates, got {self.start!r}")
        if not math.isfinite(float(self.heading)):
            raise ValueError(f"vehicle {self.name!r} heading must be finite, got {self.heading!r}")
        object.__setattr__(self, "start", s)

    @property
    def turn_radius(self) -> float:
        """Minimum turn radius v / omega_max, metres."""
        return self.speed / self.max_turn_rate

    def check_start(self, bounds: tuple[float, float, float, float]) -> None:
        xmin, xmax, ymin, ymax = bounds
        x, y = self.start
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise ValueError(
                f"vehicle {self.name!r} start {self.start!r} m is outside the region "
                f"[{xmin}, {xmax}] x [{ymin}, {ymax}] m"
            )



class Team:
    """A read-only view of a team's vehicles as arrays, in team order (U vehicles).

    Every property is a fresh array: ``speeds`` (U,) m/s, ``turn_rates`` (U,)
    rad/s, ``altitudes`` (U,) m above sea level, ``starts`` (U, 2) m,
    ``headings`` (U,) rad at the start, ``states`` (U, 3) ``(x, y,
    heading)``, and ``names``. ``Scenario.team`` is the scenario's team.
    """

    __slots__ = ("vehicles",)

    def __init__(self, vehicles: Sequence[Vehicle]) -> None:
        self.vehicles = tuple(vehicles)

    def __len__(self) -> int:
        return len(self.vehicles)

    def __iter__(self):
        return iter(self.vehicles)

    def __getitem__(self, i: int) -> Vehicle:
        return self.vehicles[i]

    def __repr__(self) -> str:
        return f"Team({', '.join(v.name for v in self.vehicles)})"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.vehicles)

    @property
    def speeds(self) -> np.ndarray:
        return np.array([v.speed for v in self.vehicles], dtype=float)

    @property
    def turn_rates(self) -> np.ndarray:
        return np.array([v.max_turn_rate for v in self.vehicles], dtype=float)

    @property
    def altitudes(self) -> np.ndarray:
        return np.array([v.altitude for v in self.vehicles], dtype=float)

    @property
    def starts(self) -> np.ndarray:
        return np.array([v.start for v in self.vehicles], dtype=float).reshape(len(self.vehicles), 2)

    @property
    def headings(self) -> np.ndarray:
        return np.array([v.heading for v in self.vehicles], dtype=float)

    @property
    def states(self) -> np.ndarray:
        return np.array([[v.start[0], v.start[1], v.heading] for v in self.vehicles], dtype=float).reshape(
            len(self.vehicles), 3)


__all__ = ["Team", "Vehicle"]
