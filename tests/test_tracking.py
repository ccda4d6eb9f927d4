"""Tests of trajopt_sat.tracking against filterpy and direct per-target computations."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

import trajopt_sat.tracking as tracking
from trajopt_sat.tracking import (
    ETA_DEFAULT,
    CVFilter,
    accumulate_information,
    cv_axis_covariance,
    cv_matrices,
    information_traces,
)

RTOL = 1e-9


def filterpy_traces(looks: np.ndarray, dt: float, q: float, r: np.ndarray | float, p0: np.ndarray) -> np.ndarray:
    """Reference: one filterpy KalmanFilter per column, predict then one update per look."""
    counts = np.asarray(looks).astype(int)
    one_d = counts.ndim == 1
    counts = counts[:, None] if one_d else counts
    rr = np.asarray(r, dtype=float)
    if one_d and rr.ndim == 1:
        rr = rr[:, None]
    rr = np.broadcast_to(rr, counts.shape)
    m = cv_matrices(dt, q, 1.0)
    K, N = counts.shape
    out = np.zeros((K, N))
    for n in range(N):
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.F = m["F"]
        kf.Q = m["Q"]
        kf.H = m["H"]
        started = False
        for k in range(K):
            if started:
                kf.predict()
            for _ in range(counts[k, n]):
                if not started:
                    kf.P = p0.copy()  # the first look is contained in p0
                    started = True
                    continue
                kf.R = rr[k, n] * np.eye(2)
                kf.update(np.zeros(2))
            if started:
                out[k, n] = np.trace(np.linalg.inv(kf.P))
    return out[:, 0] if one_d else out


def random_block_p0(rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(0.5, 10.0)
    c = rng.uniform(0.1, 50.0)
    b = rng.uniform(-0.9, 0.9) * np.sqrt(a * c)
    blk = np.array([[a, b], [b, c]])
    p0 = np.zeros((4, 4))
    p0[:2, :2] = blk
    p0[2:, 2:] = blk
    return p0


def random_general_p0(rng: np.random.Generator) -> np.ndarray:
    m = rng.normal(size=(4, 4))
    return m @ m.T + 0.5 * np.eye(4)


def random_looks(rng: np.random.Generator, K: int, N: int, density: float) -> np.ndarray:
    looks = (rng.random((K, N)) < density) * rng.integers(1, 4, size=(K, N))
    return looks.astype(np.int64)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300), initial=0.0))


# ---------------------------------------------------------------------------
# information_traces vs filterpy
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["block", "general"])
@pytest.mark.parametrize(("K", "N", "density"), [(1, 1, 1.0), (7, 3, 0.5), (40, 6, 0.25), (120, 4, 0.1)])
def test_matches_filterpy(kind: str, K: int, N: int, density: float) -> None:
    rng = np.random.default_rng(1000 * K + N + (kind == "general"))
    for _ in range(3):
        looks = random_looks(rng, K, N, density)
        r = rng.uniform(0.2, 9.0, size=(K, N))
        dt = float(rng.uniform(0.05, 5.0))
        q = float(rng.uniform(0.0, 3.0))
        p0 = random_block_p0(rng) if kind == "block" else random_general_p0(rng)
        got = information_traces(looks, dt=dt, accel_var=q, meas_var=r, p0=p0)
        ref = filterpy_traces(looks, dt, q, r, p0)
        assert got.shape == looks.shape
        assert rel_err(got, ref) < RTOL


def test_matches_filterpy_bool_1d_and_broadcast_meas_var() -> None:
    rng = np.random.default_rng(7)
    K = 80
    looks = rng.random(K) < 0.3
    p0 = random_block_p0(rng)
    for r in (2.5, rng.uniform(0.5, 4.0, size=K)):
        got = information_traces(looks, dt=0.5, accel_var=0.4, meas_var=r, p0=p0)
        assert got.shape == (K,)
        assert rel_err(got, filterpy_traces(looks, 0.5, 0.4, r, p0)) < RTOL
    # a (N,) meas_var broadcast along K, one variance per target
    looks2 = random_looks(rng, 30, 5, 0.4)
    r2 = rng.uniform(0.5, 4.0, size=5)
    got2 = information_traces(looks2, dt=0.5, accel_var=0.4, meas_var=r2, p0=p0)
    assert rel_err(got2, filterpy_traces(looks2, 0.5, 0.4, r2, p0)) < RTOL


def test_fast_path_chosen_only_for_split_p0(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    looks = random_looks(rng, 20, 3, 0.4)
    block = random_block_p0(rng)

    def no_general(*args: object, **kwargs: object) -> np.ndarray:
        raise AssertionError("general path used for a split p0")

    monkeypatch.setattr(tracking, "_traces_general", no_general)
    information_traces(looks, dt=1.0, accel_var=1.0, meas_var=1.0, p0=block)
    unequal = block.copy()
    unequal[2, 2] *= 1.5
    with pytest.raises(AssertionError, match="general path"):
        information_traces(looks, dt=1.0, accel_var=1.0, meas_var=1.0, p0=unequal)


def test_zero_before_first_look_and_first_step_value() -> None:
    rng = np.random.default_rng(11)
    p0 = random_general_p0(rng)
    K = 30
    looks = np.zeros((K, 3), dtype=np.int64)
    looks[10, 0] = 1
    looks[4, 1] = 3  # three looks at the first-look step
    got = information_traces(looks, dt=0.3, accel_var=1.0, meas_var=2.0, p0=p0)
    assert np.all(got[:10, 0] == 0.0)
    assert np.all(got[:4, 1] == 0.0)
    assert np.all(got[:, 2] == 0.0)  # never seen
    assert got[10, 0] == pytest.approx(np.trace(np.linalg.inv(p0)), rel=1e-12)
    # extra looks at the first-look step update: I = p0^-1 + (n - 1) HᵀH / r
    H = cv_matrices(0.3, 1.0, 2.0)["H"]
    expected = np.trace(np.linalg.inv(p0) + 2 * H.T @ H / 2.0)
    assert got[4, 1] == pytest.approx(expected, rel=1e-12)
    assert np.all(got[11:, 0] > 0.0)


def test_fused_looks_equal_one_update_with_combined_variance() -> None:
    p0 = np.diag([4.0, 50.0, 4.0, 50.0])
    K = 25
    two = np.zeros((K, 1), dtype=np.int64)
    two[0] = 1
    two[5:9] = 2
    one = (two > 0).astype(np.int64)
    r1 = 3.0
    combined = np.full((K, 1), r1)
    combined[5:9] = 1.0 / (2.0 / r1)
    a = information_traces(two, dt=0.2, accel_var=0.5, meas_var=r1, p0=p0)
    b = information_traces(one, dt=0.2, accel_var=0.5, meas_var=combined, p0=p0)
    assert rel_err(a, b) < 1e-12


def test_axis_determinant_stays_positive() -> None:
    rng = np.random.default_rng(5)
    for _ in range(5):
        looks = random_looks(rng, 300, 8, 0.3)
        w = looks / rng.uniform(0.1, 10.0, size=looks.shape)
        first = np.where(looks.any(axis=0), (looks > 0).argmax(axis=0), looks.shape[0])
        blk = random_block_p0(rng)[:2, :2]
        a, b, c = cv_axis_covariance(w, first, dt=float(rng.uniform(0.1, 10.0)), accel_var=1e-3, p0_axis=blk)
        seen = ~np.isnan(a)
        assert seen.any()
        assert np.all(a[seen] * c[seen] - b[seen] ** 2 > 0.0)
        assert np.all(a[seen] > 0.0) and np.all(c[seen] > 0.0)


# ---------------------------------------------------------------------------
# accumulate_information vs a direct computation
# ---------------------------------------------------------------------------


def direct_accumulation(
    K: int,
    ok: np.ndarray,
    oj: np.ndarray,
    ow: np.ndarray,
    oc: np.ndarray,
    Nd: int,
    dt: float,
    q: float,
    v0: float,
    lam: np.ndarray,
    eta: float,
    alpha,
) -> dict[str, np.ndarray]:
    """Per target: information_traces with looks = observed steps, r = 1/w."""
    g1 = np.zeros(Nd)
    g2 = np.zeros(Nd)
    gu = np.zeros(Nd)
    phi = np.zeros(K)
    tr_all = np.zeros((K, Nd))
    d_all = np.zeros((K, Nd), dtype=np.int64)
    for j in range(Nd):
        sel = oj == j
        W = np.zeros(K)
        C = np.zeros(K, dtype=np.int64)
        np.add.at(W, ok[sel], ow[sel])
        np.add.at(C, ok[sel], oc[sel])
        d_all[:, j] = np.concatenate([[0], np.cumsum(C)[:-1]])
        if not C.any():
            continue
        first = int(np.argmax(C > 0))
        r = np.where(W > 0, 1.0 / np.where(W > 0, W, 1.0), 1.0)
        p0 = np.diag([r[first], v0, r[first], v0])
        tr_all[:, j] = information_traces(C > 0, dt=dt, accel_var=q, meas_var=r, p0=p0)
    for k in range(K):
        a_k = np.asarray(alpha(d_all[k], k * dt)) if alpha is not None else np.ones(Nd)
        phi[k] = tr_all[k].sum()
        g1 += lam[k] * tr_all[k]
        g2 += lam[k] * eta ** d_all[k] * tr_all[k]
        gu += lam[k] * a_k * tr_all[k]
    return {"g1": g1, "g2": g2, "g_user": gu, "phi": phi}


def random_obs(rng: np.random.Generator, K: int, Nd: int, n: int) -> tuple[np.ndarray, ...]:
    ok = rng.integers(0, K, n)
    oj = rng.integers(0, Nd, n)
    oc = rng.integers(1, 4, n)
    ow = oc / rng.uniform(0.5, 20.0, n)
    return ok, oj, ow, oc


@pytest.mark.parametrize(("K", "Nd", "n"), [(1, 1, 1), (40, 6, 25), (90, 15, 80), (60, 30, 10)])
def test_accumulate_matches_direct(K: int, Nd: int, n: int) -> None:
    rng = np.random.default_rng(K * 31 + Nd)
    ok, oj, ow, oc = random_obs(rng, K, Nd, n)  # includes repeated (k, j) pairs
    dt, q, v0, eta = 0.7, 0.3, 12.0, 0.8
    lam = rng.uniform(0.0, 2.0, K)

    def alpha(d: np.ndarray, t: float) -> np.ndarray:
        return 0.9**d * (1.0 + 0.01 * t)

    res = accumulate_information(
        K, ok, oj, ow, oc, Nd, dt=dt, accel_var=q, p0_vel_var=v0, time_factor=lam, importance=alpha, eta=eta
    )
    ref = direct_accumulation(K, ok, oj, ow, oc, Nd, dt, q, v0, lam, eta, alpha)
    for key in ("g1", "g2", "g_user", "phi"):
        assert rel_err(getattr(res, key), ref[key]) < RTOL, key
    assert rel_err(res.phi_weighted, lam * ref["phi"]) < RTOL
    assert res.phi_weighted.sum() == pytest.approx(res.g1.sum(), rel=1e-12)
    assert res.phi_decay.sum() == pytest.approx(res.g2.sum(), rel=1e-12)
    assert res.phi_user is not None and res.phi_user.sum() == pytest.approx(res.g_user.sum(), rel=1e-12)
    expected_first = np.full(Nd, K)
    np.minimum.at(expected_first, oj, ok)
    assert np.array_equal(res.first_step, expected_first)
    assert np.array_equal(res.n_looks, np.bincount(oj, weights=oc, minlength=Nd).astype(int))


def test_accumulate_defaults_and_batch_offsets() -> None:
    rng = np.random.default_rng(17)
    K, Nd = 50, 8
    plans = [random_obs(rng, K, Nd, 20) for _ in range(3)]
    kw = dict(dt=10.0, accel_var=2e-8, p0_vel_var=100.0)
    singles = [accumulate_information(K, *p, Nd, **kw) for p in plans]
    batched = accumulate_information(
        K,
        np.concatenate([p[0] for p in plans]),
        np.concatenate([p[1] + i * Nd for i, p in enumerate(plans)]),
        np.concatenate([p[2] for p in plans]),
        np.concatenate([p[3] for p in plans]),
        3 * Nd,
        **kw,
    )
    assert batched.g_user is None and batched.phi_user is None
    for i, s in enumerate(singles):
        assert rel_err(batched.g1[i * Nd : (i + 1) * Nd], s.g1) < 1e-12
        assert rel_err(batched.g2[i * Nd : (i + 1) * Nd], s.g2) < 1e-12
    assert rel_err(batched.phi, sum(s.phi for s in singles)) < 1e-12
    # default eta is the seed's 0.01**(1/10)
    assert ETA_DEFAULT**10 == pytest.approx(0.01)


def test_accumulate_empty() -> None:
    res = accumulate_information(5, [], [], [], [], 3, dt=1.0, accel_var=1.0, p0_vel_var=1.0)
    assert np.all(res.g1 == 0) and np.all(res.phi == 0) and np.all(res.first_step == 5)


# ---------------------------------------------------------------------------
# property: more looks never lower G (constant alpha, lambda >= 0)
# ---------------------------------------------------------------------------
#
# The Riccati recursion is monotone: a smaller covariance stays smaller after
# predict and update, and the trace of information is monotone in the
# Loewner order, so a look added at or after a target's first look never
# lowers any later tr(I).  A look added *before* the first look starts the
# track earlier from p0 and replaces the reset to p0 at the old first look by
# a predicted-and-updated covariance; when the process noise per step exceeds
# the velocity uncertainty in p0 this can lower G, so that case is excluded.


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    K=st.integers(2, 40),
    N=st.integers(1, 3),
    general=st.booleans(),
)
def test_property_extra_look_never_lowers_G_public(seed: int, K: int, N: int, general: bool) -> None:
    rng = np.random.default_rng(seed)
    looks = random_looks(rng, K, N, 0.3)
    col = int(rng.integers(N))
    if not looks[:, col].any():
        looks[int(rng.integers(K)), col] = 1
    first = int(np.argmax(looks[:, col] > 0))
    r = rng.uniform(0.1, 10.0, size=(K, N))
    p0 = random_general_p0(rng) if general else random_block_p0(rng)
    dt, q = float(rng.uniform(0.05, 10.0)), float(rng.uniform(0.0, 5.0))
    lam = rng.uniform(0.0, 2.0, size=(K, 1))
    base = (lam * information_traces(looks, dt=dt, accel_var=q, meas_var=r, p0=p0)).sum()
    more = looks.copy()
    more[int(rng.integers(first, K)), col] += 1
    after = (lam * information_traces(more, dt=dt, accel_var=q, meas_var=r, p0=p0)).sum()
    assert after >= base * (1.0 - 1e-12)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), K=st.integers(2, 40), Nd=st.integers(1, 6), n=st.integers(1, 30))
def test_property_extra_look_never_lowers_G_kernel(seed: int, K: int, Nd: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    ok, oj, ow, oc = random_obs(rng, K, Nd, n)
    lam = rng.uniform(0.0, 2.0, K)
    kw = dict(dt=float(rng.uniform(0.05, 10.0)), accel_var=float(rng.uniform(0.0, 5.0)),
              p0_vel_var=float(rng.uniform(0.01, 100.0)), time_factor=lam)
    base = accumulate_information(K, ok, oj, ow, oc, Nd, **kw)
    j = int(rng.choice(oj))
    k = int(rng.integers(base.first_step[j], K))
    w_new = float(rng.uniform(0.05, 2.0))
    more = accumulate_information(
        K, np.append(ok, k), np.append(oj, j), np.append(ow, w_new), np.append(oc, 1), Nd, **kw
    )
    assert more.g1.sum() >= base.g1.sum() * (1.0 - 1e-12)
    assert more.g1[j] >= base.g1[j] * (1.0 - 1e-12)


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------

GOOD = dict(dt=1.0, accel_var=1.0, meas_var=1.0, p0=np.eye(4))


@pytest.mark.parametrize(
    ("override", "name"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": float("inf")}, "dt"),
        ({"dt": "x"}, "dt"),
        ({"accel_var": -1.0}, "accel_var"),
        ({"meas_var": 0.0}, "meas_var"),
        ({"meas_var": np.array([1.0, -1.0])}, "meas_var"),
        ({"meas_var": np.ones(7)}, "meas_var"),
        ({"p0": np.eye(3)}, "p0"),
        ({"p0": np.diag([1.0, 1.0, 1.0, -1.0])}, "p0"),
        ({"p0": np.eye(4) + np.triu(np.ones((4, 4)), 1)}, "p0"),
        ({"p0": np.full((4, 4), np.nan)}, "p0"),
    ],
)
def test_information_traces_rejects_bad_inputs(override: dict, name: str) -> None:
    kwargs = {**GOOD, **override}
    with pytest.raises(ValueError, match=name):
        information_traces(np.ones((5, 2), dtype=bool), **kwargs)


@pytest.mark.parametrize(
    "looks", [np.ones((2, 2, 2), dtype=bool), np.array([0.5, 1.0]), np.array([1, -1]), np.array(["a", "b"])]
)
def test_information_traces_rejects_bad_looks(looks: np.ndarray) -> None:
    with pytest.raises(ValueError, match="looks"):
        information_traces(looks, **GOOD)


@pytest.mark.parametrize(
    ("args", "kw", "name"),
    [
        ((-1, [0], [0], [1.0], [1], 1), {}, "K"),
        ((5, [5], [0], [1.0], [1], 1), {}, "obs_k"),
        ((5, [0.5], [0], [1.0], [1], 1), {}, "obs_k"),
        ((5, [0], [2], [1.0], [1], 2), {}, "obs_j"),
        ((5, [0], [0], [0.0], [1], 1), {}, "obs_w"),
        ((5, [0], [0], [1.0], [0], 1), {}, "obs_count"),
        ((5, [0, 1], [0], [1.0], [1], 1), {}, "obs_j"),
        ((5, [0], [0], [1.0], [1], -2), {}, "n_targets"),
        ((5, [0], [0], [1.0], [1], 1), {"dt": -1.0}, "dt"),
        ((5, [0], [0], [1.0], [1], 1), {"accel_var": float("nan")}, "accel_var"),
        ((5, [0], [0], [1.0], [1], 1), {"p0_vel_var": 0.0}, "p0_vel_var"),
        ((5, [0], [0], [1.0], [1], 1), {"time_factor": np.ones(4)}, "time_factor"),
        ((5, [0], [0], [1.0], [1], 1), {"eta": 1.5}, "eta"),
        ((5, [0], [0], [1.0], [1], 1), {"importance": 3}, "importance"),
        ((5, [0], [0], [1.0], [1], 1), {"importance": lambda d, t: np.ones(3)}, "importance"),
    ],
)
def test_accumulate_rejects_bad_inputs(args: tuple, kw: dict, name: str) -> None:
    kwargs = {"dt": 1.0, "accel_var": 1.0, "p0_vel_var": 1.0, **kw}
    with pytest.raises(ValueError, match=name):
        accumulate_information(*args, **kwargs)


@pytest.mark.parametrize("shape", [(0,), (0, 3), (4, 0)])
def test_information_traces_empty_shapes(shape: tuple[int, ...]) -> None:
    out = information_traces(np.zeros(shape, dtype=bool), **GOOD)
    assert out.shape == shape


# ---------------------------------------------------------------------------
# the state form (mission tracks) against filterpy and the covariance form


def test_cv_filter_matches_filterpy_and_the_information_form():
    dt, q, v0 = 0.7, 0.3, 4.0
    rng = np.random.default_rng(5)
    K = 60
    looks = rng.random(K) < 0.4
    looks[3] = True
    var = rng.uniform(1.0, 9.0, K)
    f = CVFilter(dt, q)
    kf = KalmanFilter(dim_x=4, dim_z=2)
    m = cv_matrices(dt, q, 1.0)
    kf.F, kf.Q, kf.H = m["F"], m["Q"], m["H"]
    x = P = None
    traces = np.zeros(K)
    first = int(np.argmax(looks))
    for k in range(K):
        z = rng.normal(0.0, 50.0, 2)
        if P is not None:
            x, P = f.predict(x[None], P[None])
            x, P = x[0], P[0]
            kf.predict()
        if looks[k]:
            if P is None:
                x, P = f.start(z, var[k], v0)
                kf.x, kf.P = x.copy(), P.copy()
            else:
                x, P = f.update(x, P, z, var[k])
                kf.update(z, R=var[k] * np.eye(2))
        if P is not None:
            np.testing.assert_allclose(x, kf.x.ravel(), rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(P, kf.P, rtol=1e-9, atol=1e-12)
            traces[k] = f.information_trace(P[None])[0]
    # the covariance does not use the measurements: the state form gives the covariance form's traces
    p0 = np.diag([var[first], v0, var[first], v0])
    ref = information_traces(looks, dt=dt, accel_var=q, meas_var=var, p0=p0)
    np.testing.assert_allclose(traces, ref, rtol=1e-9)
