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

Measurement noise: the seed's Figure 3.10 shows the position-error standard
deviation growing with ``dalt`` but does not tabulate it. This toolkit uses a
linear model, ``sigma_v(dalt) = sigma0 + slope * dalt`` (metres), with the
defaults ``sigma0 = 1 m`` and ``slope = 0.005`` (5 m at 800 m above the
target, 15 m at 2,800 m), both parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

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


@dataclass(frozen=True)
class DiskSensor:
    """Definite-range sensor: detection probability ``pd`` within ``radius`` metres."""

    radius: float
    period: float = 10.0
    pd_value: float = 1.0
    sigma_value: float = 10.0

    kind = "disk"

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


Sensor = CameraSensor | DiskSensor

__all__ = ["CameraSensor", "DiskSensor", "Sensor", "TABLE_3_1", "CH3_HALF_ANGLE", "Terrain"]
