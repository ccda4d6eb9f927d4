"""Mission figures: axes in the mission file's length unit, legends beside the map (never over it)."""

from __future__ import annotations

import pytest

from trajopt_sat.mission import load_mission, run_mission
from trajopt_sat.mission import output

MISSION = """\
[mission]
duration = 1200.0
dt = 30.0
seed = 2
length_unit = "{unit}"

[scenario]
name = "ch3"

[planner]
name = "ladder"
targets = 50

[horizon]
policy = "fixed"
tau = 600.0

[targets]
count = 5
"""


@pytest.mark.parametrize("unit", ["m", "km"])
def test_map_and_phi_use_the_files_length_unit_with_the_legend_outside(unit, tmp_path, monkeypatch):
    f = tmp_path / "m.toml"
    f.write_text(MISSION.format(unit=unit))
    res = run_mission(load_mission(f))
    assert res.scenario.length_unit == unit  # ch3's own unit is nmi
    figs = {}

    def keep(fig, path, **kw):
        figs[path.name] = fig

    monkeypatch.setattr(output, "save_figure", keep)
    output.plot_map(res, tmp_path / "map.png")
    output.plot_phi(res, tmp_path / "phi.png")
    for name, fig in figs.items():
        ax = fig.axes[0]
        fig.canvas.draw()
        leg, box = ax.get_legend().get_window_extent(), ax.get_window_extent()
        assert leg.x0 >= box.x1, f"{name}: the legend overlaps the axes"
    ax = figs["map.png"].axes[0]
    assert ax.get_xlabel() == f"x ({unit})" and ax.get_ylabel() == f"y ({unit})"
    x0, x1 = ax.get_xlim()
    side = res.scenario.bounds[1] / {"m": 1.0, "km": 1000.0}[unit]
    assert x0 == pytest.approx(0.0, abs=1e-6) and x1 == pytest.approx(side, rel=1e-6)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "planned windows" in labels and "true targets at the end" in labels
