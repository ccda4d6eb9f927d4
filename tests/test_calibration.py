"""The NLP surrogates' look model, calibrated over a whole straight pass against the evaluator."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.calibration import (calibrated_hazard, half_chord, half_point, pass_detection, pass_integral,
                                 surrogate_pass_detection)
from solvers.surrogate_check import straight_pass_profile
from solvers.nlp_model import default_footprint_order, target_columns
from trajopt_sat.scenario import builtin_scenario

ORDER = 8  # the definite-range default; Chapter 3's camera uses 2 (both checked below)

# (scenario, samples/h, terrain code, on road): the park's hiker (P_D = 1) and the Chapter 3 classes of Table 3.1
CASES = [("park", 120, 0, False), ("park", 360, 0, False)] + [
    ("ch3", rate, t, road) for rate in (120, 360) for t, road in ((0, False), (0, True), (1, False), (2, False), (2, True))]


@pytest.fixture(scope="module")
def scenarios():
    return {(n, r): builtin_scenario(n).with_rate(r) for n in ("park", "ch3") for r in (120, 360)}


def test_half_chord_known_answers():
    # P_D = 1: half the phases of a pass half a sample long see the target; P_D = 1/2: exactly one look
    np.testing.assert_allclose(half_chord([1.0, 0.5, 0.75]), [0.5, 1.0, 2.0 / 3.0], atol=1e-12)
    # the evaluator's pass detection is 1/2 there
    for pd in (0.1, 0.5, 0.9, 0.95, 1.0):
        c = float(half_chord(pd))
        xi = np.sqrt(1 - (c / 20.0) ** 2)  # rho = 10
        assert float(pass_detection(xi, 10.0, pd)) == pytest.approx(0.5, abs=1e-9)


def test_pass_integral_of_sharp_footprint_is_the_chord():
    # as the order grows the smooth footprint tends to the disk, whose pass integral is the chord 2 sqrt(1 - xi^2)
    xi = np.array([0.0, 0.3, 0.6, 0.8])
    np.testing.assert_allclose(pass_integral(xi, 64), 2 * np.sqrt(1 - xi ** 2), rtol=0.02)
    assert float(pass_integral(1.3, 64)) < 1e-6


@pytest.mark.parametrize("pd,rho", [(1.0, 4.8), (1.0, 14.4), (0.5, 1.4), (0.75, 4.1), (0.1, 4.1)])
def test_calibrated_hazard_matches_the_pass_half_point(pd, rho):
    xi = np.linspace(0, 2, 4001)
    ev = half_point(xi, pass_detection(xi, rho, pd))
    for m in (2, 8):
        assert half_point(xi, surrogate_pass_detection(xi, rho, pd, m)) == pytest.approx(ev, rel=1e-3)
    # the single-look calibration saturates: with P_D near 1 its 50 % point lies far outside the footprint
    if pd >= 0.75:
        assert half_point(xi, surrogate_pass_detection(xi, rho, pd, 2, calibrated=False)) > 1.1 * ev


def test_calibrated_hazard_edge_values():
    lam = calibrated_hazard([0.0, 0.5, 1.0], [4.0, 0.0, 4.0], ORDER)
    assert lam[0] == 0.0 and lam[1] == 0.0 and np.isfinite(lam[2]) and lam[2] > 0


@pytest.mark.parametrize("name,rate,terrain,road", CASES)
def test_surrogate_detection_over_a_pass_matches_the_evaluator(scenarios, name, rate, terrain, road):
    """The CDP / G1 hazard: the 50 % point of a straight pass within 5 % of the evaluator's (or, where even a
    centred pass detects less than half the time, the centre within 0.05)."""
    sc = scenarios[(name, rate)]
    r = straight_pass_profile(sc, kind="cdp", footprint_order=default_footprint_order(sc), terrain=terrain, on_road=road,
                              n_targets=1500, n_seeds=24, rng=1)
    if np.isnan(r["half_evaluator"]):
        assert r["centre_evaluator"] < 0.5
        assert r["centre_surrogate"] == pytest.approx(r["centre_evaluator"], abs=0.05)
    else:
        assert r["half_surrogate"] == pytest.approx(r["half_evaluator"], rel=0.05)
    # the single-look calibration of the old default misses wherever P_D is near 1
    if r["pd"] >= 0.75:
        old = straight_pass_profile(sc, kind="cdp", footprint_order=2, calibration="look", terrain=terrain,
                                    on_road=road, n_targets=1500, n_seeds=1, rng=1)
        assert old["half_surrogate"] > 1.1 * r["half_evaluator"]


@pytest.mark.parametrize("name,rate,terrain,road", [c for c in CASES if c[2] != 1])
def test_surrogate_observations_over_a_pass_match_the_evaluator(scenarios, name, rate, terrain, road):
    """The G2 look weights: expected observations of a centred pass within 5 %, and the offset at which they
    fall to half within 5 % of the evaluator's."""
    sc = scenarios[(name, rate)]
    r = straight_pass_profile(sc, kind="g2", footprint_order=default_footprint_order(sc), terrain=terrain, on_road=road,
                              n_targets=3000, n_seeds=8, rng=2)
    assert r["centre_surrogate"] == pytest.approx(r["centre_evaluator"], rel=0.05)
    assert r["half_surrogate"] == pytest.approx(r["half_evaluator"], rel=0.05)


@pytest.mark.parametrize("name,terrain,road", [("park", 0, False), ("ch3", 0, False), ("ch3", 2, True),
                                               ("ch3", 1, False), ("ch3", 2, False)])
def test_looks_per_step_calibrates_a_coarse_plan_to_the_finer_evaluator(scenarios, name, terrain, road):
    """Planned at 120 samples/h, scored at 360 (the main job): with ``looks_per_step=3`` the surrogate on the
    coarse grid matches the evaluator's pass on the fine grid (50 % point within 5 %, or the centre within
    0.05), and where P_D < 0.9 the evaluator's fine pass differs from its coarse one (so the option matters)."""
    sc = scenarios[(name, 120)]
    kw = dict(kind="cdp", footprint_order=default_footprint_order(sc), terrain=terrain, on_road=road,
              n_targets=1500, n_seeds=24, rng=1)
    fine = straight_pass_profile(sc, looks_per_step=3, **kw)
    if np.isnan(fine["half_evaluator"]):
        assert fine["centre_evaluator"] < 0.5
        assert fine["centre_surrogate"] == pytest.approx(fine["centre_evaluator"], abs=0.05)
    else:
        assert fine["half_surrogate"] == pytest.approx(fine["half_evaluator"], rel=0.05)
    coarse = straight_pass_profile(sc, **kw)
    if fine["pd"] < 0.9:
        assert np.nan_to_num(fine["half_evaluator"]) > 1.05 * np.nan_to_num(coarse["half_evaluator"]) or \
            fine["centre_evaluator"] > coarse["centre_evaluator"] + 0.05
    ts = sc.sample_targets(20, np.random.default_rng(0))
    with pytest.raises(ValueError, match="looks_per_step"):
        target_columns(sc, ts, "cdp", looks_per_step=0)


def test_looks_per_step_weights_are_m_times_the_finer_grids(scenarios):
    """The weight rows directly: m x the hazard calibrated at m times the samples per radius; g2 scales by m."""
    sc = scenarios[("ch3", 120)]
    ts = sc.sample_targets(40, np.random.default_rng(3))
    K, U = ts.n_steps, len(sc.vehicles)
    order = default_footprint_order(sc)
    w3 = target_columns(sc, ts, "cdp", footprint_order=order, looks_per_step=3)[2 * K + U * K:]
    pd = sc.sensor.detection_probability(ts.terrain, ts.on_road_steps)
    alt = sc.world.altitude_at(ts.positions.reshape(-1, 2).astype(float)).reshape(K, ts.n)
    for u, v in enumerate(sc.vehicles):
        r = sc.sensor.detection_range(v.altitude - alt)
        want = np.where(r > 1e-3, 3 * calibrated_hazard(pd, 3 * r / (v.speed * sc.dt), order), 0.0)
        np.testing.assert_allclose(w3[u * K:(u + 1) * K], want, rtol=1e-12, atol=0)
    g1 = target_columns(sc, ts, "g2", footprint_order=order)[2 * K + U * K:]
    g3 = target_columns(sc, ts, "g2", footprint_order=order, looks_per_step=3)[2 * K + U * K:]
    np.testing.assert_allclose(g3, 3 * g1, rtol=1e-12)


def test_g1_uses_the_cdp_hazard(scenarios):
    sc = scenarios[("ch3", 120)]
    ts = sc.sample_targets(50, np.random.default_rng(0))
    np.testing.assert_array_equal(target_columns(sc, ts, "cdp", footprint_order=ORDER),
                                  target_columns(sc, ts, "g1", footprint_order=ORDER))
    with pytest.raises(ValueError, match="calibration"):
        target_columns(sc, ts, "cdp", calibration="per-look")


def test_default_footprint_order_follows_the_sensor(scenarios):
    assert default_footprint_order(scenarios[("park", 120)]) == 8  # certain detection within 2 miles
    assert default_footprint_order(scenarios[("ch3", 120)]) == 2  # the camera's P_D < 1
