"""Sensors: footprint, detection probability and measurement noise (eq. 3.4-3.6).

A downward-looking camera on a UAV at altitude ``h`` (m above sea level) sees
a target on terrain of altitude ``a`` when the angle to it,
``theta_t = atan(d / (h - a))`` (eq. 3.4, ``d`` the horizontal distance), is
below the half-angle ``theta``; equivalently ``d < (h - a) tan(theta)``. A
target in view is detected with probability ``P_D,terrain + delta_r B_r``
(eq. 3.5-3.6, Table 3.1). The seed's ``theta ~ 51 deg`` is the angle that
reaches 2 nmi from 9,842.5 ft: ``theta = atan(2 nmi / 9,842.5 ft)``.

A :class:`DiskSensor` is the definite-range sensor of Chapter 5 (certain
detection within a fixed ground radius).

Every consumer of a sensor -- the evaluator and the mission truth (through
:mod:`trajopt_sat.looks`), the mission belief, the convex bound, the NLP
surrogate and its calibration, the patterns -- uses it only through the
:class:`Sensor` protocol, so a user's own sensor class works everywhere a
built-in one does without subclassing anything here.

Measurement noise: the seed's Figure 3.10 shows the position-error standard
deviation growing with ``dalt`` but does not tabulate it. This toolkit uses a
linear model, ``sigma_v(dalt) = sigma0 + slope * dalt`` (metres), with the
defaults ``sigma0 = 1 m`` and ``slope = 0.005`` (5 m at 800 m above the
target, 15 m at 2,800 m), both parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np

from . import units
from .world import TERRAIN_NAMES, Terrain

#: Table 3.1 (P_D,terrain, road bonus)
TABLE_3_1: dict[str, tuple[float, float]] = {
    "desert": (0.90, 0.05),
    "mountain": (0.50, 0.25),
    "forest": (0.10, 0.40),
}

CH3_HALF_ANGLE = math.atan((2 * units.NMI) / (9842.5 * units.FT))


@runtime_checkable
class Sensor(Protocol):
    """What the toolkit needs from a sensor (all arrays elementwise, SI units).

    A structural :class:`typing.Protocol` rather than an abstract base class:
    a sensor is a small value object, and a user's class (a dataclass, say)
    qualifies by having these members, without importing or subclassing
    anything from this package. It is ``runtime_checkable`` so that
    :class:`~trajopt_sat.scenario.Scenario` can refuse an object that lacks
    a member with a clear message (``isinstance`` checks only that the
    members exist, not their signatures).

    The look model (:mod:`trajopt_sat.looks`) asks, for a target at
    horizontal distance ``d`` (m) from a UAV flying ``dalt`` m above the
    terrain under the target, whether it is in view (:meth:`visible`), with
    what probability one look detects it (:meth:`detection_probability`, by
    terrain code and road flag) and with what position noise
    (:meth:`sigma`). Planners, the bound and the belief size things by the
    footprint radius (:meth:`detection_range`, a function of ``dalt`` for a
    camera, constant for a definite-range sensor) and the candidate search
    by its largest value (:meth:`max_range`). Mission files override
    parameters through :meth:`with_parameters`.

    Looks happen at the scenario's samples (``Scenario.dt``); a sensor's own
    snapshot period, if it has one, is descriptive.
    """

    def visible(self, d: np.ndarray, dalt: np.ndarray) -> np.ndarray:
        """(...) bool: target in view at ground distance ``d`` m from a UAV ``dalt`` m above it."""
        ...

    def detection_probability(self, terrain: np.ndarray, on_road: np.ndarray) -> np.ndarray:
        """(...) float in [0, 1]: P_D of one look at a target in view, by terrain code and road flag."""
        ...

    def sigma(self, dalt: np.ndarray) -> np.ndarray:
        """(...) m > 0: position measurement standard deviation per axis of a look from ``dalt`` m above."""
        ...

    def detection_range(self, dalt: np.ndarray) -> np.ndarray:
        """(...) m >= 0: ground radius of the footprint from ``dalt`` m above the target."""
        ...

    def max_range(self, uav_altitude: float, min_terrain_altitude: float) -> float:
        """m: the largest footprint radius over the terrain (the candidate search radius of the looks)."""
        ...

    def with_parameters(self, values: Mapping[str, float], *, length_factor: float = 1.0) -> "Sensor":
        """A copy with mission-file parameters (file units; lengths times ``length_factor``) applied.

        Raises ValueError naming a parameter the sensor does not have.
        """
        ...


def _pd_table(pd: dict[str, tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    n = max(TERRAIN_NAMES.values()) + 1
    base = np.zeros(n)
    bonus = np.zeros(n)
    for name, (p, b) in pd.items():
        if name not in TERRAIN_NAMES:
            raise ValueError(f"sensor pd: unknown terrain {name!r}; known: {sorted(TERRAIN_NAMES)}")
        if not (0 <= p <= 1 and 0 <= b <= 1 and p + b <= 1):
            raise ValueError(f"sensor pd[{name!r}] = ({p}, {b}): P_D and P_D + bonus must lie in [0, 1]")
        base[TERRAIN_NAMES[name]] = p
        bonus[TERRAIN_NAMES[name]] = b
    return base, bonus


@dataclass(frozen=True)
class CameraSensor:
    """Downward camera: eq. 3.4-3.6 with a linear sigma_v(dalt).

    half_angle : rad; period : s between snapshots; pd : terrain name ->
    (P_D,terrain, road bonus); sigma0 : m; sigma_slope : m per m of dalt.
    """

    half_angle: float = CH3_HALF_ANGLE
    period: float = 10.0
    pd: dict = field(default_factory=lambda: dict(TABLE_3_1))
    sigma0: float = 1.0
    sigma_slope: float = 0.005

    def __post_init__(self) -> None:
        if not (0 < self.half_angle < math.pi / 2):
            raise ValueError(f"sensor half_angle must be in (0, pi/2) rad, got {self.half_angle!r}")
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"sensor period must be positive, got {self.period!r}")
        if not (self.sigma0 > 0 and math.isfinite(self.sigma0)):
            raise ValueError(f"sensor sigma0 must be positive, got {self.sigma0!r}")
        if not (self.sigma_slope >= 0 and math.isfinite(self.sigma_slope)):
            raise ValueError(f"sensor sigma_slope must be >= 0, got {self.sigma_slope!r}")
        base, bonus = _pd_table(self.pd)
        object.__setattr__(self, "_base", base)
        object.__setattr__(self, "_bonus", bonus)

    kind = "camera"
    #: mission-file parameter -> (field, unit factor: "deg" for degrees, None for SI)
    FILE_PARAMETERS = {"half_angle": ("half_angle", "deg"), "period": ("period", None), "sigma0": ("sigma0", None),
                       "sigma_slope": ("sigma_slope", None)}

    def detection_range(self, dalt) -> np.ndarray:
        """Ground radius of the footprint, m, for a height ``dalt`` (m) above the target."""
        return np.maximum(np.asarray(dalt, dtype=float), 0.0) * math.tan(self.half_angle)

    def max_range(self, uav_altitude: float, min_terrain_altitude: float) -> float:
        return float(self.detection_range(uav_altitude - min_terrain_altitude))

    def visible(self, d, dalt) -> np.ndarray:
        """Eq. 3.4: ``atan(d/dalt) < theta`` (False where the UAV is not above the target)."""
        d = np.asarray(d, dtype=float)
        dalt = np.asarray(dalt, dtype=float)
        return (dalt > 0) & (d < dalt * math.tan(self.half_angle))

    def detection_probability(self, terrain, on_road) -> np.ndarray:
        """Eq. 3.5-3.6 for targets in view: ``P_D,terrain + delta_r * B_r``."""
        t = np.asarray(terrain, dtype=np.int64)
        return self._base[t] + np.where(np.asarray(on_road, dtype=bool), self._bonus[t], 0.0)

    def sigma(self, dalt) -> np.ndarray:
        """Position measurement standard deviation per axis, m (linear in dalt)."""
        return self.sigma0 + self.sigma_slope * np.maximum(np.asarray(dalt, dtype=float), 0.0)

    def draw(self, p, rng: np.random.Generator) -> np.ndarray:
        """Bernoulli detection draws with probabilities ``p`` from ``rng``."""
        return rng.random(np.shape(p)) < p

    def with_parameters(self, values: Mapping[str, float], *, length_factor: float = 1.0) -> "CameraSensor":
        """Mission-file overrides: ``half_angle`` (degrees), ``period`` (s), ``sigma0`` (m), ``sigma_slope``."""
        return _with_file_parameters(self, values, length_factor)


def _with_file_parameters(sensor, values: Mapping[str, float], length_factor: float):
    """``dataclasses.replace`` of a built-in sensor by its ``FILE_PARAMETERS`` table."""
    table = type(sensor).FILE_PARAMETERS
    kw = {}
    for k, v in values.items():
        if k not in table:
            raise ValueError(f"sensor: {k!r} is not a parameter of the {sensor.kind} sensor; known: {sorted(table)}")
        name, unit = table[k]
        if unit == "deg":
            kw[name] = float(float(v) * units.DEG)
        elif unit == "length":
            kw[name] = float(v) * length_factor
        else:
            kw[name] = float(v)
    return replace(sensor, **kw)


@dataclass(frozen=True)
class DiskSensor:
    """Definite-range sensor: detection probability ``pd`` within ``radius`` metres."""

    radius: float
    period: float = 10.0
    pd_value: float = 1.0
    sigma_value: float = 10.0

    kind = "disk"
    #: mission-file parameter -> (field, unit: "length" for the file's length unit, None for SI)
    FILE_PARAMETERS = {"radius": ("radius", "length"), "pd": ("pd_value", None), "sigma": ("sigma_value", None),
                       "period": ("period", None)}

    def __post_init__(self) -> None:
        if not (self.radius > 0 and math.isfinite(self.radius)):
            raise ValueError(f"sensor radius must be positive, got {self.radius!r}")
        if not (self.period > 0 and math.isfinite(self.period)):
            raise ValueError(f"sensor period must be positive, got {self.period!r}")
        if not (0 <= self.pd_value <= 1):
            raise ValueError(f"sensor pd_value must lie in [0, 1], got {self.pd_value!r}")
        if not (self.sigma_value > 0):
            raise ValueError(f"sensor sigma_value must be positive, got {self.sigma_value!r}")

    def detection_range(self, dalt) -> np.ndarray:
        return np.full(np.shape(dalt), self.radius)

    def max_range(self, uav_altitude: float, min_terrain_altitude: float) -> float:
        return float(self.radius)

    def visible(self, d, dalt) -> np.ndarray:
        return np.asarray(d, dtype=float) < self.radius

    def detection_probability(self, terrain, on_road) -> np.ndarray:
        return np.full(np.shape(terrain), self.pd_value)

    def sigma(self, dalt) -> np.ndarray:
        return np.full(np.shape(dalt), self.sigma_value)

    def draw(self, p, rng: np.random.Generator) -> np.ndarray:
        return rng.random(np.shape(p)) < p

    def with_parameters(self, values: Mapping[str, float], *, length_factor: float = 1.0) -> "DiskSensor":
        """Mission-file overrides: ``radius`` (file length unit), ``pd``, ``sigma`` (m), ``period`` (s)."""
        return _with_file_parameters(self, values, length_factor)


def default_camera(period: float = 10.0) -> CameraSensor:
    """The camera a scenario gets when none is given: Section 3.6's (half-angle 51.0 deg, sigma_v = 1 m +
    0.005 dalt) taking a snapshot every ``period`` s, with Table 3.1's P_D for desert, mountain and forest and
    the open-ground (desert) values 0.90 + 0.05 on a road for the terrains Table 3.1 does not list."""
    pd = {n: TABLE_3_1.get(n, TABLE_3_1["desert"]) for n in TERRAIN_NAMES}
    return CameraSensor(half_angle=CH3_HALF_ANGLE, period=period, pd=pd)


__all__ = ["CameraSensor", "DiskSensor", "Sensor", "TABLE_3_1", "CH3_HALF_ANGLE", "Terrain", "default_camera"]
