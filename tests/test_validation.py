"""Bad public-API arguments are refused with a message naming the field, the value and the limit.

Each test is one class of bad input that used to give a wrong number, a
cryptic error or nothing at all.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from solvers.patterns import ladder_plan
from trajopt_sat.evaluation import evaluate
from trajopt_sat.paths import Path, Plan, check_path
from trajopt_sat.planning import PlanningProblem, get_planner
from trajopt_sat.vehicles import Vehicle, VehicleError
from trajopt_sat.world import World


@pytest.fixture(scope="module")
def small(ch3_short):
    return ch3_short, ladder_plan(ch3_short, use_prior=True)


def test_more_runs_than_targets_is_refused(small):
    # was: CDP NaN (empty runs score 0/0)
    sc, plan = small
    ts = sc.sample_targets(20, 1)
    with pytest.raises(ValueError, match=r"runs = 50 is more than the 20 targets"):
        evaluate(plan, sc, ts, runs=50)
    with pytest.raises(ValueError, match="runs must be a positive integer"):
        evaluate(plan, sc, ts, runs=0)
    e = evaluate(plan, sc, ts, runs=20)
    assert math.isfinite(e.cdp)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_target_positions_are_refused(small, bad):
    # was: scored (the NaN targets are never seen, CDP drops)
    sc, plan = small
    ts = sc.sample_targets(10, 1)
    pos = np.array(ts.positions)
    pos[3, 7, 1] = bad
    with pytest.raises(ValueError, match=r"target positions contain a non-finite value .* at index \(3, 7, 1\)"):
        replace(ts, positions=pos)


def test_camera_below_the_terrain_is_refused(ch3_short):
    # was: G = 0 without a word
    v = ch3_short.vehicles[0]
    for alt in (-100.0, 0.0, float(ch3_short.world.altitude.min())):
        low = replace(v, altitude=alt)
        # the terrain within the 20 minutes' reach of its start (61.7 km): the map's lowest, not its highest
        with pytest.raises(ValueError, match=r"vehicle 'uav1' altitude .* m is not above the terrain \(altitudes "
                                             r"855\.878 m to 2202\.22 m above sea level\) within its reach"):
            ch3_short.with_vehicles((low,) + ch3_short.vehicles[1:])


def test_definite_range_sensor_sees_the_same_from_any_altitude_above_the_terrain(park):
    # a disk sensor sees its radius whatever the altitude, but the vehicle still has to clear the terrain
    top = float(park.world.altitude.max())
    v = replace(park.vehicles[0], altitude=10.0)
    with pytest.raises(ValueError, match=rf"vehicle 'heli1' altitude 10 m is not above the terrain .* it would fly "
                                         rf"into terrain {top:g} m high"):
        park.with_vehicles((v,) + park.vehicles[1:])
    low = park.with_vehicles((replace(park.vehicles[0], altitude=top + 1.0),) + park.vehicles[1:])
    assert low.sensor.detection_range(low.team.altitudes - top).tolist() == park.sensor.detection_range(
        park.team.altitudes - top).tolist()


@pytest.mark.parametrize("field,value,match", [
    ("speed", math.nan, "speed must be finite"),
    ("speed", math.inf, "speed must be finite"),
    ("speed", "fast", "speed must be a number, got str 'fast'"),
    ("max_turn_rate", math.inf, "max_turn_rate must be finite"),
    ("altitude", math.nan, "altitude must be finite"),
    ("heading", math.inf, "heading must be finite"),
    ("start", (0.0, math.nan), r"start must be two finite coordinates \(x, y\) m"),
    ("start", 5.0, r"start must be two finite coordinates \(x, y\) m, got 5.0"),
    ("start", "ab", r"start must be two finite coordinates \(x, y\) m, got 'ab'"),
])
def test_non_finite_vehicle_values_are_refused(field, value, match):
    kw = dict(name="u", speed=50.0, max_turn_rate=0.05, altitude=3000.0, start=(1.0, 1.0), heading=0.0)
    kw[field] = value
    with pytest.raises(ValueError, match=match):
        Vehicle(**kw)


def test_speed_the_grid_cannot_represent_is_refused(ch3_short):
    # was (in a mission): the planner's plan left the region, AssertionError
    v = replace(ch3_short.vehicles[0], speed=1e6)
    with pytest.raises(VehicleError, match=r"vehicle 'uav1' at speed 1e\+06 m/s .* needs 2 x \(turn radius .* m \+ "
                                           r"one step of 30 s, 3e\+07 m\) = .* m to turn back inside the region, more "
                                           r"than its smaller side \(111120 m\)") as e:
        ch3_short.with_vehicles((v,) + ch3_short.vehicles[1:])
    assert e.value.quantity == "grid"
    slow_turn = replace(ch3_short.vehicles[0], max_turn_rate=1e-5)
    with pytest.raises(VehicleError, match="use a higher turn rate") as e:
        ch3_short.with_vehicles((slow_turn,) + ch3_short.vehicles[1:])
    assert e.value.quantity == "max_turn_rate"
    # the grid too: a coarser grid makes the same speed's step too long
    with pytest.raises(VehicleError, match="one step of 3600 s"):
        ch3_short.replace(duration=4 * 3600.0, dt=3600.0)


@pytest.mark.parametrize("terrain", ["forest", np.array([["a", "b"], ["c", "d"]]), [["1", "2"], ["3", "4"]],
                                     np.ones((2, 2), dtype=bool)])
def test_terrain_of_strings_is_refused_clearly(terrain):
    # was: "ufunc 'remainder' not supported for the input types"
    with pytest.raises(ValueError, match="terrain must be a 2-D array of integer terrain codes"):
        World(terrain=terrain, altitude=np.zeros((2, 2)), cell_size=100.0)


def test_array_warm_start_is_refused_clearly(ch3_short):
    problem = PlanningProblem.sample(ch3_short, n_targets=10, n_guide=1, n_score=1, seed=0)
    planner = get_planner("mpso", particles=4, iterations=1)
    with pytest.raises(TypeError, match=r"warm_start must be a trajopt_sat.paths.Plan on the problem's grid, got "
                                        r"ndarray \(a heading array becomes one with Plan.from_headings"):
        planner.plan(problem, rng=0, warm_start=np.zeros((2, ch3_short.n_steps)))


# --------------------------------------------------------------------------- the region, at and between samples

def _circle_path():
    v = Vehicle("u", 50.0, 0.2, 3000.0, (500.0, 100.0), 0.0)
    return v, Path.from_headings(v, np.linspace(0.0, 1.8 * np.pi, 5), 10.0)


def test_region_message_names_the_coordinate_and_the_limit():
    # was: "u: region at sample 2: 609.3 (limit 790)" -- x printed against y
    v, p = _circle_path()
    f = check_path(p, v, (0.0, 10_000.0, 0.0, 700.0))
    assert f.summary() == "u: region at sample 2: y = 790.045 m above y_max = 700 m"
    (viol,) = f.violations
    assert (viol.limit, viol.index, viol.value, viol.bound) == ("region", 2, pytest.approx(790.045, abs=1e-3), 700.0)
    f = check_path(p, v, (600.0, 10_000.0, 0.0, 10_000.0))
    assert "x = 500 m below x_min = 600 m" in f.summary()


def test_an_arc_that_bulges_out_between_samples_is_a_region_violation():
    # was: flyable (samples 1 and 2 are inside x <= 852 m; the arc between them reaches x = 853.7 m)
    v, p = _circle_path()
    assert float(p.positions[:, 0].max()) < 852.0
    f = check_path(p, v, (0.0, 852.0, 0.0, 10_000.0))
    assert f.summary() == "u: region at sample 1: the arc to sample 2 reaches x = 853.678 m above x_max = 852 m"
    assert f.violations[0].limit == "region" and f.violations[0].index == 1
    assert check_path(p, v, (0.0, 853.7, 0.0, 10_000.0)).ok
    # the tolerance is the samples' one: tol * v * dt metres
    assert check_path(p, v, (0.0, 853.678 - 0.4, 0.0, 10_000.0), tol=1e-3).ok


def test_check_plan_checks_between_samples_too():
    from trajopt_sat.paths import check_plan

    v, p = _circle_path()
    f = check_plan(Plan((p,), ("u",)), [v], (0.0, 852.0, 0.0, 10_000.0))
    assert not f.ok and "the arc to sample 2" in f.summary()


@pytest.mark.parametrize("h0,dpsi", [(0.0, 1.0), (0.3, -2.5), (-4.0, 6.0), (1.5707963267948966, 0.5), (2.0, 9.0)])
def test_arc_extreme_points_are_the_arcs_extremes(h0, dpsi):
    from trajopt_sat.paths import arc_extreme_points, integrate_headings

    v, dt = 40.0, 10.0
    start = np.array([[100.0, -50.0]])
    pos = integrate_headings(start[0], np.array([h0, h0 + dpsi]), v, dt)
    dense = integrate_headings(start[0], h0 + dpsi * np.linspace(0.0, 1.0, 20_001), v, dt / 20_000)
    steps, pts = arc_extreme_points(pos, np.array([h0, h0 + dpsi]), v, dt)
    allp = np.concatenate([pos, pts])
    np.testing.assert_allclose(allp.min(axis=0), dense.min(axis=0), atol=1e-3)
    np.testing.assert_allclose(allp.max(axis=0), dense.max(axis=0), atol=1e-3)


@pytest.mark.parametrize("turn", [0.01, 0.5, 1.0, 3.0, 6.0, 7.0])
def test_arc_bulge_bounds_how_far_an_arc_leaves_its_chord(turn):
    from trajopt_sat.paths import arc_bulge, integrate_headings

    v, dt = 40.0, 10.0
    w = turn / dt
    dense = integrate_headings(np.zeros(2), np.linspace(0.0, turn, 20_001), v, dt / 20_000)
    chord = dense[-1] - dense[0]
    normal = np.array([-chord[1], chord[0]]) / np.hypot(*chord)
    away = float(np.abs(dense @ normal).max())
    assert away <= arc_bulge(v, w, dt) + 1e-6
    assert away >= 0.999 * arc_bulge(v, w, dt) or turn > np.pi  # tight up to half a circle
