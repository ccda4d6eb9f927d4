r"""Target tracking: the nearly-constant-velocity Kalman filter and its information.

The tracker of the seed (system 3.3) estimates the state ``(x, vx, y, vy)``
(metres, m/s) of a ground target with

.. math::

    x_k = F x_{k-1} + G w_{k-1}, \qquad z_k = H x_k + v_k,

    F = \begin{bmatrix} 1 & T & 0 & 0 \\ 0 & 1 & 0 & 0 \\
                        0 & 0 & 1 & T \\ 0 & 0 & 0 & 1 \end{bmatrix},\quad
    G = \begin{bmatrix} T^2/2 & 0 \\ T & 0 \\ 0 & T^2/2 \\ 0 & T \end{bmatrix},\quad
    H = \begin{bmatrix} 1 & 0 & 0 & 0 \\ 0 & 0 & 1 & 0 \end{bmatrix},

with :math:`\operatorname{cov} w = q I_2` (``accel_var`` = q, m²/s⁴) and
:math:`\operatorname{cov} v = r I_2` (``meas_var`` = r, m²), sample period
``dt`` = T (s).  The covariance recursion never uses the measured values, so
the information :math:`I_k = P_k^{-1}` is a deterministic function of *when*
a target is seen and of the measurement variance of each look.  Its trace
:math:`\operatorname{tr}(I_k)` (units 1/m² + s²/m²) is the term summed by the
objective G (eq. 3.1).

Fusion.  Several looks at one step (several UAVs, or several snapshots) are
fused in information form, :math:`I \leftarrow I + H^\top H \sum_i 1/r_i`,
which equals sequential Kalman updates with variances :math:`r_i` and also
one update with :math:`r = 1/\sum_i 1/r_i`.  This module therefore carries
per step an *information weight* :math:`w = \sum_{\text{looks}} 1/r` (1/m²).

Per-axis split.  With isotropic Q and R the 4-state filter is two identical,
independent 2-state (position, velocity) filters when the covariance is
block diagonal with equal ``(x, vx)`` and ``(y, vy)`` blocks.  Each axis is
three numbers :math:`P = [[a, b], [b, c]]`:

* predict (:math:`P \leftarrow F_1 P F_1^\top + q g g^\top`,
  :math:`g = (T^2/2, T)`):
  :math:`a' = a + 2Tb + T^2 c + qT^4/4`, :math:`b' = b + Tc + qT^3/2`,
  :math:`c' = c + qT^2`;
* update with information weight w (scalar measurement of position):
  :math:`a' = a/(1 + wa)`, :math:`b' = b/(1 + wa)`,
  :math:`c' = c - w b^2/(1 + wa)` (no change when w = 0);
* information trace of one axis :math:`(a + c)/(ac - b^2)`; the 4-state trace
  is twice that.

One filter, two forms:

* :class:`CVFilter` — the 4-state filter with its state estimate, for
  tracks fed by real measurements (the mission's
  :class:`~trajopt_sat.mission.truth.Tracks`): predict, update one
  measurement, the first-measurement covariance, the information traces;
* the per-axis covariance recursion above (:func:`_axis_predict`,
  :func:`_axis_update`), which needs no measured values and serves the
  dense and the evaluator's entry points below.

Entry points of the covariance-only form:

* :func:`information_traces` — the per-step traces for a dense look pattern
  ``(K,)`` or ``(K, N)``, any symmetric positive definite initial covariance
  (a per-axis fast path is picked automatically when ``p0`` allows it, a
  batched 4×4 path otherwise);
* :func:`accumulate_information` — the evaluator's kernel: sparse
  observations of many targets, accumulated into per-target sums (G1, G2, a
  user importance) and per-step totals Φ_k, in memory O(K + Nd + n_obs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CVFilter",
    "ETA_DEFAULT",
    "InformationAccumulation",
    "accumulate_information",
    "cv_axis_covariance",
    "cv_matrices",
    "information_traces",
]

#: Importance decay per observation of the seed (Section 3.6.7): η^10 = 0.01 -- the one default of η
#: (the objective, the mission tracks and files, the NLP surrogate).
ETA_DEFAULT: float = 0.01 ** (1.0 / 10.0)

ImportanceFn = Callable[[NDArray[np.int64], float], ArrayLike]


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------


def _positive_finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _nonnegative_finite(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")
    return v


def _check_p0(p0: ArrayLike) -> NDArray[np.float64]:
    try:
        p = np.array(p0, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"p0 must be a 4x4 symmetric positive definite matrix, got {p0!r}") from None
    if p.shape != (4, 4):
        raise ValueError(f"p0 must be a 4x4 symmetric positive definite matrix, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"p0 must be finite, got {p.tolist()}")
    scale = float(np.max(np.abs(p))) or 1.0
    if not np.allclose(p, p.T, rtol=0.0, atol=1e-12 * scale):
        raise ValueError(f"p0 must be symmetric, got {p.tolist()}")
    p = 0.5 * (p + p.T)
    try:
        np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        raise ValueError(f"p0 must be positive definite, got {p.tolist()}") from None
    return p


def _check_looks(looks: ArrayLike) -> NDArray[np.int64]:
    arr = np.asarray(looks)
    if arr.ndim not in (1, 2):
        raise ValueError(f"looks must have shape (K,) or (K, N), got shape {arr.shape}")
    if arr.dtype == np.bool_:
        return arr.astype(np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"looks must be boolean or non-negative integer counts, got dtype {arr.dtype}")
    if arr.size and int(arr.min()) < 0:
        raise ValueError(f"looks must be non-negative counts, got minimum {int(arr.min())}")
    return arr.astype(np.int64)


# ---------------------------------------------------------------------------
# model matrices
# ---------------------------------------------------------------------------


def cv_matrices(dt: float, accel_var: float, meas_var: float) -> dict[str, NDArray[np.float64]]:
    """The matrices of system 3.3 for state ``(x, vx, y, vy)``.

    Parameters
    ----------
    dt : sample period T, s (> 0).
    accel_var : process-noise (acceleration) variance q, m²/s⁴ (≥ 0); Q = q I₂.
    meas_var : position measurement variance r per axis, m² (> 0); R = r I₂.

    Returns
    -------
    dict with ``F`` (4, 4), ``G`` (4, 2), ``H`` (2, 4), ``Q`` = G (q I₂) Gᵀ
    (4, 4) — the process noise in state space — and ``R`` (2, 2).
    """
    T = _positive_finite("dt", dt)
    q = _nonnegative_finite("accel_var", accel_var)
    r = _positive_finite("meas_var", meas_var)
    F = np.array([[1.0, T, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, T], [0.0, 0.0, 0.0, 1.0]])
    G = np.array([[T * T / 2.0, 0.0], [T, 0.0], [0.0, T * T / 2.0], [0.0, T]])
    H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return {"F": F, "G": G, "H": H, "Q": G @ (q * np.eye(2)) @ G.T, "R": r * np.eye(2)}


def _axis_noise(T: float, q: float) -> tuple[float, float, float]:
    """Per-axis process-noise entries (qT⁴/4, qT³/2, qT²)."""
    return q * T**4 / 4.0, q * T**3 / 2.0, q * T * T


def _axis_predict(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], T: float,
                  noise: tuple[float, float, float], u1: NDArray[np.float64], u2: NDArray[np.float64]) -> None:
    """Per-axis predict in place: b' = b + Tc + qb; a' = a + T(b + b') - qa; c' = c + qc.

    (``a' = a + 2Tb + T²c + qT⁴/4`` written with b'.) ``u1``, ``u2`` are
    scratch arrays of the same length.
    """
    qa, qb, qc = noise
    np.multiply(c, T, out=u1)
    u1 += b
    u1 += qb
    np.add(b, u1, out=u2)
    u2 *= T
    a += u2
    a -= qa
    b[...] = u1
    c += qc


def _axis_update(a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], w: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Per-axis update with information weight w: a/(1 + wa), b/(1 + wa), c - w b²/(1 + wa) (new arrays)."""
    s = 1.0 / (1.0 + w * a)
    return a * s, b * s, c - w * b * b * s


@njit(cache=True, nogil=True)
def _accumulate_compiled(K, n_tr, bounds, r_u, w_u, c_u, n_before, n_upto, T, qa, qb, qc, v0, lam, decay):
    """The per-step recursion of :func:`accumulate_information` (``importance`` None), compiled.

    Per target the same IEEE operations in the same order as the NumPy
    recursion (:func:`_axis_predict`, :func:`_axis_update`, the trace), so
    g1 and g2 are the same to the bit; ``decay[c]`` is ``exp(log(eta) * c)``
    from NumPy. The per-step sums (phi) are summed in tracked order, not
    pairwise as NumPy sums: equal to rounding.
    """
    a = np.empty(n_tr)
    b = np.empty(n_tr)
    c = np.empty(n_tr)
    epow = np.ones(n_tr)
    g1 = np.zeros(n_tr)
    g2 = np.zeros(n_tr)
    phi = np.zeros(K)
    phi_decay = np.zeros(K)
    min_det = np.inf
    for k in range(K):
        n = n_upto[k]
        if n == 0:
            continue
        m = n_before[k]
        for j in range(m):  # predict the tracked prefix
            u1 = c[j] * T
            u1 = u1 + b[j]
            u1 = u1 + qb
            u2 = (b[j] + u1) * T
            a[j] = (a[j] + u2) - qa
            b[j] = u1
            c[j] = c[j] + qc
        s0, e0 = bounds[k], bounds[k + 1]
        for i in range(s0, e0):  # this step's observations
            j = r_u[i]
            w = w_u[i]
            if j >= m:  # first observed now: per axis diag(1/w, v0)
                a[j] = 1.0 / w
                b[j] = 0.0
                c[j] = v0
            else:
                sc = 1.0 / (1.0 + w * a[j])
                aj, bj, cj = a[j], b[j], c[j]
                a[j] = aj * sc
                b[j] = bj * sc
                c[j] = cj - w * bj * bj * sc
        lk = lam[k]
        ph = 0.0
        pd = 0.0
        for j in range(n):
            det = a[j] * c[j] - b[j] * b[j]
            if det < min_det:
                min_det = det
            tr = (a[j] + c[j]) / det
            tr = tr * 2.0
            ph += tr
            if lk != 0.0:
                g1[j] += lk * tr if lk != 1.0 else tr
                u2 = tr * epow[j]
                pd += lk * u2
                if lk != 1.0:
                    u2 = u2 * lk
                g2[j] += u2
        phi[k] = ph
        phi_decay[k] = pd
        for i in range(s0, e0):  # looks at this step count from the next step on
            epow[r_u[i]] *= decay[c_u[i]]
    return g1, g2, phi, phi_decay, min_det


class CVFilter:
    """The CV Kalman filter of system 3.3 on 4-state estimates ``(x, vx, y, vy)``, batched over tracks.

    dt : sample period T, s; accel_var : q, m²/s⁴ (the matrices of
    :func:`cv_matrices`). Shapes: states (n, 4), covariances (n, 4, 4).

    F, Q and H act on each axis separately and a track starts with a
    covariance that does too, so every covariance stays block diagonal:
    the filter runs the evaluator's own per-axis recursion
    (:func:`_axis_predict`, :func:`_axis_update`; one implementation for
    the evaluator's information and the mission's tracks) on the blocks
    ``[[a, b], [b, c]]`` of each axis, and the state with the matching gain
    ``(a, b) / (a + var)``.
    """

    def __init__(self, dt: float, accel_var: float) -> None:
        m = cv_matrices(dt, accel_var, 1.0)
        self.F, self.Q, self.H = m["F"], m["Q"], m["H"]
        self.T = _positive_finite("dt", dt)
        self.noise = _axis_noise(self.T, _nonnegative_finite("accel_var", accel_var))

    @staticmethod
    def _blocks(P: NDArray[np.float64]) -> list[tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]:
        return [(P[..., i, i].copy(), P[..., i, i + 1].copy(), P[..., i + 1, i + 1].copy()) for i in (0, 2)]

    @staticmethod
    def _assemble(blocks, shape) -> NDArray[np.float64]:
        P = np.zeros(shape)
        for i, (a, b, c) in zip((0, 2), blocks):
            P[..., i, i], P[..., i, i + 1], P[..., i + 1, i], P[..., i + 1, i + 1] = a, b, b, c
        return P

    def predict(self, x: NDArray[np.float64], P: NDArray[np.float64]
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Every track one sample ahead: ``F x`` and ``F P Fᵀ + Q`` (per axis)."""
        x = np.array(x, dtype=float)
        x[..., 0] += self.T * x[..., 1]
        x[..., 2] += self.T * x[..., 3]
        blocks = self._blocks(np.asarray(P, dtype=float))
        for a, b, c in blocks:
            _axis_predict(a, b, c, self.T, self.noise, np.empty_like(a), np.empty_like(a))
        return x, self._assemble(blocks, np.shape(P))

    def update(self, x: NDArray[np.float64], P: NDArray[np.float64], z: NDArray[np.float64], var: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One track (4,), (4, 4) updated with a position measurement ``z`` (2,) m of variance ``var`` m² per axis."""
        x = np.array(x, dtype=float)
        w = np.asarray(1.0 / float(var))
        out = []
        for j, (a, b, c) in enumerate(self._blocks(np.asarray(P, dtype=float))):
            r = float(z[j]) - x[2 * j]
            x[2 * j] += float(a) / (float(a) + var) * r
            x[2 * j + 1] += float(b) / (float(a) + var) * r
            out.append(_axis_update(a, b, c, w))
        return x, self._assemble(out, np.shape(P))

    @staticmethod
    def start(z: NDArray[np.float64], var: float, vel_var: float
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A track at its first measurement: state ``(z_x, 0, z_y, 0)``, covariance ``diag(var, vel_var, var, vel_var)``."""
        return np.array([z[0], 0.0, z[1], 0.0]), np.diag([var, vel_var, var, vel_var])

    @staticmethod
    def information_trace(P: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n,) ``tr(P⁻¹)`` of each (block-diagonal) covariance (n, 4, 4): ``Σ (a + c)/(ac - b²)`` over the axes."""
        P = np.asarray(P, dtype=float)
        tr = np.zeros(P.shape[:-2])
        for i in (0, 2):
            a, b, c = P[..., i, i], P[..., i, i + 1], P[..., i + 1, i + 1]
            tr = tr + (a + c) / (a * c - b * b)
        return tr


def _split_axis_block(p0: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The common 2×2 axis block of ``p0`` if p0 = blockdiag(A, A), else None."""
    blk = p0[0:2, 0:2]
    if np.array_equal(p0[2:4, 2:4], blk) and not np.any(p0[0:2, 2:4]) and not np.any(p0[2:4, 0:2]):
        return blk.copy()
    return None


# ---------------------------------------------------------------------------
# dense look patterns
# ---------------------------------------------------------------------------


def _weights(counts: NDArray[np.int64], meas_var: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Per-step information weights beyond the first look, and the first-look index.

    Returns ``w`` shaped like ``counts`` with ``w[k] = counts[k]/r[k]`` after
    the first look, ``(counts[k] - 1)/r[k]`` at the first-look step and 0
    before, and ``first`` (N,) — the first-look step per column (K if never).
    """
    try:
        r_arr = np.asarray(meas_var, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"meas_var must be numeric, got {meas_var!r}") from None
    try:
        r = np.broadcast_to(r_arr, counts.shape)
    except ValueError:
        raise ValueError(
            f"meas_var must be a scalar or broadcastable to looks' shape {counts.shape}, "
            f"got shape {r_arr.shape}"
        ) from None
    if r.size and not (np.all(np.isfinite(r)) and np.all(r > 0.0)):
        bad = r[~(np.isfinite(r) & (r > 0.0))].ravel()[0]
        raise ValueError(f"meas_var must be positive and finite, got {bad!r}")
    K = counts.shape[0]
    seen = counts > 0
    if K == 0:
        first = np.zeros(counts.shape[1:], dtype=np.int64)
    else:
        first = np.where(seen.any(axis=0), seen.argmax(axis=0), K).astype(np.int64)
    eff = counts.astype(float)
    if eff.ndim == 1:
        if first < K:
            eff[first] -= 1.0
    else:
        cols = np.nonzero(first < K)[0]
        eff[first[cols], cols] -= 1.0
    return eff / r, first


def cv_axis_covariance(
    w: ArrayLike,
    first: ArrayLike,
    *,
    dt: float,
    accel_var: float,
    p0_axis: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""Per-axis covariance ``[[a, b], [b, c]]`` of the 2-state CV filter, batched over columns.

    Parameters
    ----------
    w : (K, N) information weight per step, 1/m²: Σ 1/r over the looks of the
        step that are *not* already contained in ``p0_axis`` (so at the
        first-look step it holds the extra looks only).
    first : (N,) int, first-look step per column (K or more: never seen).
    dt : sample period T, s.
    accel_var : acceleration variance q, m²/s⁴.
    p0_axis : (2, 2) symmetric positive definite covariance of (position,
        velocity) right after the first look (m², m²/s, m²/s²).

    Returns
    -------
    a, b, c : (K, N) arrays — position variance (m²), position–velocity
    covariance (m²/s), velocity variance (m²/s²) after step k's update;
    NaN before the first look.

    Notes
    -----
    At step ``k == first`` the state is set to ``p0_axis`` and then updated
    with ``w[k]``; at later steps it is predicted (F, q g gᵀ) and updated. The
    loop runs over K; each step is vectorised over the N columns.
    """
    T = _positive_finite("dt", dt)
    q = _nonnegative_finite("accel_var", accel_var)
    W = np.asarray(w, dtype=float)
    if W.ndim != 2:
        raise ValueError(f"w must have shape (K, N), got shape {W.shape}")
    fk = np.asarray(first, dtype=np.int64)
    if fk.shape != (W.shape[1],):
        raise ValueError(f"first must have shape ({W.shape[1]},), got shape {fk.shape}")
    p = np.asarray(p0_axis, dtype=float)
    if p.shape != (2, 2) or not np.all(np.isfinite(p)) or p[0, 1] != p[1, 0] or p[0, 0] <= 0 or (
        p[0, 0] * p[1, 1] - p[0, 1] ** 2 <= 0
    ):
        raise ValueError(f"p0_axis must be a symmetric positive definite 2x2 matrix, got {p.tolist()}")
    noise = _axis_noise(T, q)
    K, N = W.shape
    A = np.full((K, N), np.nan)
    B = np.full((K, N), np.nan)
    C = np.full((K, N), np.nan)
    a = np.full(N, p[0, 0])
    b = np.full(N, p[0, 1])
    c = np.full(N, p[1, 1])
    u1 = np.empty(N)
    u2 = np.empty(N)
    for k in range(K):
        # predict (columns not yet seen sit at p0 and are reset below)
        _axis_predict(a, b, c, T, noise, u1, u2)
        reset = fk >= k
        a[reset] = p[0, 0]
        b[reset] = p[0, 1]
        c[reset] = p[1, 1]
        a, b, c = _axis_update(a, b, c, W[k])
        started = fk <= k
        A[k, started] = a[started]
        B[k, started] = b[started]
        C[k, started] = c[started]
    return A, B, C


def _traces_axis(
    w: NDArray[np.float64], first: NDArray[np.int64], T: float, q: float, blk: NDArray[np.float64]
) -> NDArray[np.float64]:
    a, b, c = cv_axis_covariance(w, first, dt=T, accel_var=q, p0_axis=blk)
    det = a * c - b * b
    seen = ~np.isnan(a)
    if np.any(det[seen] <= 0.0) or not np.all(np.isfinite(det[seen])):
        raise FloatingPointError("per-axis covariance lost positive definiteness (det <= 0)")
    out = np.zeros_like(a)
    out[seen] = 2.0 * (a[seen] + c[seen]) / det[seen]
    return out


def _traces_general(
    w: NDArray[np.float64], first: NDArray[np.int64], T: float, q: float, p0: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Batched 4×4 covariance filter over the N columns (np.linalg on stacks)."""
    m = cv_matrices(T, q, 1.0)
    F, Q, H = m["F"], m["Q"], m["H"]
    K, N = w.shape
    P = np.broadcast_to(p0, (N, 4, 4)).copy()
    out = np.zeros((K, N))
    eye2 = np.eye(2)
    for k in range(K):
        P = F @ P @ F.T + Q
        reset = first >= k
        P[reset] = p0
        wk = w[k][:, None, None]
        # Kalman update with R = I/w written so that w = 0 is "no update":
        # S = I + w H P Hᵀ, K = w P Hᵀ S⁻¹, P ← P − K H P.
        PHt = P @ H.T
        S = eye2 + wk * (H @ PHt)
        gain = wk * np.linalg.solve(S, np.swapaxes(PHt, 1, 2))  # (N, 2, 4) = S⁻¹ (P Hᵀ)ᵀ, times w
        P = P - PHt @ gain
        P = 0.5 * (P + np.swapaxes(P, 1, 2))
        started = first <= k
        if np.any(started):
            info = np.linalg.inv(P[started])
            out[k, started] = np.trace(info, axis1=1, axis2=2)
    return out


def information_traces(
    looks: ArrayLike,
    *,
    dt: float,
    accel_var: float,
    meas_var: ArrayLike,
    p0: ArrayLike,
) -> NDArray[np.float64]:
    r"""Trace of the information matrix :math:`\operatorname{tr}(P_k^{-1})` per step.

    Parameters
    ----------
    looks : (K,) or (K, N) bool, or non-negative int counts — whether (how
        many times) each of N targets is looked at in each of K steps.
    dt : sample period T, s (finite, > 0).
    accel_var : acceleration variance q of the CV model, m²/s⁴ (≥ 0).
    meas_var : position measurement variance r per axis and look, m² (> 0);
        scalar or an array broadcastable to ``looks``' shape (all looks at a
        step of a target share that step's r).
    p0 : (4, 4) symmetric positive definite covariance of ``(x, vx, y, vy)``
        right after the first look, (m, m/s)².

    Returns
    -------
    (K,) or (K, N) float array shaped like ``looks``: 0 before a target's
    first look; :math:`\operatorname{tr}(p_0^{-1})` at the first-look step if
    that step has one look; afterwards the trace after predicting (F, Q of
    system 3.3) and updating once per look (H, R = r I₂).  Units
    1/m² + s²/m².

    Notes
    -----
    *Several looks at the first-look step.* ``p0`` already contains the first
    look; each extra look at that same step is a further update, i.e. the
    information there is :math:`p_0^{-1} + (n-1) H^\top H / r`.

    The per-axis fast path (three numbers per target and axis) is used when
    ``p0`` is block diagonal with identical ``(x, vx)`` and ``(y, vy)``
    blocks; otherwise a batched 4×4 filter is used.  Both give the same result
    as a sequential Kalman filter to rounding.
    """
    counts = _check_looks(looks)
    T = _positive_finite("dt", dt)
    q = _nonnegative_finite("accel_var", accel_var)
    P0 = _check_p0(p0)
    one_d = counts.ndim == 1
    w, first = _weights(counts, meas_var)
    if one_d:
        w, first = w[:, None], np.atleast_1d(first)
    blk = _split_axis_block(P0)
    out = _traces_axis(w, first, T, q, blk) if blk is not None else _traces_general(w, first, T, q, P0)
    return out[:, 0] if one_d else out


# ---------------------------------------------------------------------------
# the evaluator's kernel: sparse observations of many targets
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class InformationAccumulation:
    r"""Sums of information traces over steps, per target and per step.

    With :math:`t_{j,k} = \operatorname{tr}(I_{j,k})` (4-state trace, 0
    before target j's first observation), :math:`\lambda_k` the time factor,
    :math:`d_{j,k}` the number of looks at j strictly before step k and η the
    importance decay:

    Attributes
    ----------
    g1 : (Nd,) :math:`\sum_k \lambda_k t_{j,k}` — G with α = 1.
    g2 : (Nd,) :math:`\sum_k \lambda_k \eta^{d_{j,k}} t_{j,k}` — G with the
        seed's decaying importance α = η^d.
    g_user : (Nd,) :math:`\sum_k \lambda_k \alpha_{j,k} t_{j,k}` with α from
        the user's importance function, or None if none was given.
    phi : (K,) :math:`\Phi_k = \sum_j t_{j,k}` (unweighted).
    phi_weighted : (K,) :math:`\lambda_k \Phi_k` (sums to ``g1.sum()``).
    phi_decay : (K,) :math:`\sum_j \lambda_k \eta^{d_{j,k}} t_{j,k}` (sums to
        ``g2.sum()``).
    phi_user : (K,) :math:`\sum_j \lambda_k \alpha_{j,k} t_{j,k}` or None.
    first_step : (Nd,) int, step of each target's first observation (K if
        never observed).
    n_looks : (Nd,) int, total looks per target (Σ of ``obs_count``).
    """

    g1: NDArray[np.float64]
    g2: NDArray[np.float64]
    g_user: NDArray[np.float64] | None
    phi: NDArray[np.float64]
    phi_weighted: NDArray[np.float64]
    phi_decay: NDArray[np.float64]
    phi_user: NDArray[np.float64] | None
    first_step: NDArray[np.int64]
    n_looks: NDArray[np.int64]


def _check_obs(
    K: int,
    obs_k: ArrayLike,
    obs_j: ArrayLike,
    obs_w: ArrayLike,
    obs_count: ArrayLike,
    n_targets: int,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    ks = np.asarray(obs_k)
    js = np.asarray(obs_j)
    ws = np.asarray(obs_w, dtype=float)
    cs = np.asarray(obs_count)
    for name, arr in (("obs_k", ks), ("obs_j", js), ("obs_w", ws), ("obs_count", cs)):
        if arr.ndim != 1:
            raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    n = ks.shape[0]
    for name, arr in (("obs_j", js), ("obs_w", ws), ("obs_count", cs)):
        if arr.shape[0] != n:
            raise ValueError(f"{name} must have the length of obs_k ({n}), got {arr.shape[0]}")
    for name, arr in (("obs_k", ks), ("obs_j", js), ("obs_count", cs)):
        if n and not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{name} must be integers, got dtype {arr.dtype}")
    if n:
        if ks.min() < 0 or ks.max() >= K:
            raise ValueError(f"obs_k must lie in [0, K={K}), got range [{ks.min()}, {ks.max()}]")
        if js.min() < 0 or js.max() >= n_targets:
            raise ValueError(
                f"obs_j must lie in [0, n_targets={n_targets}), got range [{js.min()}, {js.max()}]"
            )
        if not (np.all(np.isfinite(ws)) and np.all(ws > 0.0)):
            bad = ws[~(np.isfinite(ws) & (ws > 0.0))][0]
            raise ValueError(f"obs_w must be positive finite inverse variances (1/m^2), got {bad!r}")
        if cs.min() < 1:
            raise ValueError(f"obs_count must be >= 1 looks per observation, got {cs.min()}")
    return ks.astype(np.int64), js.astype(np.int64), ws, cs.astype(np.int64)


def accumulate_information(
    K: int,
    obs_k: ArrayLike,
    obs_j: ArrayLike,
    obs_w: ArrayLike,
    obs_count: ArrayLike,
    n_targets: int,
    *,
    dt: float,
    accel_var: float,
    p0_vel_var: float,
    time_factor: ArrayLike | None = None,
    importance: ImportanceFn | None = None,
    eta: float = ETA_DEFAULT,
    t0: float = 0.0,
    compiled: bool = False,
) -> InformationAccumulation:
    r"""Accumulate CV-filter information traces of sparsely observed targets.

    Parameters
    ----------
    K : number of steps (step k is at time ``t0 + k*dt``).
    obs_k, obs_j, obs_w, obs_count : 1-D arrays of equal length, one entry
        per (step, target) observation: step index in [0, K), target index in
        [0, n_targets), summed inverse measurement variance of the looks at
        that step :math:`w = \sum 1/\sigma^2` (1/m², > 0), and the number of
        looks at that step (≥ 1).  Order is free; repeated (k, j) pairs are
        merged (weights and counts added).
    n_targets : Nd, number of target indices.  To score many candidate plans
        in one call, give each plan's targets their own index range (offset
        j by plan) and split the per-target outputs afterwards.
    dt : sample period T, s.
    accel_var : acceleration variance q, m²/s⁴ (Q = q I₂, per axis q g gᵀ).
    p0_vel_var : velocity variance per axis right after a target's first
        observation step, (m/s)² (> 0).  The covariance there is, per axis,
        ``diag(1/w_first, p0_vel_var)`` — position variance the fused
        measurement variance of that step, no position–velocity correlation.
    time_factor : (K,) λ_k (finite), or None for λ = 1.
    importance : optional ``alpha(obs_before, t) -> (Nd,)``, called once per
        step with ``obs_before`` (Nd,) int — looks at each target strictly
        before the step (read-only) — and the step time t (s).
    eta : decay per look of the seed's importance α = η^d (default
        0.01**(1/10)), in (0, 1].
    t0 : time of step 0, s.
    compiled : run the recursion compiled (numba) instead of as NumPy
        passes per step: g1 and g2 are the same to the bit, the per-step
        sums (phi, phi_decay) are summed in another order (equal to
        rounding). Ignored with an ``importance`` function.

    Returns
    -------
    :class:`InformationAccumulation`.

    Notes
    -----
    Per step each observed target is predicted and then updated with its
    step weight; see the module notes for the per-axis recursion.  The trace
    :math:`t_{j,k} = 2 (a + c)/(ac - b^2)`.  Targets are relabelled by first
    observation step so the tracked set is a prefix of the state arrays;
    the loop runs over k with the step's observations found by
    ``np.searchsorted`` on the step-sorted observations.  Memory is
    O(K + Nd + n_obs); time O(K · Nd_tracked + n_obs log n_obs).
    """
    if isinstance(K, bool) or not isinstance(K, (int, np.integer)) or K < 0:
        raise ValueError(f"K must be a non-negative integer, got {K!r}")
    if isinstance(n_targets, bool) or not isinstance(n_targets, (int, np.integer)) or n_targets < 0:
        raise ValueError(f"n_targets must be a non-negative integer, got {n_targets!r}")
    K = int(K)
    Nd = int(n_targets)
    T = _positive_finite("dt", dt)
    q = _nonnegative_finite("accel_var", accel_var)
    v0 = _positive_finite("p0_vel_var", p0_vel_var)
    try:
        eta_f = float(eta)
    except (TypeError, ValueError):
        raise ValueError(f"eta must be in (0, 1], got {eta!r}") from None
    if not (0.0 < eta_f <= 1.0):
        raise ValueError(f"eta must be in (0, 1], got {eta!r}")
    try:
        t0_f = float(t0)
    except (TypeError, ValueError):
        raise ValueError(f"t0 must be a finite number, got {t0!r}") from None
    if not math.isfinite(t0_f):
        raise ValueError(f"t0 must be a finite number, got {t0!r}")
    if time_factor is None:
        lam = np.ones(K)
    else:
        lam = np.asarray(time_factor, dtype=float)
        if lam.shape != (K,):
            raise ValueError(f"time_factor must have shape ({K},), got shape {lam.shape}")
        if not np.all(np.isfinite(lam)):
            raise ValueError("time_factor must be finite")
    if importance is not None and not callable(importance):
        raise ValueError(f"importance must be callable alpha(obs_before, t), got {importance!r}")
    ks, js, ws, cs = _check_obs(K, obs_k, obs_j, obs_w, obs_count, n_targets)

    # merge duplicates and sort by (k, j)
    key = ks * max(Nd, 1) + js
    ukey, inv = np.unique(key, return_inverse=True)
    inv = inv.ravel()
    w_u = np.bincount(inv, weights=ws, minlength=ukey.size)
    c_u = np.bincount(inv, weights=cs, minlength=ukey.size).astype(np.int64)
    k_u = ukey // max(Nd, 1)
    j_u = ukey - k_u * max(Nd, 1)

    first_step = np.full(Nd, K, dtype=np.int64)
    n_looks = np.bincount(j_u, weights=c_u, minlength=Nd).astype(np.int64) if Nd else np.zeros(0, np.int64)
    uj, first_idx = np.unique(j_u, return_index=True)
    first_step[uj] = k_u[first_idx]

    # relabel: targets ordered by first observation step -> tracked set is a prefix
    order = np.argsort(first_step, kind="stable")  # new label -> original j
    rank = np.empty(Nd, dtype=np.int64)
    rank[order] = np.arange(Nd)
    first_sorted = first_step[order]
    r_u = rank[j_u]
    bounds = np.searchsorted(k_u, np.arange(K + 1))
    steps = np.arange(K)
    n_before = np.searchsorted(first_sorted, steps, side="left")  # first < k
    n_upto = np.searchsorted(first_sorted, steps, side="right")  # first <= k

    n_tr = int(n_upto[-1]) if K else 0
    if compiled and importance is None:
        noise_c = _axis_noise(T, q)
        decay = np.exp(math.log(eta_f) * np.arange(int(c_u.max()) + 1 if c_u.size else 1))
        g1c, g2c, phic, phidc, min_det_c = _accumulate_compiled(
            K, n_tr, bounds.astype(np.int64), r_u.astype(np.int64), w_u.astype(np.float64), c_u.astype(np.int64),
            n_before.astype(np.int64), n_upto.astype(np.int64), T, noise_c[0], noise_c[1], noise_c[2], v0,
            np.ascontiguousarray(lam, dtype=np.float64), decay)
        if not (min_det_c > 0.0 and math.isfinite(min_det_c)) and n_tr:
            raise FloatingPointError(f"per-axis covariance lost positive definiteness (min det {min_det_c})")
        full1 = np.zeros(Nd)
        full2 = np.zeros(Nd)
        full1[order[:n_tr]] = g1c
        full2[order[:n_tr]] = g2c
        return InformationAccumulation(g1=full1, g2=full2, g_user=None, phi=phic, phi_weighted=lam * phic,
                                       phi_decay=phidc, phi_user=None, first_step=first_step, n_looks=n_looks)
    a = np.empty(n_tr)
    b = np.empty(n_tr)
    c = np.empty(n_tr)
    t1 = np.empty(n_tr)
    t2 = np.empty(n_tr)
    tr = np.empty(n_tr)
    epow = np.ones(n_tr)  # η^{d_j}
    g1 = np.zeros(n_tr)
    g2 = np.zeros(n_tr)
    gu = np.zeros(n_tr) if importance is not None else None
    phi = np.zeros(K)
    phi_decay = np.zeros(K)
    phi_user = np.zeros(K) if importance is not None else None
    obs_before = np.zeros(Nd, dtype=np.int64)
    obs_view = obs_before.view()
    obs_view.flags.writeable = False
    noise = _axis_noise(T, q)
    log_eta = math.log(eta_f)
    min_det = math.inf

    for k in range(K):
        n = int(n_upto[k])
        if n == 0:
            continue
        m = int(n_before[k])
        s, e = int(bounds[k]), int(bounds[k + 1])
        jj = r_u[s:e]
        wk = w_u[s:e]
        if m:
            # predict the tracked prefix (in place on the views)
            _axis_predict(a[:m], b[:m], c[:m], T, noise, t1[:m], t2[:m])
        if n > m:
            # targets first observed at this step: per axis diag(1/w_first, v0)
            new = jj >= m
            a[jj[new]] = 1.0 / wk[new]
            b[jj[new]] = 0.0
            c[jj[new]] = v0
            old = ~new
            jo, wo = jj[old], wk[old]
        else:
            jo, wo = jj, wk
        if jo.size:
            a[jo], b[jo], c[jo] = _axis_update(a[jo], b[jo], c[jo], wo)
        # trace of the 4-state information: 2 (a + c) / (ac - b²)
        av, bv, cv, u1, u2, trv = a[:n], b[:n], c[:n], t1[:n], t2[:n], tr[:n]
        np.multiply(av, cv, out=u1)
        np.multiply(bv, bv, out=u2)
        u1 -= u2
        dmin = float(u1.min())
        if dmin < min_det:
            min_det = dmin
        np.add(av, cv, out=trv)
        trv /= u1
        trv *= 2.0
        lk = float(lam[k])
        phi[k] = trv.sum()
        if lk != 0.0:
            g1[:n] += lk * trv if lk != 1.0 else trv
            np.multiply(trv, epow[:n], out=u2)
            phi_decay[k] = lk * u2.sum()
            if lk != 1.0:
                u2 *= lk
            g2[:n] += u2
        if importance is not None:
            alpha = np.asarray(importance(obs_view, t0_f + k * T), dtype=float)
            if alpha.shape != (Nd,):
                raise ValueError(f"importance must return shape ({Nd},), got shape {alpha.shape}")
            np.multiply(trv, alpha[order[:n]], out=u2)
            u2 *= lk
            phi_user[k] = u2.sum()
            gu[:n] += u2
        # looks at this step count from the next step on
        cnt = c_u[s:e]
        epow[jj] *= np.exp(log_eta * cnt)
        if importance is not None:
            obs_before[order[jj]] += cnt

    if not (min_det > 0.0 and math.isfinite(min_det)) and n_tr:
        raise FloatingPointError(f"per-axis covariance lost positive definiteness (min det {min_det})")

    def _orig(x: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.zeros(Nd)
        out[order[:n_tr]] = x
        return out

    return InformationAccumulation(
        g1=_orig(g1),
        g2=_orig(g2),
        g_user=_orig(gu) if gu is not None else None,
        phi=phi,
        phi_weighted=lam * phi,
        phi_decay=phi_decay,
        phi_user=phi_user,
        first_step=first_step,
        n_looks=n_looks,
    )
