r"""Calibration of the NLP's smooth look model to the evaluator, over a whole pass.

The evaluator (:mod:`trajopt_sat.evaluation`) makes a *look* at every sample
of the time grid: a target within the footprint radius ``r`` is detected with
probability ``P_D``, independently per look. A smooth surrogate replaces the
indicator ``d < r`` by a footprint ``g(d) = exp(-ln 2 (d^2/r^2)^m)`` and the
per-look detection by a hazard ``lambda g(d)``; the surrogate's probability
of detecting a target is ``1 - exp(-sum_looks lambda g(d))``.

Calibrating ``lambda`` to *one* look (``lambda = -ln(1 - P_D)``) is wrong as
soon as looks accumulate: on a straight pass at offset ``x`` a target is
looked at about ``2 sqrt(r^2 - x^2) / s`` times (``s`` the distance flown per
sample), and the tails of ``g`` outside ``r`` add up over those ~10 looks.
With ``P_D`` near 1 (hazard 4.6 at the usual cap of 0.99) a target at
1.25 r then counts as 99 % found where the evaluator says 0, and a refiner
pushes targets into the band just outside the footprint.

This module calibrates over the *pass*, the unit in which a path sweeps the
ground. For a straight pass at offset ``xi = x / r`` flown with spacing
``s`` (``rho = r / s`` samples per footprint radius) and a uniformly random
phase of the samples along the pass:

* the evaluator: the number of looks inside the footprint is
  ``floor(c) + Bernoulli(frac(c))`` with ``c = 2 rho sqrt(1 - xi^2)``, so
  the detection probability is
  ``P(xi) = 1 - [(1 - f) q^floor(c) + f q^(floor(c)+1)]``, ``q = 1 - P_D``,
  ``f = frac(c)`` (:func:`pass_detection`);
* the surrogate: the phase-averaged sum of ``g`` over the pass is exactly
  ``rho G_m(xi)`` with ``G_m(xi) = int exp(-ln 2 (xi^2 + t^2)^m) dt``
  (:func:`pass_integral`), so its detection is ``1 - exp(-lambda rho G_m(xi))``.

The calibrated per-look hazard (:func:`calibrated_hazard`) puts the
surrogate's 50 % point of a pass where the evaluator's is: ``c50(q)`` is the
chord (in samples) at which the evaluator's pass detection is 1/2
(:func:`half_chord`), ``xi50 = sqrt(1 - (c50 / 2 rho)^2)`` and
``lambda = ln 2 / (rho G_m(xi50))``. Where even a centred pass detects with
less than 1/2 (small ``P_D`` or few looks per pass), the centre is matched
instead: ``lambda = -ln(1 - P(0)) / (rho G_m(0))``. Because the hazard is
fitted to a pass (about ``2 rho`` looks) rather than to one look, it does not
saturate as looks accumulate; a second pass adds a second pass's hazard.

For the information surrogate (``"g2"``, expected observations) the look
weight is scaled by :func:`observation_scale` so that the expected number of
observations of a centred pass equals the evaluator's ``P_D c(0)``.

Everything is in units of the footprint radius, so one table per footprint
order serves every sensor, altitude, speed and sampling rate.
"""

from __future__ import annotations

import functools
import math

import numpy as np

LN2 = math.log(2.0)
#: xi grid of the tabulated pass integral (footprint radii); beyond it G_m is ~0
_XI_MAX = 3.0
_XI_N = 3001


@functools.lru_cache(maxsize=None)
def _table(order: int) -> tuple[np.ndarray, np.ndarray]:
    """(xi grid, G_m(xi)) by the trapezoid rule on a fine t grid (exact to ~1e-10)."""
    if int(order) != order or order < 1:
        raise ValueError(f"footprint order must be a positive integer, got {order!r}")
    xi = np.linspace(0.0, _XI_MAX, _XI_N)
    t = np.linspace(0.0, 4.0, 8001)
    u = xi[:, None] ** 2 + t[None, :] ** 2
    with np.errstate(over="ignore", under="ignore"):
        g = np.exp(-LN2 * u ** int(order))
    dt = t[1] - t[0]
    G = 2.0 * dt * (g.sum(axis=1) - 0.5 * (g[:, 0] + g[:, -1]))  # trapezoid rule; symmetric in t
    return xi, G


def pass_integral(xi, order: int) -> np.ndarray:
    """``G_m(xi) = int exp(-ln 2 (xi^2 + t^2)^m) dt``: the smooth footprint summed over a unit-spacing pass.

    xi : offset of the pass from the target in footprint radii (any shape);
    order : ``m``. ``rho * G_m(xi)`` is the phase-averaged sum of the
    footprint over the looks of a pass with ``rho`` samples per radius.
    """
    grid, G = _table(int(order))
    x = np.abs(np.asarray(xi, dtype=float))
    return np.interp(x, grid, G, right=0.0)


def pass_detection(xi, rho, pd) -> np.ndarray:
    """The evaluator's probability of detecting a target on one straight pass (random sample phase).

    xi : offset in footprint radii; rho : footprint radius over the distance
    flown per sample; pd : per-look detection probability. Arrays broadcast.
    """
    xi = np.abs(np.asarray(xi, dtype=float))
    rho = np.asarray(rho, dtype=float)
    q = 1.0 - np.asarray(pd, dtype=float)
    c = 2.0 * rho * np.sqrt(np.clip(1.0 - xi ** 2, 0.0, None))
    n = np.floor(c)
    f = c - n
    return 1.0 - ((1.0 - f) * q ** n + f * q ** (n + 1))


def half_chord(pd) -> np.ndarray:
    """Chord ``c50`` (in samples) at which the evaluator's pass detection is 1/2, for per-look ``pd``.

    With ``q = 1 - pd``: ``n0 = floor(ln 2 / -ln q)`` whole looks keep
    ``q^n0 >= 1/2``; the fraction ``f`` of the next look solves
    ``(1 - f) q^n0 + f q^(n0+1) = 1/2``. ``pd = 1`` gives 0.5; ``pd = 0``
    gives inf (never detected).
    """
    p = np.asarray(pd, dtype=float)
    q = 1.0 - p
    with np.errstate(divide="ignore", invalid="ignore"):
        n0 = np.where(q > 0, np.floor(LN2 / -np.log(np.where(q > 0, q, 0.5)) + 1e-12), 0.0)
        n0 = np.where(q >= 1.0, np.inf, n0)
        qn = np.where(np.isfinite(n0), q ** np.where(np.isfinite(n0), n0, 0.0), 0.0)
        # exact integer solutions: q^n0 == 1/2
        f = np.where(np.isfinite(n0), (qn - 0.5) / np.maximum(qn - qn * q, 1e-300), 0.0)
    return np.where(p <= 0, np.inf, n0 + f)


def calibrated_hazard(pd, rho, order: int) -> np.ndarray:
    """Per-look hazard of the smooth footprint of ``order`` whose pass 50 % point matches the evaluator's.

    pd : per-look detection probability (0..1); rho : footprint radius over
    the distance flown per sample (> 0). Returns the hazard ``lambda`` (same
    broadcast shape), 0 where ``pd`` or ``rho`` is 0. See the module text.
    """
    pd = np.asarray(pd, dtype=float)
    rho = np.asarray(rho, dtype=float)
    pd, rho = np.broadcast_arrays(pd, rho)
    out = np.zeros(pd.shape)
    ok = (pd > 0) & (rho > 0)
    if not ok.any():
        return out
    p, r = pd[ok], rho[ok]
    c50 = half_chord(p)
    c0 = 2.0 * r
    has_half = c50 < c0
    lam = np.empty(p.shape)
    xi50 = np.sqrt(np.clip(1.0 - (np.where(has_half, c50, 0.0) / c0) ** 2, 0.0, 1.0))
    lam[has_half] = LN2 / (r[has_half] * pass_integral(xi50[has_half], order))
    low = ~has_half
    if low.any():
        p0 = pass_detection(0.0, r[low], p[low])
        lam[low] = -np.log1p(-np.minimum(p0, 1 - 1e-12)) / (r[low] * pass_integral(0.0, order))
    out[ok] = lam
    return out


def observation_scale(order: int) -> float:
    """Factor on a look's observation weight so a centred pass counts the evaluator's ``P_D * 2 rho`` looks."""
    return 2.0 / float(pass_integral(0.0, order))


def surrogate_pass_detection(xi, rho, pd, order: int, *, calibrated: bool = True, p_cap: float = 0.99
                             ) -> np.ndarray:
    """The surrogate's detection probability on one straight pass: ``1 - exp(-lambda rho G_m(xi))``.

    ``calibrated=False`` gives the per-look calibration
    ``lambda = -ln(1 - min(pd, p_cap))`` (the saturating one), for comparison.
    """
    lam = calibrated_hazard(pd, rho, order) if calibrated else -np.log1p(-np.minimum(np.asarray(pd, float), p_cap))
    return 1.0 - np.exp(-lam * np.asarray(rho, float) * pass_integral(xi, order))


def half_point(curve_xi: np.ndarray, curve_p: np.ndarray) -> float:
    """First offset at which a decreasing pass-detection curve falls below 1/2 (linear interpolation); nan if never above."""
    xi = np.asarray(curve_xi, float)
    p = np.asarray(curve_p, float)
    if p.size == 0 or p[0] < 0.5:
        return float("nan")
    below = np.flatnonzero(p < 0.5)
    i = (below[0] - 1) if below.size else p.size - 1
    if i + 1 >= xi.size:
        return float(xi[-1])
    p0, p1 = p[i], p[i + 1]
    return float(xi[i] + (p0 - 0.5) / (p0 - p1) * (xi[i + 1] - xi[i])) if p0 != p1 else float(xi[i])


__all__ = ["pass_integral", "pass_detection", "half_chord", "calibrated_hazard", "observation_scale",
           "surrogate_pass_detection", "half_point"]
