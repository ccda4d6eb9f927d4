"""Your own area end to end: a GeoTIFF area with a scenario file that sets its own prior, through every command.

On the demo area (:func:`trajopt_sat.geo.write_demo_area`): ``scenario
check``, ``plan --planner mpso``, ``evaluate``, ``export --format qgc`` with
``--scenario area.toml``, and a mission file naming it (``mission check``,
``mission run``) all exit 0, and the targets drawn -- by the sequential
sampler, by the counter-based one the streamed evaluator uses, and in the
mission -- follow the file's prior, not Chapter 3's.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from trajopt_sat import cli
from trajopt_sat.mission import load_mission
from trajopt_sat.mission.setup import mission_scenario
from trajopt_sat.paths import check_plan
from trajopt_sat.planfile import read_plan
from trajopt_sat.sampling import sample_targets_counter
from trajopt_sat.scenario import get_scenario

pytest.importorskip("rasterio")

AREA = """\
# the demo area with its own prior: half the targets on the road and trail, 30 % in forest, 20 % on open ground
[scenario]
name = "demo-area"
map = "elevation.tif"
landcover = "landcover.tif"
roads = "roads.geojson"
trails = "trails.geojson"
classes = { 10 = "forest", 20 = "open", 30 = "open", 60 = "desert", 100 = "mountain" }
duration = 1800.0
dt = 10.0
length_unit = "m"

[[vehicles]]
name = "uav1"
speed = 25.0
turn_rate = 6.0
altitude = 1500.0
start = [600.0, 600.0]
heading = 0.0

[[vehicles]]
name = "uav2"
speed = 25.0
turn_rate = 6.0
altitude = 1500.0
start = [8400.0, 600.0]
heading = 180.0

[prior]
shares = { road = 0.5, forest = 0.3, open = 0.2 }

[motion]
kind = "stationary"

[sensor]
kind = "camera"
half_angle = 45.0
"""

MISSION = """\
[mission]
duration = 600.0
dt = 10.0
length_unit = "m"

[scenario]
file = "area/area.toml"

[planner]
name = "mpso"
samples_per_hour = 120
targets = 30
options = { particles = 4, iterations = 1 }

[horizon]
policy = "fixed"
tau = 300.0

[targets]
count = 5
"""

FILE_PRIOR = {"road": 0.5, "forest": 0.3, "open": 0.2}


@pytest.fixture(scope="module")
def area(tmp_path_factory):
    from trajopt_sat.geo import write_demo_area

    root = tmp_path_factory.mktemp("own")
    write_demo_area(root / "area")
    (root / "area" / "area.toml").write_text(AREA)
    (root / "mission.toml").write_text(MISSION)
    return root


def _assert_shares(class_of_target: np.ndarray, classes, expected: dict) -> None:
    """Each class's sampled share within 4 binomial standard errors of the prior's share."""
    n = class_of_target.size
    for c, p in expected.items():
        got = float(np.mean(class_of_target == classes.index(c)))
        se = math.sqrt(p * (1 - p) / n)
        assert abs(got - p) <= 4 * se, (c, got, p, se)
    assert set(classes) == set(expected)


def test_every_command_takes_the_area_file(area, capsys):
    f = str(area / "area" / "area.toml")
    assert cli.main(["scenario", "check", f]) == 0
    assert ": OK: scenario 'demo-area'" in capsys.readouterr().out
    plan = area / "plan.json"
    assert cli.main(["plan", "--planner", "mpso", "--scenario", f, "--out", str(plan), "--iterations", "2",
                     "--particles", "8"]) == 0
    sc = get_scenario(f)
    p = read_plan(plan)
    assert check_plan(p, sc.vehicles, sc.bounds).ok
    assert cli.main(["evaluate", str(plan), "--scenario", f, "--runs", "2", "--targets", "200"]) == 0
    assert "CDP" in capsys.readouterr().out
    assert cli.main(["export", str(plan), "--scenario", f, "--format", "qgc", "--out", str(area / "plan.plan")]) == 0
    for name in ("plan_uav1.plan", "plan_uav2.plan"):
        qgc = json.loads((area / name).read_text())
        items = qgc["mission"]["items"]
        alts = [it["Altitude"] for it in items if "Altitude" in it]
        assert len(alts) > 2 and alts == pytest.approx([1500.0] * len(alts))  # the file's altitude, m
    m = str(area / "mission.toml")
    assert cli.main(["mission", "check", m]) == 0
    assert cli.main(["mission", "run", m, "--out", str(area / "run")]) == 0
    assert (area / "run" / "flown_plan.json").exists()


def test_targets_follow_the_file_prior(area):
    sc = get_scenario(str(area / "area" / "area.toml"))
    assert sc.prior.effective_shares(sc.world) == pytest.approx(FILE_PRIOR, rel=1e-12)
    n = 20_000
    ts = sc.sample_targets(n, np.random.default_rng(7))
    _assert_shares(ts.class_index, list(ts.classes), FILE_PRIOR)
    cts = sample_targets_counter(sc.world, np.arange(n), sc.times[:2], 7, prior=sc.prior, motion=sc.motion)
    _assert_shares(cts.class_index, list(cts.classes), FILE_PRIOR)
    # the mission draws its true targets and plans on the file's prior too
    ms = mission_scenario(load_mission(area / "mission.toml"))
    assert ms.prior.shares == sc.prior.shares and ms.motion.speeds == {}


def test_a_geotiff_raster_prior_is_resampled_onto_the_map(area):
    import rasterio
    from rasterio.transform import from_origin

    # 60 m cells over the 30 m map, in its CRS: the east half (x >= 4,500 m) weighs 3, the west half 1
    a = np.ones((100, 150), np.float32)
    a[:, 75:] = 3.0
    with rasterio.open(area / "area" / "weights.tif", "w", driver="GTiff", height=100, width=150, count=1,
                       dtype="float32", crs="EPSG:32633",
                       transform=from_origin(500_010.0, 5_106_000.0, 60.0, 60.0)) as dst:
        dst.write(a, 1)
    text = AREA.replace("shares = { road = 0.5, forest = 0.3, open = 0.2 }", 'raster = "weights.tif"')
    (area / "area" / "raster.toml").write_text(text)
    sc = get_scenario(str(area / "area" / "raster.toml"))
    assert np.unique(sc.prior.weights).tolist() == [1.0, 3.0]
    n, p = 20_000, 0.75
    ts = sc.sample_targets(n, np.random.default_rng(2))
    cts = sample_targets_counter(sc.world, np.arange(n), sc.times[:2], 2, prior=sc.prior, motion=sc.motion)
    for x in (ts.positions[0, :, 0], cts.positions[0, :, 0]):
        assert abs(float(np.mean(x >= 4500.0)) - p) <= 4 * math.sqrt(p * (1 - p) / n)
    # a mission file inlining the raster prior over the same area
    (area / "m_raster.toml").write_text(MISSION + '\n[prior]\nraster = "area/weights.tif"\n')
    ms = mission_scenario(load_mission(area / "m_raster.toml"))
    assert ms.prior == sc.prior
