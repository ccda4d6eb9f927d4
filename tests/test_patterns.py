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
