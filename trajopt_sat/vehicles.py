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

    def check_altitude(self, terrain_altitude: np.ndarray, sensor, *, cell_size: float | None = None,
                       reach: float | None = None) -> None:
        """Refuse an altitude that does not clear the terrain it can reach, or from which ``sensor`` sees nothing.

        The vehicle flies at a constant altitude, so it must be above the
        highest terrain under any point it can fly over: the cells of
        ``terrain_altitude`` (m above sea level, rows from the south, cells of
        ``cell_size`` m) within ``reach`` m (the speed times the mission's
        duration) of its start, or the whole raster when ``cell_size`` or
        ``reach`` is None. Over that terrain the sensor's footprint must be
        non-empty (``sensor.detection_range`` over the highest terrain
        reached > 0) and its noise over the lowest at most :data:`MAX_SIGMA`.
        A definite-range sensor sees the same from any altitude, but the
        vehicle still has to clear the terrain.
        """
        below = terrain_within(terrain_altitude, cell_size, self.start, reach)
        lo, hi = float(np.min(below)), float(np.max(below))
        alt = float(self.altitude)
        where = "" if below.size == np.size(terrain_altitude) else f" within its reach ({float(reach):g} m of flight)"
        if not alt > hi:
            raise VehicleError(self.name, "altitude",
                f"vehicle {self.name!r} altitude {alt:g} m is not above the terrain (altitudes {lo:g} m to "
                f"{hi:g} m above sea level){where}: it would fly into terrain {hi:g} m high; fly above {hi:g} m")
        r = float(np.max(sensor.detection_range(np.array([alt - hi]))))
        if not (math.isfinite(r) and r > 0):
            raise VehicleError(self.name, "altitude",
                f"vehicle {self.name!r} altitude {alt:g} m: its sensor sees nothing over the highest terrain it "
                f"flies over ({hi:g} m above sea level; footprint radius {r:g} m)")
        # the noisiest look: from the highest point above the lowest terrain
        worst = float(np.max(sensor.sigma(np.array([alt - lo]))))
        if not (math.isfinite(worst) and 0 < worst <= MAX_SIGMA):
            least = float(np.max(sensor.sigma(np.array([0.0]))))
            too_noisy = not (math.isfinite(least) and 0 < least <= MAX_SIGMA)
            raise VehicleError(self.name, "sensor" if too_noisy else "altitude",
                f"vehicle {self.name!r}: its sensor's measurement noise from altitude {alt:g} m "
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



def terrain_within(terrain_altitude, cell_size: float | None, start, reach: float | None) -> np.ndarray:
    """The altitudes (1-D, m) of the cells any point of which lies within ``reach`` m of ``start``.

    ``terrain_altitude`` is (H, W), row 0 the southernmost, cells of
    ``cell_size`` m with the region's lower-left corner at (0, 0). With
    ``cell_size`` or ``reach`` None, or a reach beyond every corner of the
    region, every cell.
    """
    a = np.asarray(terrain_altitude, dtype=float)
    if cell_size is None or reach is None or a.ndim != 2:
        return a.ravel()
    h, w = a.shape
    x, y = (float(c) for c in start)
    corners = np.hypot(np.array([x, x, x - w * cell_size, x - w * cell_size]),
                       np.array([y, y - h * cell_size, y, y - h * cell_size]))
    if reach >= corners.max():
        return a.ravel()
    i0, i1 = (int(np.clip(np.floor(v / cell_size), 0, h)) for v in (y - reach, y + reach))
    j0, j1 = (int(np.clip(np.floor(v / cell_size), 0, w)) for v in (x - reach, x + reach))
    rows = np.arange(i0, min(i1 + 1, h))
    cols = np.arange(j0, min(j1 + 1, w))
    if rows.size == 0 or cols.size == 0:  # a start outside the region (refused by check_start)
        return a.ravel()
    # the nearest point of each cell to the start
    dy = np.clip(y, rows * cell_size, (rows + 1) * cell_size) - y
    dx = np.clip(x, cols * cell_size, (cols + 1) * cell_size) - x
    near = dy[:, None] ** 2 + dx[None, :] ** 2 <= reach * reach
    return a[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1][near]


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


__all__ = ["DEFAULT_TURN_MARGIN", "Team", "Vehicle", "VehicleError", "check_turn_margin", "terrain_within"]
