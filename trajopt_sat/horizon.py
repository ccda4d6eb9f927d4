"""The Poisson planning horizon (seed, Chapter 4).

A plan of length ``tau`` (s) is replaced either when it ends or when an
update-triggering event interrupts it. Events form a Poisson process of rate
``rate`` = λ (1/s), so the time ``t`` from the start of the current plan to the
next event is exponential with mean 1/λ. Planning repeatedly with horizon τ
and starting a fresh plan after every event, the *planning-time error* of the
sequence of plans up to the event is

* the undershoot ``t - i·τ`` of every plan ``i = 1..n`` that ended before the
  event (``n = floor(t / τ)``), plus
* the overshoot ``(n + 1)·τ - t`` of the plan the event interrupted,

    Δ_τ(t) = Σ_{i=1..n} (t − iτ) + (n + 1)τ − t.

Its expectation over exponential ``t`` is the seed's eq. 4.4. Writing
``x = λτ`` and ``m = 1 − e^{−x}`` the numerator of eq. 4.4 factorises as
``m (x + 1 − 2m) / λ`` over ``m²``, giving the compact, numerically stable

    Δ̄(τ, λ) = [(1 + λτ) / (1 − e^{−λτ}) − 2] / λ              (eq. 4.4)

with limits Δ̄ ≈ 1/(λ²τ) − 1/(2λ) as λτ → 0 (many short plans each
undershooting) and Δ̄ ≈ τ − 1/λ as λτ → ∞ (one long plan overshooting).
Its derivative with respect to τ (dimensionless, s/s) is

    dΔ̄/dτ = [1 − (2 + x) e^{−x}] / (1 − e^{−x})²
          = [1 − (3 + x) e^{−x} + (2 + x) e^{−2x}] / (1 − e^{−x})³   (eq. 4.5)

the second form being the seed's eq. 4.5 exactly (its numerator is the first
numerator times the positive factor 1 − e^{−x}); the seed's form is therefore
the true derivative, not one up to a factor. Setting the numerator to zero
gives ``(2 + x) e^{−x} = 1``, i.e. ``x = ln(2 + x)``, whose root is
ρ ≈ 1.1462; the optimal horizon is τ* = ρ/λ and, by the same identity, the
minimal expected error equals that horizon: Δ̄(τ*, λ) = ρ/λ.

Everything here is in SI units: τ in seconds, λ in 1/s, errors in seconds.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

__all__ = [
    "PlanningErrorEstimate",
    "combined_rate",
    "detection_event_rate",
    "expected_planning_error",
    "expected_planning_error_derivative",
    "optimal_horizon",
    "optimal_horizon_factor",
    "derivative_numerator",
    "planning_error",
    "simulate_planning_error",
]

Sampler = Callable[[np.random.Generator, int], ArrayLike]


# --------------------------------------------------------------------------- validation


def _positive_finite(name: str, value: ArrayLike) -> NDArray[np.float64] | float:
    """Return ``value`` as float (scalar) or float array, checking every entry is > 0 and finite.

    Raises ValueError naming ``name`` and the first offending value.
    """
    arr = np.asarray(value, dtype=float)
    bad = ~(np.isfinite(arr) & (arr > 0))
    if np.any(bad):
        first = arr[bad].flat[0] if arr.ndim else float(arr)
        where = "" if arr.ndim == 0 else f" (first bad entry at index {tuple(int(i) for i in np.argwhere(bad)[0])})"
        raise ValueError(f"{name} must be positive and finite, got {float(first)!r}{where}")
    return float(arr) if arr.ndim == 0 else arr


def _nonnegative_finite(name: str, value: ArrayLike) -> NDArray[np.float64] | float:
    arr = np.asarray(value, dtype=float)
    bad = ~(np.isfinite(arr) & (arr >= 0))
    if np.any(bad):
        first = arr[bad].flat[0] if arr.ndim else float(arr)
        raise ValueError(f"{name} must be non-negative and finite, got {float(first)!r}")
    return float(arr) if arr.ndim == 0 else arr


def _as_generator(seed: int | np.random.Generator | np.random.SeedSequence | None) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


# --------------------------------------------------------------------------- closed forms


def expected_planning_error(tau: ArrayLike, rate: ArrayLike) -> NDArray[np.float64] | float:
    """Expected total planning-time error Δ̄(τ, λ) in seconds (seed eq. 4.4).

    .. math::

        \\bar\\Delta(\\tau, \\lambda)
          = \\frac{\\tau - 1/\\lambda - (\\tau - 3/\\lambda)e^{-\\lambda\\tau}
                   - (2/\\lambda)e^{-2\\lambda\\tau}}{(1 - e^{-\\lambda\\tau})^2}
          = \\frac{1}{\\lambda}\\left[\\frac{1 + \\lambda\\tau}{1 - e^{-\\lambda\\tau}} - 2\\right]

    evaluated in the second (algebraically identical) form with
    ``-expm1(-λτ)`` for 1 − e^{−λτ}, which has no cancellation for small λτ.
    Limits: ≈ 1/(λ²τ) − 1/(2λ) for λτ → 0, ≈ τ − 1/λ for λτ → ∞.

    Parameters
    ----------
    tau : array_like
        Planning horizon τ (s), > 0 and finite.
    rate : array_like
        Event rate λ (1/s), > 0 and finite. Broadcast against ``tau``.

    Returns
    -------
    float or ndarray
        Δ̄ (s), the broadcast shape of the inputs (a float for scalar inputs).
    """
    t = _positive_finite("tau", tau)
    lam = _positive_finite("rate", rate)
    x = np.multiply(lam, t)
    m = -np.expm1(-x)
    out = ((1.0 + x) / m - 2.0) / lam
    return float(out) if np.ndim(out) == 0 else out


def derivative_numerator(x: ArrayLike) -> NDArray[np.float64] | float:
    """Numerator of the seed's eq. 4.5 in ``x = λτ`` (dimensionless; Figure 4.8).

    ``g(x) = 1 − (3 + x) e^{−x} + (2 + x) e^{−2x} = (1 − e^{−x}) (1 − (2 + x) e^{−x})``.

    It is zero at x = 0 (trivially, through the factor 1 − e^{−x}) and at x = ρ ≈ 1.1462,
    negative in between and positive beyond ρ. ``x`` may be any real array.
    """
    xa = np.asarray(x, dtype=float)
    out = -np.expm1(-xa) * (1.0 - (2.0 + xa) * np.exp(-xa))
    return float(out) if out.ndim == 0 else out


def expected_planning_error_derivative(tau: ArrayLike, rate: ArrayLike) -> NDArray[np.float64] | float:
    """dΔ̄/dτ, the derivative of :func:`expected_planning_error` w.r.t. τ (seed eq. 4.5).

    .. math::

        \\frac{d\\bar\\Delta}{d\\tau}
          = \\frac{1 - (3 + x)e^{-x} + (2 + x)e^{-2x}}{(1 - e^{-x})^3}
          = \\frac{1 - (2 + x)e^{-x}}{(1 - e^{-x})^2},\\qquad x = \\lambda\\tau .

    Dimensionless (seconds of error per second of horizon). The seed's form
    is exactly the derivative (its numerator carries an extra factor
    1 − e^{−x} that the denominator's third power cancels). Limits:
    ≈ −1/(λτ)² for λτ → 0 and → 1 for λτ → ∞; zero at τ = ρ/λ.

    Parameters
    ----------
    tau : array_like
        Planning horizon τ (s), > 0 and finite.
    rate : array_like
        Event rate λ (1/s), > 0 and finite. Broadcast against ``tau``.
    """
    t = _positive_finite("tau", tau)
    lam = _positive_finite("rate", rate)
    x = np.multiply(lam, t)
    m = -np.expm1(-x)
    out = (1.0 - (2.0 + x) * np.exp(-x)) / (m * m)
    return float(out) if np.ndim(out) == 0 else out


@functools.cache
def optimal_horizon_factor() -> float:
    """ρ, the root of the numerator of eq. 4.5 in ``x = λτ`` away from x = 0 (≈ 1.1462).

    Found with :func:`scipy.optimize.brentq` on :func:`derivative_numerator`
    over the bracket [0.5, 5] (the numerator is negative at 0.5 and positive
    at 5; its other zero, x = 0, is the trivial one of the factor
    1 − e^{−x}). Equivalently ρ solves ρ = ln(2 + ρ). Cached.
    """
    root = brentq(derivative_numerator, 0.5, 5.0, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    return float(root)


def optimal_horizon(rate: ArrayLike, rho: float | None = None) -> NDArray[np.float64] | float:
    """Planning horizon τ* = ρ/λ (s) minimising Δ̄ (seed eq. 4.6).

    Parameters
    ----------
    rate : array_like
        Event rate λ (1/s), > 0 and finite.
    rho : float, optional
        Horizon factor; defaults to :func:`optimal_horizon_factor` (≈ 1.1462).
    """
    lam = _positive_finite("rate", rate)
    r = optimal_horizon_factor() if rho is None else _positive_finite("rho", rho)
    out = np.divide(r, lam)
    return float(out) if np.ndim(out) == 0 else out


# --------------------------------------------------------------------------- Monte Carlo


@dataclass(frozen=True)
class PlanningErrorEstimate:
    """Monte Carlo estimate of the expected planning-time error.

    Attributes
    ----------
    mean : float
        Sample mean of Δ_τ(t) (s).
    stderr : float
        Standard error of the mean (s): sample standard deviation / sqrt(n).
    n : int
        Number of event times drawn.
    """

    mean: float
    stderr: float
    n: int


def planning_error(tau: float, event_time: ArrayLike) -> NDArray[np.float64]:
    """Accumulated planning-time error Δ_τ(t) (s) for event times ``t`` (s) from the current plan start.

    With ``n = floor(t/τ)`` plans ending before the event and ``u = t − nτ``
    the time into the interrupted plan,

        Δ_τ(t) = Σ_{i=1..n} (t − iτ) + ((n + 1)τ − t) = n·u + τ·n(n − 1)/2 + (τ − u),

    the second form being a sum of non-negative terms (no cancellation). At
    the boundary t = kτ the event is counted as interrupting plan k (overshoot
    τ); this is a set of probability zero for continuous event times.
    """
    if np.ndim(tau) != 0:
        raise ValueError(f"tau must be a scalar, got shape {np.shape(tau)}")
    tau_f = _positive_finite("tau", tau)
    t = np.asarray(event_time, dtype=float)
    if np.any(~np.isfinite(t) | (t < 0)):
        bad = t[~np.isfinite(t) | (t < 0)].flat[0]
        raise ValueError(f"event times must be non-negative and finite, got {float(bad)!r}")
    n = np.floor(t / tau_f)
    u = t - n * tau_f
    # guard against u slightly outside [0, tau) from rounding in t / tau
    over = u >= tau_f
    n = np.where(over, n + 1, n)
    u = np.where(over, u - tau_f, u)
    under = u < 0
    n = np.where(under, n - 1, n)
    u = np.where(under, u + tau_f, u)
    return n * u + tau_f * n * (n - 1.0) / 2.0 + (tau_f - u)


def simulate_planning_error(
    tau: float,
    rate: float | None = None,
    *,
    n: int = 100_000,
    seed: int | np.random.Generator | np.random.SeedSequence | None = None,
    sampler: Sampler | None = None,
) -> PlanningErrorEstimate:
    """Monte Carlo estimate of the expected planning-time error for horizon ``tau`` (s).

    Draws ``n`` independent times ``t`` from the start of a plan to the next
    event and averages Δ_τ(t) (see :func:`planning_error`). For exponential
    times of rate λ the expectation is exactly :func:`expected_planning_error`.

    Parameters
    ----------
    tau : float
        Planning horizon τ (s), > 0 and finite.
    rate : float, optional
        Event rate λ (1/s) of the default exponential sampler. Give exactly one
        of ``rate`` and ``sampler``.
    n : int
        Number of event times (≥ 2).
    seed : int, numpy Generator, SeedSequence or None
        Randomness; the same seed gives the same estimate.
    sampler : callable, optional
        ``sampler(rng, n) -> array of n inter-event times (s)`` for any
        (e.g. non-Poisson) event-time distribution; times must be ≥ 0 and finite.

    Returns
    -------
    PlanningErrorEstimate
        Mean, standard error (s) and ``n``.
    """
    if np.ndim(tau) != 0 or (rate is not None and np.ndim(rate) != 0):
        raise ValueError("tau and rate must be scalars; call once per (tau, rate) pair")
    tau_f = _positive_finite("tau", tau)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"n must be an integer >= 2, got {n!r}")
    if (rate is None) == (sampler is None):
        raise ValueError("give exactly one of rate (exponential event times) and sampler")
    rng = _as_generator(seed)
    if sampler is None:
        lam = _positive_finite("rate", rate)
        t = rng.exponential(1.0 / lam, size=int(n))
    else:
        t = np.asarray(sampler(rng, int(n)), dtype=float)
        if t.shape != (int(n),):
            raise ValueError(f"sampler must return an array of shape ({int(n)},), got {t.shape}")
    err = planning_error(tau_f, t)
    return PlanningErrorEstimate(mean=float(err.mean()), stderr=float(err.std(ddof=1) / math.sqrt(n)), n=int(n))


# --------------------------------------------------------------------------- event rates


def combined_rate(*rates: float) -> float:
    """Rate (1/s) of the superposition of independent Poisson event sources: Σ λ_i (property iii).

    Each rate must be ≥ 0 and finite and their sum > 0 (a horizon needs some
    event to plan against).
    """
    if not rates:
        raise ValueError("combined_rate needs at least one rate")
    total = 0.0
    for i, r in enumerate(rates):
        arr = np.asarray(r, dtype=float)
        if arr.ndim != 0:
            raise ValueError(f"rates[{i}] must be a scalar, got shape {arr.shape}")
        total += float(_nonnegative_finite(f"rates[{i}]", arr))
    if total <= 0:
        raise ValueError(f"combined rate must be positive, got {total!r}")
    return total


def detection_event_rate(
    density: ArrayLike,
    pd: ArrayLike,
    cell_area: ArrayLike,
    sweep_rate: ArrayLike,
    n_targets: float,
    *,
    mode: Literal["random", "plan"] | None = None,
    window: float | None = None,
) -> float:
    """Expected rate of detection events λ (detections per second) for a search team.

    Targets: ``n_targets`` (expected number in the region), each located in
    cell c with probability ``density[c]`` (Σ ≤ 1; the rest of the mass is
    outside the region). A target in cell c covered by the sensor footprint is
    detected with probability ``pd[c]``. While the footprint sweeps area in
    cell c at rate a_c (m²/s), a target there is covered at rate a_c / A_c
    (1/s, A_c the cell area), so each undetected target's detection hazard is
    h_c = p_c a_c / A_c and the instantaneous rate of detection events is

        λ = N · Σ_c ρ_c · p_c · a_c / A_c.

    The sweep rate per cell comes from one of two models:

    * ``mode="random"`` (``sweep_rate`` a scalar A' = Σ_UAVs 2·r_detect·speed,
      m²/s): Koopman's random search, the sweep spread uniformly over the
      region of total area A = Σ_c A_c, a_c = A'·A_c/A, so
      λ = N · A'/A · Σ_c ρ_c p_c.
    * ``mode="plan"`` (``sweep_rate`` an array a_c, m²/s, same shape as
      ``density``): the area a given plan sweeps inside each cell per second,
      for a plan-specific estimate.

    If ``window`` (s) is given, the mean rate over [0, window] is returned
    instead, accounting for targets already found (detections are then
    Bernoulli per target, not Poisson at a constant rate):

        λ̄ = N · Σ_c ρ_c (1 − exp(−h_c·window)) / window,

    which tends to the instantaneous λ as window → 0. Use the instantaneous
    rate at each replan with the updated prior (negative information lowers
    ρ_c where nothing was seen), which is how a receding-horizon mission
    keeps λ current.

    Parameters
    ----------
    density : array_like, shape (n_cells,) or any grid shape
        Prior probability mass of a target per cell (≥ 0, Σ ≤ 1).
    pd : array_like, same shape as density
        Detection probability per cell when covered, in [0, 1].
    cell_area : float or array_like broadcastable to density
        Cell area A_c (m²), > 0.
    sweep_rate : float or array_like
        Team sweep rate A' (m²/s, scalar, random mode) or swept area per
        second per cell a_c (m²/s, array, plan mode); ≥ 0.
    n_targets : float
        Expected number of targets in the region (≥ 0).
    mode : {"random", "plan"}, optional
        Inferred from ``sweep_rate`` when omitted: scalar → random, array → plan.
    window : float, optional
        Averaging window (s), > 0.

    Returns
    -------
    float
        λ (1/s).
    """
    rho = np.asarray(density, dtype=float)
    p = np.asarray(pd, dtype=float)
    if rho.ndim == 0 or rho.size == 0:
        raise ValueError(f"density must be a non-empty array, got shape {rho.shape}")
    if p.shape != rho.shape:
        raise ValueError(f"pd must have the shape of density {rho.shape}, got {p.shape}")
    _nonnegative_finite("density", rho)
    total = float(rho.sum())
    if total > 1.0 + 1e-9:
        raise ValueError(f"density must sum to at most 1, got {total!r}")
    bad = ~(np.isfinite(p) & (p >= 0) & (p <= 1))
    if np.any(bad):
        raise ValueError(f"pd must lie in [0, 1], got {float(p[bad].flat[0])!r}")
    area = np.asarray(_positive_finite("cell_area", cell_area), dtype=float)
    try:
        area_b = np.broadcast_to(area, rho.shape)
    except ValueError:
        raise ValueError(f"cell_area shape {area.shape} does not broadcast to density shape {rho.shape}") from None
    sweep = np.asarray(_nonnegative_finite("sweep_rate", sweep_rate), dtype=float)
    nt = float(_nonnegative_finite("n_targets", np.asarray(n_targets, dtype=float).reshape(())))
    if mode is None:
        mode = "random" if sweep.ndim == 0 else "plan"
    if mode == "random":
        if sweep.ndim != 0:
            raise ValueError(f"mode='random' takes a scalar sweep_rate (m^2/s), got shape {sweep.shape}")
        per_cell = float(sweep) * area_b / float(area_b.sum())
    elif mode == "plan":
        if sweep.shape != rho.shape:
            raise ValueError(f"mode='plan' takes sweep_rate per cell with the shape of density {rho.shape}, got {sweep.shape}")
        per_cell = sweep
    else:
        raise ValueError(f"mode must be 'random' or 'plan', got {mode!r}")
    hazard = p * per_cell / area_b  # 1/s per undetected target in the cell
    if window is None:
        return float(nt * np.sum(rho * hazard))
    w = _positive_finite("window", window)
    return float(nt * np.sum(rho * -np.expm1(-hazard * w)) / w)
