"""Ladder patterns (Section 3.6.7) are flyable and cover what they should."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.patterns import ladder_plan, prior_box
from trajopt_sat.paths import check_plan


@pytest.mark.parametrize("name,rate", [("ch3", 360), ("ch3", 120), ("ch3-threats", 360), ("park", 360)])
@pytest.mark.parametrize("use_prior", [True, False])
def test_every_ladder_is_flyable(name, rate, use_prior):
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario(name, samples_per_hour=rate)
    plan = ladder_plan(sc, use_prior=use_prior)
    f = check_plan(plan, sc.vehicles, sc.bounds)
    assert f.ok, f.summary()
    assert plan.positions.shape == (len(sc.vehicles), sc.n_steps, 2)


def test_prior_box_holds_most_mass(ch3):
    x0, x1, y0, y1 = prior_box(ch3)
    c = ch3.world.cell_centres()
    inside = (c[..., 0] >= x0) & (c[..., 0] <= x1) & (c[..., 1] >= y0) & (c[..., 1] <= y1)
    assert ch3.density()[inside].sum() > 0.8
    assert (x1 - x0) * (y1 - y0) < 0.8 * ch3.world.width * ch3.world.height


def test_informed_ladder_spends_its_time_in_the_box(ch3):
    box = prior_box(ch3)
    plan = ladder_plan(ch3, use_prior=True)
    p = plan.positions.reshape(-1, 2)
    inside = (p[:, 0] >= box[0] - 3000) & (p[:, 0] <= box[1] + 3000) & (p[:, 1] >= box[2] - 3000) & (p[:, 1] <= box[3] + 3000)
    assert inside.mean() > 0.75
    # the two UAVs sweep different strips
    assert abs(np.median(plan.positions[0, :, 0]) - np.median(plan.positions[1, :, 0])) > 10_000


@pytest.mark.parametrize("quantile,sweeps", [(0.0, None), (0.1, None), (0.15, 1.5), (0.25, 3.0)])
def test_ladder_variants_are_flyable_and_stay_in_their_box(quantile, sweeps):
    from trajopt_sat.scenario import builtin_scenario
    from solvers.patterns import mean_footprint_radius

    sc = builtin_scenario("ch3", samples_per_hour=120)
    plan = ladder_plan(sc, quantile=quantile, sweeps=sweeps)
    f = check_plan(plan, sc.vehicles, sc.bounds)
    assert f.ok, f.summary()
    box = prior_box(sc, quantile, 1 - quantile)
    r = mean_footprint_radius(sc, box)
    p = plan.positions.reshape(-1, 2)
    # most of the flight is inside the box grown by a turn diameter (the turns between lanes); the rest is
    # the transit from the start
    g = 2 * max(v.turn_radius for v in sc.vehicles) + r
    inside = (p[:, 0] >= box[0] - g) & (p[:, 0] <= box[1] + g) & (p[:, 1] >= box[2] - g) & (p[:, 1] <= box[3] + g)
    assert inside.mean() > 0.8


def test_ladder_quantile_shrinks_the_box_and_sweeps_sets_the_lanes(ch3):
    from solvers.patterns import ladder_routes, mean_footprint_radius

    b1, b2 = prior_box(ch3, 0.05, 0.95), prior_box(ch3, 0.2, 0.8)
    assert b2[0] > b1[0] and b2[1] < b1[1] and b2[2] > b1[2] and b2[3] < b1[3]
    # the default quantile is the informed ladder's box, to the bit
    assert np.array_equal(ladder_plan(ch3).positions, ladder_plan(ch3, quantile=0.05).positions)
    r = mean_footprint_radius(ch3, b2)
    routes = ladder_routes(ch3, b2, 2 * 2.0 * r)
    lanes = np.unique(np.round(routes[0][:, 0], 6))
    assert np.allclose(np.diff(lanes), 4.0 * r, rtol=1e-9)
    # sweeps is that spacing in sweep widths (2 r), to the bit
    np.testing.assert_array_equal(ladder_plan(ch3, quantile=0.2, sweeps=2.0).positions,
                                  ladder_plan(ch3, quantile=0.2, spacing=4.0 * r).positions)
    assert not np.array_equal(ladder_plan(ch3, quantile=0.2, sweeps=2.0).positions,
                              ladder_plan(ch3, quantile=0.2, sweeps=3.0).positions)


def test_ladder_options_are_checked():
    from trajopt_sat.planning import get_planner

    with pytest.raises(ValueError, match="quantile.*0.5"):
        get_planner("ladder", quantile=0.5)
    with pytest.raises(ValueError, match="sweeps"):
        get_planner("ladder", sweeps=-1.0)
    with pytest.raises(ValueError, match="spacing.*sweeps"):
        get_planner("ladder", spacing=3000.0, sweeps=2.0)
    # the function checks the same (it is public, and the studies call it)
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("ch3", samples_per_hour=60)
    for kw, field in (({"quantile": 0.6}, "quantile"), ({"quantile": float("nan")}, "quantile"),
                      ({"sweeps": 0.0}, "sweeps"), ({"sweeps": -1.0}, "sweeps"), ({"spacing": float("inf")}, "spacing"),
                      ({"spacing": True}, "spacing"), ({"spacing": 3000.0, "sweeps": 2.0}, "both")):
        with pytest.raises(ValueError, match=field):
            ladder_plan(sc, **kw)
    # numpy numbers are numbers
    assert get_planner("ladder", quantile=np.float32(0.1), sweeps=np.int64(2)).options.sweeps == 2
