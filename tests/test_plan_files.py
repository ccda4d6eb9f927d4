"""Plan files: every malformed field named, units applied, headings rebuilt from the arcs, rates respected."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from solvers.patterns import ladder_plan
from trajopt_sat.cli import main
from trajopt_sat.paths import check_plan
from trajopt_sat.planfile import headings_from_positions, plan_to_dict, read_plan, save_plan
from trajopt_sat.scenario import builtin_scenario


def _write(tmp_path, data, name="p.json"):
    f = tmp_path / name
    f.write_text(data if isinstance(data, str) else json.dumps(data))
    return f


GOOD = {"uavs": [{"t": [0, 10, 20], "x": [0, 1, 2], "y": [0, 0, 0]}]}


@pytest.mark.parametrize("data,match", [
    ({"uavs": 5}, "uavs must be a non-empty list of objects, got 5"),
    ({"uavs": []}, "uavs must be a non-empty list"),
    ({"uavs": [None]}, r"uavs\[0\] must be an object with t, x, y, got None"),
    ({"uavs": [{"t": None, "x": [0], "y": [0]}]}, r"uavs\[0\]\.t must be a non-empty list of numbers, got NoneType"),
    ({"uavs": [{"t": [0, None], "x": [0, 1], "y": [0, 1]}]}, r"uavs\[0\]\.t\[1\] must be a number, got None"),
    ({"uavs": [{"t": [0, 10], "x": [0, 1, 2], "y": [0, 1]}]}, "2 times, 3 x and 2 y: they must match"),
    ({"uavs": [{"t": [0, 10], "x": [0, 1], "y": [0, 1], "heading": [0]}]}, "1 headings for 2 samples"),
    ({"uavs": [{"t": [0, 10], "x": [0, 1], "y": [0, 1], "name": 7}]}, r"uavs\[0\]\.name must be a non-empty string"),
    ({**GOOD, "units": "m"}, "units must be an object like"),
    ({**GOOD, "units": {"length": "furlong"}}, r"units\.length = 'furlong'; one of"),
    ({**GOOD, "units": {"speed": "kt"}}, r"units\.speed: unknown unit kind"),
    ({**GOOD, "format": "qgc.plan/1"}, "format 'qgc.plan/1' is not 'trajopt_sat.plan/1'"),
    ([1, 2], "expected a JSON object with a 'uavs' list, got list"),
])
def test_bad_plan_files_name_the_field(tmp_path, data, match):
    with pytest.raises(ValueError, match=match):
        read_plan(_write(tmp_path, data))


def test_angle_unit_is_applied(tmp_path):
    sc = builtin_scenario("ch3", samples_per_hour=120)
    plan = ladder_plan(sc)
    d = plan_to_dict(plan)
    for u in d["uavs"]:
        u["heading"] = [math.degrees(h) for h in u["heading"]]
    d["units"]["angle"] = "deg"
    back = read_plan(_write(tmp_path, d))
    assert np.allclose(back.headings, plan.headings, atol=1e-12)
    assert check_plan(back, sc.vehicles, sc.bounds).ok


def test_headings_are_rebuilt_from_the_arcs_of_a_turning_path(tmp_path):
    sc = builtin_scenario("ch3", samples_per_hour=120)
    plan = ladder_plan(sc)  # turns at the end of every leg
    assert np.ptp(np.diff(plan.headings, axis=1)) > 0.05
    d = plan_to_dict(plan)
    for u in d["uavs"]:
        del u["heading"]
    f = _write(tmp_path, d)
    exact = read_plan(f, start_headings=[v.heading for v in sc.vehicles])
    assert np.allclose(exact.headings, plan.headings, atol=1e-9)
    assert check_plan(exact, sc.vehicles, sc.bounds).ok  # flyable at the speed and turn limits
    # without the start headings: exact too, since most consecutive steps turn alike (legs and steady turns)
    guess = read_plan(f)
    assert np.allclose(guess.headings, plan.headings, atol=1e-9)
    # a single arc
    psi = 0.3 + 0.02 * np.arange(6)
    r = 50.0 / 0.002
    xy = np.stack([r * np.sin(psi), -r * np.cos(psi)], axis=1)
    assert np.allclose(headings_from_positions(xy), psi, atol=1e-9)


def test_csv_heading_on_some_rows_only(tmp_path):
    text = "uav,t,x,y,heading\na,0,0,0,0\na,10,1,0,\n"
    with pytest.raises(ValueError, match="line 3 has a non-numeric value"):
        read_plan(_write(tmp_path, text, "p.csv"))


# the command line scores plans on the sensor's looks -----------------------------------------------

@pytest.fixture(scope="module")
def ch3_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rates")
    sc10 = builtin_scenario("ch3")  # the sensor looks every 10 s
    out = {}
    for name, rate in (("p10", 360), ("p30", 120), ("p5", 720)):
        sc = builtin_scenario("ch3", samples_per_hour=rate)
        out[name] = save_plan(ladder_plan(sc), d / f"{name}.json")
    out["scenario"] = sc10
    return out


def _g1(capsys, argv):
    code = main(argv)
    text = capsys.readouterr()
    return code, text


def test_plans_at_other_rates_are_scored_on_the_looks(ch3_files, capsys, tmp_path):
    vals = {}
    for name in ("p10", "p30", "p5"):
        j = tmp_path / f"{name}.m.json"
        code, _ = _g1(capsys, ["evaluate", str(ch3_files[name]), "--targets", "300", "--runs", "3",
                               "--json", str(j)])
        assert code == 0
        vals[name] = json.loads(j.read_text())
    # a plan at 5 s is scored every 10 s, not at every sample: the same looks as the 10 s plan
    assert vals["p5"]["observations"] == pytest.approx(vals["p10"]["observations"], rel=0.05)
    assert vals["p30"]["observations"] == pytest.approx(vals["p10"]["observations"], rel=0.05)


def test_plan_at_an_incompatible_rate_is_refused(tmp_path, capsys):
    sc = builtin_scenario("ch3").replace(dt=7.0, duration=7.0 * 600)
    f = save_plan(ladder_plan(sc), tmp_path / "p7.json")
    code, text = _g1(capsys, ["evaluate", str(f), "--targets", "50", "--runs", "1"])
    assert code == 2 and "samples every 7 s" in text.err and "looks every 10 s" in text.err


def test_plan_from_another_start_or_clock_is_refused(ch3_files, tmp_path, capsys):
    d = json.loads(ch3_files["p10"].read_text())
    d["uavs"][0]["x"] = [x + 3000.0 for x in d["uavs"][0]["x"]]  # metres: the file's length unit
    code, text = _g1(capsys, ["evaluate", str(_write(tmp_path, d, "moved.json")), "--targets", "50", "--runs", "1"])
    assert code == 2 and "starts 1.62 nmi from vehicle" in text.err
    d = json.loads(ch3_files["p10"].read_text())
    for u in d["uavs"]:
        u["t"] = [t + 600.0 for t in u["t"]]
    code, text = _g1(capsys, ["evaluate", str(_write(tmp_path, d, "late.json")), "--targets", "50", "--runs", "1"])
    assert code == 2 and "plan starts at t = 600 s; the scenario's clock starts at 0 s" in text.err
