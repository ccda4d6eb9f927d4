"""Vehicles: fixed-wing UAVs (constant speed and altitude, bounded turn rate) and a team view of them.

Paths and plans are in :mod:`trajopt_sat.paths`, steering in
:mod:`trajopt_sat.steering`, plan files in :mod:`trajopt_sat.planfile`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np


def _finite(name: str, value) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {type(value).__name__} {value!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v


def _finite_positive(name: str, value) -> float:
    v = _finite(name, value)
    if v <= 0:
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
        _finite(f"vehicle {self.name!r} altitude", self.altitude)
        try:
            s = tuple(float(c) for c in self.start)
        except (TypeError, ValueError):
            s = ()
        if len(s) != 2 or not all(math.isfinite(c) for c in s):
            raise ValueError(f"vehicle {self.name!r} start must be two finite coordinates (x, y) m, got {self.start!r}")
        _finite(f"vehicle {self.name!r} heading", self.heading)
        object.__setattr__(self, "start", s)

    @property
    def turn_radius(self) -> float:
        """Minimum turn radius v / omega_max, metres."""
        return self.speed / self.max_turn_rate

    def check_kinematics(self, bounds: tuple[float, float, float, float], dt: float) -> None:
        """Refuse a vehicle the time grid and the region cannot represent (ValueError naming the limit).

        The path model flies one arc per step of ``dt`` seconds inside the
        rectangle ``bounds``: one step (``speed * dt``) must be shorter than the
        region's smaller side, and the tightest turning circle (diameter ``2 *
        speed / max_turn_rate``) must fit in it, or no flyable path can stay in
        the region.
        """
        xmin, xmax, ymin, ymax = bounds
        side = min(xmax - xmin, ymax - ymin)
        step = self.speed * dt
        if not step < side:
            raise ValueError(
                f"vehicle {self.name!r} speed {self.speed:g} m/s flies {step:g} m in one step of {dt:g} s, more "
                f"than the region's smaller side ({side:g} m): the speed must be below {side / dt:g} m/s on this grid")
        diameter = 2.0 * self.turn_radius
        if not diameter <= side:
            raise ValueError(
                f"vehicle {self.name!r} max_turn_rate {self.max_turn_rate:g} rad/s at speed {self.speed:g} m/s "
                f"turns on a circle of diameter {diameter:g} m, larger than the region's smaller side ({side:g} m): "
                f"the turn rate must be at least {2.0 * self.speed / side:g} rad/s for the vehicle to stay inside")

    def check_altitude(self, terrain_altitude: np.ndarray, sensor) -> None:
        """Refuse an altitude from which ``sensor`` sees nothing anywhere on the terrain.

        ``sensor.max_range(altitude, lowest terrain)`` is the largest footprint
        radius; a camera below the lowest terrain has none (G would be 0
        without a word). A definite-range sensor does not depend on altitude.
        """
        lo, hi = float(np.min(terrain_altitude)), float(np.max(terrain_altitude))
        r = float(sensor.max_range(float(self.altitude), lo))
        if not (math.isfinite(r) and r > 0):
            raise ValueError(
                f"vehicle {self.name!r} altitude {float(self.altitude):g} m is not above the terrain (altitudes "
                f"{lo:g} m to {hi:g} m above sea level): its sensor sees nothing from there")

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
