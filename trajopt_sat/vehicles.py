"""Vehicles: fixed-wing UAVs (constant speed and altitude, bounded turn rate) and a team view of them.

Paths and plans are in :mod:`trajopt_sat.paths`, steering in
:mod:`trajopt_sat.steering`, plan files in :mod:`trajopt_sat.planfile`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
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


#: m: the largest measurement noise a look may have (larger than any map: it tells nothing)
MAX_SIGMA = 1e6

#: the fraction of each vehicle's turn-rate limit the planners keep in reserve for the autopilot
#: (``Scenario.turn_margin``): every planner plans with ``(1 - turn_margin) * max_turn_rate``
DEFAULT_TURN_MARGIN = 0.1


def check_turn_margin(value) -> float:
    """``value`` as a turn margin (a fraction in [0, 1)); ValueError naming ``turn_margin`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not (
            0.0 <= float(value) < 1.0):
        raise ValueError(f"turn_margin must be a fraction in [0, 1) of the turn-rate limit, got {value!r}")
    return float(value)


class VehicleError(ValueError):
    """A vehicle value the scenario cannot use: ``vehicle`` (its name) and ``quantity`` name the culprit.

    ``quantity`` is ``"max_turn_rate"``, ``"altitude"``, ``"start"``, ``"grid"`` (the time step is
    too long for the speed) or ``"sensor"`` (the sensor is too noisy from any altitude).
    """

    def __init__(self, vehicle: str, quantity: str, message: str) -> None:
        self.vehicle = vehicle
        self.quantity = quantity
        super().__init__(message)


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

    def with_turn_margin(self, turn_margin: float) -> "Vehicle":
        """This vehicle with the planning limit ``(1 - turn_margin) * max_turn_rate`` as its turn rate."""
        m = check_turn_margin(turn_margin)
        return self if m == 0.0 else replace(self, max_turn_rate=self.max_turn_rate * (1.0 - m))

    def check_kinematics(self, bounds: tuple[float, float, float, float], dt: float) -> None:
        """Refuse a vehicle the time grid and the region cannot represent (:class:`VehicleError`).

        The path model flies one arc per step of ``dt`` seconds inside the
        rectangle ``bounds``, and a vehicle turns back inside the region from
        one step and one turn radius before its edge (the look-ahead of
        :mod:`trajopt_sat.steering`). Across the region that room is needed on
        both sides: ``2 * (turn radius + speed * dt)`` must not exceed the
        region's smaller side, or no flyable path can be steered inside it.
        The quantity named is ``"grid"`` when the step is the larger term
        (a slower speed or a shorter ``dt`` helps), else ``"max_turn_rate"``.
        """
        xmin, xmax, ymin, ymax = bounds
        side = min(xmax - xmin, ymax - ymin)
        step = self.speed * dt
        need = 2.0 * (self.turn_radius + step)
        if not need <= side:
            quantity = "grid" if step >= self.turn_radius else "max_turn_rate"
            raise VehicleError(
                self.name, quantity,
                f"vehicle {self.name!r} at speed {self.speed:g} m/s and max_turn_rate {self.max_turn_rate:g} rad/s "
                f"needs 2 x (turn radius {self.turn_radius:g} m + one step of {dt:g} s, {step:g} m) = {need:g} m to "
                f"turn back inside the region, more than its smaller side ({side:g} m): "
                + ("use a slower speed or a shorter time step" if quantity == "grid"
                   else "use a higher turn rate or a slower speed"))

    def check_altitude(self, terrain_altitude: np.ndarray, sensor) -> None:
        """Refuse an altitude from which ``sensor`` sees nothing anywhere on the terrain.

        ``sensor.max_range(altitude, lowest terrain)`` is the largest footprint
        radius; a camera below the lowest terrain has none (G would be 0
        without a word). A definite-range sensor does not depend on altitude.
        """
        lo, hi = float(np.min(terrain_altitude)), float(np.max(terrain_altitude))
        r = float(sensor.max_range(float(self.altitude), lo))
        if not (math.isfinite(r) and r > 0):
            raise VehicleError(self.name, "altitude",
                f"vehicle {self.name!r} altitude {float(self.altitude):g} m is not above the terrain (altitudes "
                f"{lo:g} m to {hi:g} m above sea level): its sensor sees nothing from there")
        # the noisiest look: from the highest point above the lowest terrain
        worst = float(np.max(sensor.sigma(np.array([max(float(self.altitude) - lo, 0.0)]))))
        if not (math.isfinite(worst) and 0 < worst <= MAX_SIGMA):
            least = float(np.max(sensor.sigma(np.array([0.0]))))
            too_noisy = not (math.isfinite(least) and 0 < least <= MAX_SIGMA)
            raise VehicleError(self.name, "sensor" if too_noisy else "altitude",
                f"vehicle {self.name!r}: its sensor's measurement noise from altitude {float(self.altitude):g} m "
                f"over the lowest terrain ({lo:g} m) is {worst:g} m; it must be positive and at most {MAX_SIGMA:g} m "
                f"(a look noisier than any map carries no information and its 1/sigma^2 underflows the tracker)")

    def check_start(self, bounds: tuple[float, float, float, float]) -> None:
        xmin, xmax, ymin, ymax = bounds
        x, y = self.start
        if not (xmin <= x <= xmax and ymin <= y <= ymax):
            raise VehicleError(self.name, "start",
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


__all__ = ["DEFAULT_TURN_MARGIN", "Team", "Vehicle", "VehicleError", "check_turn_margin"]
