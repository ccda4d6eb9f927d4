"""Plans by hand: a lawnmower written along lanes and semicircles, refused with a message a user can act on,
repaired onto arcs with the smallest move (``trajopt-sat repair``, ``read_plan(..., repair=...)``); ``check_plan``
on a scenario checks the region; plans and warm starts on other time grids."""

from __future__ import annotations

import math
import re
import numpy as np
import pytest

from trajopt_sat.cli import main
from trajopt_sat.evaluation import evaluate
from trajopt_sat.paths import ARC_HINT, Plan, check_plan, plan_on_grid, resample_plan
from trajopt_sat.planfile import read_plan, repair_plan_file
from trajopt_sat.planning import Planner, PlanningProblem, Status
from trajopt_sat.repair import RepairError
from trajopt_sat.scenario import Scenario, get_scenario
from trajopt_sat.vehicles import Vehicle
from trajopt_sat.world import World


def lawnmower(start, heading, speed, dt, seconds, *, lane, radius, side):
    """Samples every ``dt`` s at ``speed`` along lanes (first along ``heading``) joined by semicircles.

    ``side`` +1 turns left, -1 right. The samples are spaced by arc length
    along the drawn figure, so a step that crosses from a lane into a
    semicircle is not one constant-rate arc.
    """
    d = np.array([math.cos(heading), math.sin(heading)])
    n = side * np.array([-d[1], d[0]])
    seg = lane + math.pi * radius
    out = []
    for k in range(int(round(seconds / dt)) + 1):
        i, r = divmod(speed * dt * k, seg)
        i = int(i)
        way = d if i % 2 == 0 else -d
        begin = np.asarray(start, float) + 2 * radius * i * n + (lane * d if i % 2 else 0.0)
        if r <= lane:
            out.append(begin + r * way)
        else:
            a = (r - lane) / radius
            centre = begin + lane * way + radius * n
            out.append(centre - radius * math.cos(a) * n + radius * math.sin(a) * way)
    return np.array(out)


def write_csv(path, names, tracks, dt, digits=None):
    rows = ["uav,t,x,y"]
    for name, xy in zip(names, tracks):
        for k, (x, y) in enumerate(xy):
            xs = repr(float(x)) if digits is None else f"{x:.{digits}f}"
            ys = repr(float(y)) if digits is None else f"{y:.{digits}f}"
            rows.append(f"{name},{dt * k!r},{xs},{ys}")
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture(scope="module")
def home():
    """A home-made 12 x 8 km map, one UAV at 22 m/s turning at most 3 deg/s, 30 min every 10 s."""
    world = World.from_arrays(np.zeros((80, 120), dtype=int), np.zeros((80, 120)), 100.0, name="home")
    uav = Vehicle("uav1", 22.0, math.radians(3.0), 500.0, (1000.0, 1000.0), math.pi / 2)
    return Scenario.build(world, vehicles=[uav], duration=1800.0)


@pytest.fixture(scope="module")
def home_csv(home, tmp_path_factory):
    v = home.vehicles[0]
    xy = lawnmower(v.start, v.heading, v.speed, home.dt, home.duration, lane=6000.0, radius=500.0, side=-1)
    return write_csv(tmp_path_factory.mktemp("home") / "lawnmower.csv", ["uav1"], [xy], home.dt), xy


# --- the messages ---------------------------------------------------------------------------------------------

def test_the_lawnmower_is_refused_with_the_distance_against_the_exact_arc(home, home_csv):
    """Was ``uav1: speed at sample 24: 21.911 (limit 22); ... and 250 more``."""
    path, xy = home_csv
    plan = read_plan(path, start_headings=[math.pi / 2])
    f = check_plan(plan, home)
    assert not f.ok
    first = f.violations[0]
    # the first lane is 6,000 m: the step from 270 s to 280 s crosses into the first semicircle
    assert (first.limit, first.index) == ("speed", 27)
    step = float(np.hypot(*(xy[28] - xy[27])))
    dpsi = plan.headings[0, 28] - plan.headings[0, 27]
    span = 22.0 * 10.0 * math.sin(dpsi / 2) / (dpsi / 2)
    assert first.value == pytest.approx(step, abs=1e-9) and first.bound == pytest.approx(span, abs=1e-9)
    text = f.summary()
    assert f"samples 27 and 28 (t = 270 s, 280 s) are {step:.6g} m apart" in text
    assert f"one constant-speed, constant-turn-rate arc at 22 m/s for 10 s (220 m)" in text
    assert f"spans {span:.6g} m" in text
    assert "`trajopt-sat repair PLAN --scenario S --out FIXED`" in text and "read_plan(..., repair=scenario)" in text
    assert text.count(ARC_HINT[1:40]) == 1  # said once, after the violations


def test_without_start_headings_the_message_shows_the_rebuilt_headings(home, home_csv):
    """Was ``speed at sample 0: 22 (limit 22)``: the samples are 220 m apart, but the headings rebuilt from
    positions that are not on arcs zig-zag, and the arc between them spans less."""
    path, xy = home_csv
    plan = read_plan(path)
    f = check_plan(plan, home)
    first = f.violations[0]
    assert (first.limit, first.index) == ("speed", 0)
    assert first.value == pytest.approx(220.0, abs=1e-9) and first.bound < 220.0 - 1e-3
    h = np.degrees(plan.headings[0, :2])
    assert f"turning {round(h[1] - h[0], 3):g} deg between their headings" in str(first)
    assert "rebuilt from the positions" in f.summary()


def test_the_cli_refuses_the_hand_plan_and_names_the_repair(capsys, tmp_path):
    sc = get_scenario("park")
    xy = [lawnmower(v.start, v.heading, v.speed, sc.dt, 1200.0, lane=8000.0, radius=1000.0, side=s)
          for v, s in zip(sc.vehicles, (-1, 1))]
    f = write_csv(tmp_path / "l.csv", [v.name for v in sc.vehicles], xy, sc.dt, digits=1)
    assert main(["evaluate", str(f), "--scenario", "park", "--targets", "10", "--runs", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "m apart; one constant-speed, constant-turn-rate arc at 22.352 m/s" in err
    assert "trajopt-sat repair PLAN --scenario S --out FIXED" in err


# --- the repair -----------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def park_lawnmower(tmp_path_factory):
    """The park at 360 samples/h: both helicopters on a hand-written 30 min lawnmower, 0.1 m figures, no headings."""
    sc = get_scenario("park")
    xy = [lawnmower(v.start, v.heading, v.speed, sc.dt, 1800.0, lane=8000.0, radius=1000.0, side=s)
          for v, s in zip(sc.vehicles, (-1, 1))]
    d = tmp_path_factory.mktemp("park")
    return sc, write_csv(d / "lawnmower.csv", [v.name for v in sc.vehicles], xy, sc.dt, digits=1), np.stack(xy)


def test_repair_cli_makes_the_park_lawnmower_flyable_within_5_m(park_lawnmower, tmp_path, capsys):
    sc, csv, xy = park_lawnmower
    assert not check_plan(read_plan(csv, start_headings=[v.heading for v in sc.vehicles]), sc.replace(
        duration=1800.0)).ok
    out = tmp_path / "fixed.csv"
    assert main(["repair", str(csv), "--scenario", "park", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    moves = {m[0]: (float(m[1]), float(m[2])) for m in
             re.findall(r"^(heli\d): largest move ([0-9.e+-]+) mi \(([0-9.e+-]+) m\)", text, flags=re.M)}
    assert set(moves) == {"heli1", "heli2"}
    for mi, m in moves.values():
        assert 0 < m <= 5.0 and mi == pytest.approx(m / 1609.344, rel=6e-3)
    assert "flyable ->" in text
    fixed = read_plan(out)
    cut = sc.replace(duration=1800.0)
    assert check_plan(fixed, cut).ok  # the region, the start state, the arcs
    moved = np.hypot(*(fixed.positions - xy).transpose(2, 0, 1))  # from the samples as drawn, before rounding
    assert moved.max() <= 5.0 + 0.071
    assert main(["evaluate", str(out), "--scenario", "park", "--targets", "50", "--runs", "1"]) == 0
    capsys.readouterr()
    # --max-move is in the scenario's length unit (miles): 0.0001 mi = 0.161 m
    assert main(["repair", str(csv), "--scenario", "park", "--out", str(tmp_path / "f2.csv"), "--max-move",
                 "0.0001"]) == 2
    assert "(more than 0.1609 m)" in capsys.readouterr().err


def test_read_plan_repair_matches_the_result_and_takes_waypoints(home, home_csv, tmp_path):
    path, xy = home_csv
    res = repair_plan_file(path, home)
    plan = read_plan(path, repair=home)
    assert np.allclose(plan.positions, res.plan.positions, atol=1e-9)
    assert check_plan(plan, home).ok and res.max_move <= 5.0
    d = np.hypot(*(plan.positions[0] - xy).T)
    assert res.moves[0].distance == pytest.approx(d.max(), abs=1e-9) and res.moves[0].index == int(np.argmax(d))
    # waypoints every 60 s on the same grid: the plan is still on the 10 s grid, near each waypoint
    wp = write_csv(tmp_path / "wp.csv", ["uav1"], [xy[::6]], 60.0)
    r2 = repair_plan_file(wp, home)
    assert r2.plan.dt == 10.0 and len(r2.plan.times) == 181 and check_plan(r2.plan, home).ok
    assert np.hypot(*(r2.plan.positions[0, ::6] - xy[::6]).T).max() == pytest.approx(r2.max_move, abs=1e-9)
    assert r2.max_move <= 5.0


def test_repair_names_the_vehicle_the_sample_and_why(home, home_csv, tmp_path, capsys):
    path, xy = home_csv
    far = xy.copy()
    far[12, 0] = 12_500.0  # east of the 12 km map
    f = write_csv(tmp_path / "out.csv", ["uav1"], [far], 10.0)
    with pytest.raises(RepairError, match=r"uav1 sample 12 \(t = 120 s\) is outside scenario 'home''s region: "
                                          r"x = 12500 m above x_max = 12000 m"):
        read_plan(f, repair=home)
    # semicircles of 150 m: the vehicle turns no tighter than 420 m
    tight = lawnmower((1000.0, 1000.0), math.pi / 2, 22.0, 10.0, 1800.0, lane=6000.0, radius=150.0, side=-1)
    f = write_csv(tmp_path / "tight.csv", ["uav1"], [tight], 10.0)
    with pytest.raises(RepairError, match=r"uav1 sample \d+ \(t = \d+ s\) would move [0-9.]+ m \(more than 110 m\)"
                                          r".*the turn at sample \d+ .* needs [0-9.]+ deg/s, and it turns at most 3 "
                                          r"deg/s \(a turn radius of at least 420.2 m\)"):
        repair_plan_file(f, home)
    # off the grid: times not multiples of 10 s
    g = tmp_path / "grid.csv"
    g.write_text("uav,t,x,y\nuav1,0,1000,1000\nuav1,15,1000,1330\nuav1,30,1000,1660\n")
    with pytest.raises(RepairError, match=r"sample 1 at t = 15 s is not on scenario 'home''s grid \(dt = 10 s from 0 s"
                                          r" to 1800 s \(181 samples\)\)"):
        read_plan(g, repair=home)
    # the limit on the move: m in Python, the scenario's unit on the command line
    with pytest.raises(RepairError, match=r"uav1 sample \d+ \(t = \d+ s\) would move 2.506 m \(more than 0.5 m\)"):
        repair_plan_file(path, home, max_move=0.5)
    with pytest.raises(ValueError, match="max_move must be a positive distance in m, got -1"):
        repair_plan_file(path, home, max_move=-1.0)
    # the command line: one line, exit 2
    sc = get_scenario("park")
    p = tmp_path / "p.csv"
    p.write_text("uav,t,x,y\nheli1,0,46671,8046.7\nheli1,10,46513,8204.8\nheli1,20,99000,8363\n"
                 "heli2,0,49889.7,8046.7\nheli2,10,50047.8,8204.8\nheli2,20,50205.8,8362.9\n")
    assert main(["repair", str(p), "--scenario", "park", "--out", str(tmp_path / "q.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("trajopt-sat: error: ") and "heli1 sample 2 (t = 20 s) is outside" in err
    assert not (tmp_path / "q.csv").exists() and sc.bounds[1] < 99000


# --- check_plan and the region --------------------------------------------------------------------------------

def test_check_plan_on_a_scenario_always_checks_the_region(home):
    v = home.vehicles[0]
    north = Plan.from_headings(home.vehicles, np.full((1, home.n_steps), v.heading), home.dt)  # 39.6 km north
    f = check_plan(north, home)
    assert not f.ok and f.region_checked and {x.limit for x in f.violations} == {"region"}
    assert "y_max = 8000 m" in f.summary()
    loose = check_plan(north, home.vehicles)  # vehicles without bounds: no region, and it says so
    assert loose.ok and not loose.region_checked and "the region was not checked" in loose.summary()
    assert not check_plan(north, home.vehicles, home.bounds).ok
    with pytest.raises(ValueError, match="not the scenario's"):
        check_plan(north, home, (0.0, 1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="plan is not flyable: uav1: region"):
        evaluate(north, home, home.sample_targets(10, np.random.default_rng(0)))


# --- other time grids -----------------------------------------------------------------------------------------

class _Echo(Planner):
    """Returns its warm start (scored by the evaluator on the problem's grid)."""

    name = "tp-echo"
    takes_warm_start = True

    def _plan(self, problem, *, rng, warm_start, initial, termination, progress):
        return self._finish(self.name, problem, warm_start, Status.SUCCESS, [], 0.0, 0, 0)


@pytest.fixture(scope="module")
def grids():
    park = get_scenario("park", duration_h=1 / 3)  # 20 min, 10 s: 121 samples
    coarse = park.with_rate(120.0)  # 30 s: 41 samples
    k = np.arange(coarse.n_steps)
    h = np.array([v.heading + 0.4 * np.sin(k / 5.0) for v in coarse.vehicles])  # turns of <= 2.3 deg/30 s
    plan30 = Plan.from_headings(coarse.vehicles, h, coarse.dt)
    assert check_plan(plan30, coarse).ok
    return park, coarse, plan30


def test_warm_start_on_a_nesting_grid_is_resampled_exactly(grids):
    park, coarse, plan30 = grids
    fine = PlanningProblem.sample(park, n_targets=30, n_guide=0, n_score=1)
    r = _Echo().plan(fine, warm_start=plan30)  # coarser: upsampled along its arcs
    assert len(r.plan.times) == 121 and check_plan(r.plan, park).ok
    assert np.allclose(r.plan.positions[:, ::3], plan30.positions, atol=1e-6)
    assert np.allclose(r.plan.positions, resample_plan(plan30, coarse.vehicles, 3).positions, atol=1e-9)
    back = _Echo().plan(PlanningProblem.sample(coarse, n_targets=30, n_guide=0, n_score=1), warm_start=r.plan)
    assert np.allclose(back.plan.positions, plan30.positions, atol=1e-6)  # finer, one rate per coarse step
    assert check_plan(back.plan, coarse).ok


def test_warm_start_on_another_grid_is_refused_naming_both(grids):
    park, coarse, plan30 = grids
    problem = PlanningProblem.sample(coarse, n_targets=30, n_guide=0, n_score=1)
    other = park.replace(dt=40.0)  # 31 samples of 40 s
    p40 = Plan.from_headings(other.vehicles, np.array([[v.heading] * other.n_steps for v in other.vehicles]), 40.0)
    with pytest.raises(ValueError, match=r"planner 'tp-echo': the warm start is on a grid of dt = 40 s from 0 s to "
                                         r"1200 s \(31 samples\) and the problem on a grid of dt = 30 s from 0 s to "
                                         r"1200 s \(41 samples\): they do not nest"):
        _Echo().plan(problem, warm_start=p40)
    longer = get_scenario("park", samples_per_hour=120.0, duration_h=0.5)
    p_long = Plan.from_headings(longer.vehicles, np.array([[v.heading] * longer.n_steps for v in longer.vehicles]),
                                30.0)
    with pytest.raises(ValueError, match=r"dt = 30 s from 0 s to 1800 s \(61 samples\) and the problem on a grid of "
                                         r"dt = 30 s from 0 s to 1200 s \(41 samples\)"):
        _Echo().plan(problem, warm_start=p_long)
    # a finer warm start that turns within a coarse step cannot be kept exactly
    fine = np.array([v.heading + 0.05 * np.sin(np.arange(park.n_steps)) for v in park.vehicles])
    wiggle = Plan.from_headings(park.vehicles, fine, park.dt)
    with pytest.raises(ValueError, match=r"keeping one sample in 3 for the grid of the problem .* is not one constant-rate arc per step"):
        _Echo().plan(problem, warm_start=wiggle)


def test_evaluate_resamples_a_nesting_plan_and_refuses_another_grid(grids):
    park, coarse, plan30 = grids
    ts = park.sample_targets(200, np.random.default_rng(3))
    up = evaluate(plan30, park, ts)  # 30 s plan on the 10 s looks: upsampled exactly
    ref = evaluate(resample_plan(plan30, coarse.vehicles, 3), park, ts)
    assert up.G == ref.G and up.detections == ref.detections
    fine = resample_plan(plan30, coarse.vehicles, 3)
    tc = coarse.sample_targets(200, np.random.default_rng(4))
    down = evaluate(fine, coarse, tc)  # 10 s plan scored at the 30 s looks: its own positions there
    assert down.G == pytest.approx(evaluate(plan30, coarse, tc).G, rel=1e-9)
    short = get_scenario("park", duration_h=1 / 6)
    with pytest.raises(ValueError, match=r"dt = 30 s from 0 s to 1200 s \(41 samples\) and the looks of scenario "
                                         r"'park' on a grid of dt = 10 s from 0 s to 600 s \(61 samples\)"):
        evaluate(plan30, short, short.sample_targets(10, np.random.default_rng(0)))
    assert plan_on_grid(plan30, coarse.vehicles, 30.0, 41) is plan30


def test_repair_takes_a_scenario_file(home, home_csv, tmp_path, capsys):
    """``--scenario`` goes through get_scenario: a scenario file of the home-made map works like a name."""
    path, xy = home_csv
    home.world.save(tmp_path / "home.npz")
    (tmp_path / "home.toml").write_text(home.to_toml(map="home.npz"))
    out = tmp_path / "fixed.json"
    assert main(["repair", str(path), "--scenario", str(tmp_path / "home.toml"), "--out", str(out)]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    m = re.match(r"uav1: largest move ([0-9.]+) m at sample (\d+)", line)
    assert m and float(m.group(1)) == pytest.approx(repair_plan_file(path, home).max_move, abs=0.005)  # 3 figures
    assert check_plan(read_plan(out), home).ok
