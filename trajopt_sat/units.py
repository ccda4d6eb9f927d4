"""Units: one internal system, conversions at the edges.

Everything inside trajopt_sat is SI: lengths in metres, times in seconds,
speeds in m/s, angles in radians, turn rates in rad/s. The seed states its
scenarios in nautical miles, knots, feet and degrees (Chapter 3) or statute
miles and mph (Chapter 5); the scenario builders and file readers convert with
the constants below, and reports convert back only for display.

Information (the trace of a Fisher information matrix of the state
``(x, vx, y, vy)``) is therefore in ``1/m^2 + s^2/m^2``; G is reported in the
same units.
"""

from __future__ import annotations

import math

# lengths (metres)
M = 1.0
KM = 1000.0
NMI = 1852.0
MILE = 1609.344
FT = 0.3048

# times (seconds)
S = 1.0
MIN = 60.0
HOUR = 3600.0

# speeds (m/s)
KNOT = NMI / HOUR
MPH = MILE / HOUR

# angles (radians)
DEG = math.pi / 180.0

LENGTH_UNITS: dict[str, float] = {"m": M, "km": KM, "nmi": NMI, "mi": MILE, "ft": FT}
TIME_UNITS: dict[str, float] = {"s": S, "min": MIN, "h": HOUR}


def length_factor(name: str) -> float:
    """Metres per unit ``name`` (one of m, km, nmi, mi, ft)."""
    try:
        return LENGTH_UNITS[name]
    except KeyError:
        raise ValueError(f"unknown length unit {name!r}; expected one of {sorted(LENGTH_UNITS)}") from None


def time_factor(name: str) -> float:
    """Seconds per unit ``name`` (one of s, min, h)."""
    try:
        return TIME_UNITS[name]
    except KeyError:
        raise ValueError(f"unknown time unit {name!r}; expected one of {sorted(TIME_UNITS)}") from None
