"""Scenario files: the round trip, errors with file, line and field, every ``--scenario`` taking a file, terrain clearance."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from trajopt_sat import cli, units
from trajopt_sat.mission import MissionFileError, load_mission
from trajopt_sat.mission.setup import mission_scenario
from trajopt_sat.scenario import Scenario, Threat, builtin_scenario, get_scenario
from trajopt_sat.scenario_file import ScenarioFileError
from trajopt_sat.sensors import DiskSensor
from trajopt_sat.targets import Motion, Prior, RasterPrior
from trajopt_sat.vehicles import Vehicle
from trajopt_sat.world import World

#: floats written in a file unit (degrees, nmi) and read back differ by a rounding of each conversion
REL = 1e-15


def _close(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=REL, abs_tol=1e-300)
    return a == b


def _fields(obj) -> dict:
    return {k: getattr(obj, k) for k in obj.__dataclass_fields__ if not k.startswith("_")}


def assert_same_scenario(a: Scenario, b: Scenario) -> None:
    wa, wb = a.world, b.world
    for k in ("terrain", "altitude", "road_mask"):
        assert np.array_equal(getattr(wa, k), getattr(wb, k)), k
    assert (wa.cell_size, wa.crs, wa.origin, len(wa.roads)) == (wb.cell_size, wb.crs, wb.origin, len(wb.roads))
    assert all(np.array_equal(x, y) for x, y in zip(wa.roads, wb.roads))
    assert len(a.vehicles) == len(b.vehicles)
    for va, vb in zip(a.vehicles, b.vehicles):
        assert _close(_fields(va), _fields(vb)), (va, vb)
    assert type(a.sensor) is type(b.sensor) and _close(_fields(a.sensor), _fields(b.sensor)), (a.sensor, b.sensor)
    assert type(a.prior) is type(b.prior) and _close(a.prior.shares, b.prior.shares)
    assert a.prior == b.prior if isinstance(a.prior, RasterPrior) else True
    assert _close(a.motion.speeds, b.motion.speeds)
    assert len(a.threats) == len(b.threats)
    for ta, tb in zip(a.threats, b.threats):
        assert _close(_fields(ta), _fields(tb))
    assert (a.name, a.duration, a.dt, a.n_steps, a.length_unit) == (b.name, b.duration, b.dt, b.n_steps, b.length_unit)
    assert (a.accel_var, a.velocity_prior_std) == (b.accel_var, b.velocity_prior_std)


@pytest.mark.parametrize("name", ["ch3", "ch3-threats", "park"])
def test_builtin_scenarios_round_trip(name, tmp_path):
    sc = builtin_scenario(name)
    text = sc.to_toml()
    assert 'map = "builtin:' in text
    assert_same_scenario(sc, Scenario.from_toml(text))
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    back = get_scenario(str(path))
    assert_same_scenario(sc, back)
    # the grid keywords every scenario factory takes
    short = get_scenario(str(path), samples_per_hour=120, duration_h=0.5)
    assert (short.dt, short.duration) == (30.0, 1800.0)


def _own_world() -> World:
    y, x = np.mgrid[0:40, 0:60]
    terrain = np.where(x < 20, 2, np.where(y < 15, 1, 5))
    return World.from_arrays(terrain, 100.0 + 5.0 * x, 250.0, roads=[np.array([[0.0, 5000.0], [14999.0, 5000.0]])],
                             name="own")


def test_own_scenario_round_trips_every_part(tmp_path):
    world = _own_world()
    world.save(tmp_path / "own.npz")
    team = [Vehicle("a", 30.0, 0.1, 900.0, (1000.0, 1000.0), heading=0.3),
            Vehicle("b", 22.5, 0.07, 1200.0, (14000.0, 9000.0), heading=-2.0)]
    sc = Scenario.build(World.load(tmp_path / "own.npz"), vehicles=team, prior={"road": 2.0, "forest": 1.0},
                        motion={"road": 12.0, "open": 1.5}, sensor=DiskSensor(radius=1500.0, pd_value=0.8,
                                                                                 sigma_value=20.0, period=20.0),
                        duration=2400.0, dt=20.0, threats=[Threat((5000.0, 5000.0), 800.0, 5.0, appears_at=600.0)],
                        name="mine", length_unit="km", accel_var=0.01, velocity_prior_std=4.0)
    text = sc.to_toml(map="own.npz")
    path = tmp_path / "mine.toml"
    path.write_text(text)
    back = Scenario.from_toml(path)  # own.npz is relative to the file's folder
    assert_same_scenario(sc, back)
    assert Scenario.from_toml(back.to_toml(map="own.npz"), base_dir=tmp_path).to_toml(map="own.npz") == text
    with pytest.raises(ValueError, match="not a built-in map: give map="):
        sc.to_toml()


BASE = """\
[scenario]
map = "builtin:park"
duration = 1800.0
length_unit = "mi"

[[vehicles]]
speed = 22.352
turn_rate = 6.0
altitude = 3000.0
start = [1.0, 1.0]

[sensor]
kind = "disk"
radius = 2.0
"""


@pytest.mark.parametrize("old,new,field,line,message", [
    ('map = "builtin:park"', 'map = "builtin:moon"', "scenario.map", 2, "unknown built-in map 'moon'"),
    ('map = "builtin:park"', 'map = "nowhere.tif"', "scenario.map", 2, "does not exist"),
    ("speed = 22.352", "speed = -3.0", "vehicles[0].speed", 7, "must be positive and finite, got -3.0"),
    ("altitude = 3000.0", "altitude = 2000.0", "vehicles[0].altitude", 9,
     r"vehicle 'uav1' altitude 2000 m is not above the terrain .* within its reach \(40233.6 m of flight\): it would "
     r"fly into terrain 2190.44 m high"),
    ("start = [1.0, 1.0]", "start = [1.0, 100.0]", "vehicles[0].start", 10, "outside the region"),
    ('kind = "disk"', 'kind = "radar"', "sensor.kind", 13, "must be one of camera, disk, got 'radar'"),
    ("radius = 2.0", "half_angle = 30.0", "sensor.half_angle", 14, "not a parameter of the definite-range"),
    ("radius = 2.0", "radius = 2.0\n[prior]\nshares = { lava = 1.0 }", "prior.shares", 16, "unknown class 'lava'"),
    ("radius = 2.0", 'radius = 2.0\n[motion]\nkind = "stationary"\nspeeds = { road = 1.0 }', "motion.speeds", 17,
     "stationary targets have no speeds"),
    ("radius = 2.0", 'radius = 2.0\n[motion]\nkind = "drifting"', "motion.kind", 16, "got 'drifting'"),
    ("radius = 2.0", "radius = 2.0\n[[threats]]\nposition = [1.0]\nradius = 1.0", "threats[0].position", 16,
     r"expected \[x, y\]"),
    ("radius = 2.0", "radius = 2.0\nwidth = 3", "sensor.width", 15, "unknown key"),
    ("duration = 1800.0", "duration = 1805.0", "scenario.duration", 3, "whole number"),
    ("duration = 1800.0", "duration = 1800.0\nturn_margin = 1.2", "scenario.turn_margin", 4,
     r"turn_margin must be a fraction in \[0, 1\) of the turn-rate limit, got 1.2"),
    ("radius = 2.0", "radius = 2.0\n[prior]\nshares = { forest = 1.0 }\n[extra]", "extra", 17, "unknown table"),
])
def test_bad_values_name_file_line_field_and_value(tmp_path, old, new, field, line, message):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace(old, new))
    with pytest.raises(ScenarioFileError, match=message) as e:
        Scenario.from_toml(path)
    assert (e.value.path, e.value.line, e.value.field) == (str(path), line, field), str(e.value)
    assert cli.main(["scenario", "check", str(path)]) == 2


def test_scenario_check_and_show(tmp_path, capsys):
    path = tmp_path / "park.toml"
    path.write_text(BASE)
    assert cli.main(["scenario", "check", str(path)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and ": OK: scenario 'park'" in out[0]
    assert cli.main(["scenario", "show", str(path)]) == 0
    out = capsys.readouterr().out
    for part in ("120 x 120 cells of 804.672 m", "CRS none", "vehicle uav1: 22.352 m/s, turn rate <= 6 deg/s",
                 "altitude 3000 m", "prior (shares as sampled", "motion: stationary", 'kind = "disk"',
                 "181 samples every 10 s", "duration 1800 s", "threats: 0"):
        assert part in out, part


# --------------------------------------------------------------------------- every --scenario takes a file

@pytest.fixture(scope="module")
def park_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sf") / "park_short.toml"
    path.write_text(builtin_scenario("park", duration_h=0.25).to_toml())
    return path


def test_plan_evaluate_export_run_take_a_scenario_file(park_file, tmp_path, capsys):
    plan = tmp_path / "plan.json"
    assert cli.main(["plan", "--planner", "mpso", "--scenario", str(park_file), "--out", str(plan),
                     "--iterations", "1", "--particles", "4"]) == 0
    assert cli.main(["evaluate", str(plan), "--scenario", str(park_file), "--runs", "2", "--targets", "50"]) == 0
    assert "CDP" in capsys.readouterr().out
    out = tmp_path / "plan.geojson"
    assert cli.main(["export", str(plan), "--scenario", str(park_file), "--format", "geojson", "--out", str(out),
                     "--crs", "EPSG:32633", "--origin", "450000", "5050000"]) == 0
    assert out.exists()
    run = tmp_path / "run"
    assert cli.main(["run", "--scenario", str(park_file), "--no-planner", "--quick", "--out", str(run)]) == 0
    assert "scenario park" in capsys.readouterr().out and (run / "table.txt").exists()


def test_a_missing_scenario_file_is_one_error_line(tmp_path, capsys):
    assert cli.main(["evaluate", "x.json", "--scenario", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.toml:0: file: no such file" in err[0]


# --------------------------------------------------------------------------- terrain clearance

def _valley() -> World:
    """Terrain from 100 m (west) to 617 m above sea level (east), 12 x 8 km."""
    alt = np.tile(np.linspace(100.0, 617.0, 60), (40, 1))
    return World.from_arrays(np.full((40, 60), 5), alt, 200.0, name="valley")


def test_altitude_under_the_terrain_it_reaches_is_refused():
    # was: 400 m over 617 m terrain passed (only the lowest terrain, 100 m, was checked)
    world = _valley()
    v = Vehicle("uav1", 20.0, 0.1, 400.0, (1000.0, 4000.0))
    with pytest.raises(ValueError, match=r"vehicles\[0\] \('uav1'\) altitude 400 m is not above the highest terrain "
                                         r"it can reach in 3600 s \(617 m above sea level\)"):
        Scenario.build(world, vehicles=[v], duration=3600.0)
    with pytest.raises(ValueError, match=r"vehicle 'uav1' altitude 400 m is not above the terrain \(altitudes 100 m "
                                         r"to 617 m above sea level\): it would fly into terrain 617 m high"):
        Scenario(name="v", world=world, vehicles=(v,), sensor=builtin_scenario("ch3").sensor, prior=Prior(),
                 motion=Motion({}), duration=3600.0, dt=10.0)
    # within reach only: 60 s at 20 m/s from the west edge reach 1.2 km, terrain below 400 m there
    ok = Scenario(name="v", world=world, vehicles=(replace(v, start=(100.0, 4000.0)),),
                  sensor=builtin_scenario("ch3").sensor, prior=Prior({"open": 1.0}), motion=Motion({}),
                  duration=60.0, dt=10.0)
    assert ok.vehicles[0].altitude == 400.0


def test_mission_check_refuses_the_issue_case(tmp_path):
    world = _valley()
    world.save(tmp_path / "valley.npz")
    text = f"""\
[mission]
duration = 1200.0
length_unit = "m"

[scenario]
name = "ch3"
map = "valley.npz"

[[vehicles]]
start = [1000.0, 4000.0]
altitude = 400.0
speed = 20.0

[[vehicles]]
start = [11000.0, 4000.0]
altitude = 800.0
speed = 20.0

[prior]
shares = {{ open = 1.0 }}

[planner]
name = "ladder"

[horizon]
policy = "none"

[targets]
count = 5
"""
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(MissionFileError, match=r"vehicles\[0\].altitude: vehicle 'uav1' altitude 400 m is not above "
                                               r"the terrain \(altitudes 100 m to 617 m above sea level\)"):
        load_mission(tmp_path / "m.toml")
    (tmp_path / "m.toml").write_text(text.replace("altitude = 400.0", "altitude = 700.0"))
    spec = load_mission(tmp_path / "m.toml")
    assert mission_scenario(spec).prior.shares == {"open": 1.0}  # the file's prior, not Chapter 3's


# --------------------------------------------------------------------------- mission files name a scenario file

def test_mission_with_a_scenario_file_and_inline_tables(park_file, tmp_path):
    base = f"""\
[mission]
duration = 600.0

[scenario]
file = "{park_file}"

[planner]
name = "ladder"

[horizon]
policy = "none"

[targets]
count = 3
"""
    (tmp_path / "m.toml").write_text(base)
    sc = mission_scenario(load_mission(tmp_path / "m.toml"))
    park = get_scenario(str(park_file))
    assert sc.prior.shares == park.prior.shares and sc.sensor == park.sensor and sc.duration == 600.0
    inline = base + """
[prior]
shares = { forest = 1.0 }

[motion]
kind = "moving"
speeds = { forest = 2.0 }

[sensor]
kind = "camera"
half_angle = 30.0
"""
    (tmp_path / "m2.toml").write_text(inline)
    sc = mission_scenario(load_mission(tmp_path / "m2.toml"))
    assert sc.prior.shares == {"forest": 1.0} and sc.motion.speeds == {"forest": 2.0}
    assert sc.sensor.kind == "camera" and sc.sensor.half_angle == pytest.approx(math.radians(30.0), rel=1e-15)
    (tmp_path / "m3.toml").write_text(base.replace('[scenario]\n', '[scenario]\nname = "park"\n'))
    with pytest.raises(MissionFileError, match=r"m3.toml:5: scenario.name: the scenario file names the scenario"):
        load_mission(tmp_path / "m3.toml")
    (tmp_path / "m4.toml").write_text(base.replace(str(park_file), "nope.toml"))
    with pytest.raises(MissionFileError, match=r"scenario.file: scenario file .*nope.toml' does not exist"):
        load_mission(tmp_path / "m4.toml")


def test_a_bad_scenario_file_is_reported_at_its_own_line(tmp_path):
    (tmp_path / "area.toml").write_text(BASE.replace("speed = 22.352", "speed = 0.0"))
    (tmp_path / "m.toml").write_text('[mission]\nduration = 600.0\n[scenario]\nfile = "area.toml"\n[planner]\n'
                                     'name = "ladder"\n[horizon]\npolicy = "none"\n[targets]\ncount = 1\n')
    with pytest.raises(MissionFileError, match=r"area.toml:7: vehicles\[0\].speed: must be positive"):
        load_mission(tmp_path / "m.toml")
    assert cli.main(["mission", "check", str(tmp_path / "m.toml")]) == 2


# --------------------------------------------------------------------------- a prior from a raster of weights

def test_raster_prior_round_trips_and_is_sampled_by_its_weights(tmp_path):
    world = _own_world()
    world.save(tmp_path / "own.npz")
    weights = np.ones(world.shape)
    weights[:, 30:] = 3.0  # the east half three times as likely
    weights[:2, :] = 0.0
    np.save(tmp_path / "w.npy", weights)
    v = Vehicle("a", 30.0, 0.1, 900.0, (1000.0, 1000.0))
    sc = Scenario.build(world, vehicles=[v], prior=RasterPrior(weights=weights), duration=1200.0)
    text = sc.to_toml(map="own.npz", prior_raster="w.npy")
    assert 'raster = "w.npy"' in text
    back = Scenario.from_toml(text, base_dir=tmp_path)
    assert_same_scenario(sc, back)
    assert back.density().sum() == pytest.approx(1.0, rel=1e-12)
    assert np.array_equal(back.density() > 0, weights > 0)
    # a cell's chance is its weight over the total: the east half 3/4 of the targets (4 binomial standard errors)
    n, p = 20_000, 0.75
    ts = back.sample_targets(n, np.random.default_rng(1))
    assert abs(float(np.mean(ts.positions[0, :, 0] >= 30 * 250.0)) - p) <= 4 * math.sqrt(p * (1 - p) / n)
    assert float(ts.positions[0, :, 1].min()) >= 2 * 250.0  # the rows of weight 0 get no target
    with pytest.raises(ValueError, match="give prior_raster="):
        sc.to_toml(map="own.npz")


@pytest.mark.parametrize("weights,message", [
    (np.ones((3, 3)), r"prior weights have shape \(3, 3\), map 'park' has \(120, 120\) cells"),
    (-np.ones((120, 120)), r"prior weights must be finite and >= 0, got -1.0 at row 0, column 0"),
    (np.zeros((120, 120)), "prior weights sum to zero"),
])
def test_bad_raster_priors_are_refused_at_their_line(tmp_path, weights, message):
    np.save(tmp_path / "w.npy", weights)
    path = tmp_path / "bad.toml"
    path.write_text(BASE + '[prior]\nraster = "w.npy"\n')
    with pytest.raises(ScenarioFileError, match=message) as e:
        Scenario.from_toml(path)
    assert (e.value.line, e.value.field) == (16, "prior.raster")
    path.write_text(BASE + '[prior]\nraster = "w.npy"\nshares = { forest = 1.0 }\n')
    with pytest.raises(ScenarioFileError, match="exactly one of shares"):
        Scenario.from_toml(path)


MISSION_SENSOR = ('[mission]\nduration = 600.0\n[scenario]\nname = "{name}"\n[planner]\nname = "ladder"\n'
                  '[horizon]\npolicy = "none"\n[targets]\ncount = 1\n[sensor]\n')


@pytest.mark.parametrize("name,table,message", [
    ("park", 'kind = "disk"\npd = 0.5\n', None),  # the park's own disk: no radius needed
    ("ch3", 'kind = "disk"\n', r"<mission>:11: sensor.radius: missing required key \(a new disk sensor"),
    ("park", 'kind = "camera"\nradius = 2.0\n', r"<mission>:13: sensor.radius: not a parameter of the camera"),
    ("ch3", "pd = 0.5\n", r"<mission>:12: sensor.pd: not a parameter of the camera sensor"),
])
def test_mission_sensor_kinds(name, table, message):
    from trajopt_sat.mission import parse_mission

    text = MISSION_SENSOR.format(name=name) + table
    if message is None:
        spec = parse_mission(text)
        sc = mission_scenario(spec)
        assert sc.sensor.kind == "disk" and sc.sensor.pd_value == 0.5 and sc.sensor.radius == 2 * units.MILE
    else:
        with pytest.raises(MissionFileError, match=message):
            parse_mission(text)
