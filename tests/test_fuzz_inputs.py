"""Fuzzing the boundary: any plan file and any command line ends in success or the project's own error.

Plan files: generated JSON values (and mutations of a valid plan) and CSV
texts -> ``read_plan`` returns a Plan or raises ValueError, nothing else.
Command lines: generated argument lists over the CLI's commands, options
and hostile values -> ``main`` returns 0 or 2 (or argparse exits with 2),
never another exception. Examples are bounded (counts below) and the work
per example is capped (``TRAJOPT_SAT_MAX_MEMORY``), so the tests run in CI.
"""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from solvers.patterns import ladder_plan
from trajopt_sat.cli import main
from trajopt_sat.planfile import plan_to_dict, read_plan, save_plan
from trajopt_sat.scenario import builtin_scenario

PLAN_EXAMPLES = 150
CSV_EXAMPLES = 100
CLI_EXAMPLES = 120
def FUZZ(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
KEYS = st.sampled_from(["format", "units", "uavs", "t", "x", "y", "heading", "name", "length", "time", "angle",
                        "m", "deg", "zzz"])
json_values = st.recursive(scalars, lambda kids: st.one_of(st.lists(kids, max_size=5),
                                                           st.dictionaries(KEYS, kids, max_size=5)), max_leaves=25)


@pytest.fixture(scope="module")
def valid_plan_dict():
    sc = builtin_scenario("ch3", samples_per_hour=12)
    return plan_to_dict(ladder_plan(sc))


def _read(tmp_path, text, suffix=".json"):
    f = tmp_path / f"fuzz{suffix}"
    f.write_text(text)
    try:
        read_plan(f)
    except ValueError:
        pass


@FUZZ(PLAN_EXAMPLES)
@given(data=json_values)
def test_any_json_value_reads_or_raises_valueerror(tmp_path, data):
    _read(tmp_path, json.dumps(data, allow_nan=True))


@FUZZ(PLAN_EXAMPLES)
@given(path=st.lists(st.sampled_from(["uavs", 0, 1, "t", "x", "y", "heading", "name", "units", "length",
                                      "angle", "format"]), min_size=1, max_size=3), value=json_values,
       delete=st.booleans())
def test_mutated_plan_reads_or_raises_valueerror(tmp_path, valid_plan_dict, path, value, delete):
    d = json.loads(json.dumps(valid_plan_dict))
    node = d
    for key in path[:-1]:
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            break
    try:
        if delete:
            del node[path[-1]]
        else:
            node[path[-1]] = value
    except (KeyError, IndexError, TypeError):
        pass
    _read(tmp_path, json.dumps(d, allow_nan=True))


@FUZZ(CSV_EXAMPLES)
@given(lines=st.lists(st.one_of(st.sampled_from(["uav,t,x,y", "uav,t,x,y,heading", "# length=nmi time=min",
                                                  "# angle=deg", "a,0,0,0", "a,10,1,0,0.5", "a,x,1,2", ",,,",
                                                  "b,0,nan,0", "a,0,inf,1,2"]),
                                st.text(max_size=20)), max_size=8))
def test_any_csv_reads_or_raises_valueerror(tmp_path, lines):
    _read(tmp_path, "\n".join(lines), ".csv")


# the command line ---------------------------------------------------------------------------------

VALUES = st.sampled_from(["0", "-1", "1", "2", "3", "1e9", "nan", "inf", "", "x", "10", "120", "99999999999",
                          "-0.5", "0.25"])


@pytest.fixture(scope="module")
def cli_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    plan = save_plan(ladder_plan(builtin_scenario("ch3", samples_per_hour=120)), d / "plan.json")
    (d / "bad.json").write_text('{"uavs": 5}')
    (d / "m.toml").write_text("[mission]\nduration = 1e9\n")
    return {"plan": str(plan), "bad": str(d / "bad.json"), "toml": str(d / "m.toml"), "dir": str(d),
            "out": str(d / "out.json"), "outdir": str(d / "outdir")}


def _argv(draw, files):
    cmd = draw(st.sampled_from(["evaluate", "plan", "planners", "mission-check", "export-ish", "unknown"]))
    if cmd == "evaluate":
        argv = ["evaluate", draw(st.sampled_from([files["plan"], files["bad"], files["dir"], "missing.json"]))]
        opts = ["--targets", "--runs", "--seed", "--scenario", "--json"]
    elif cmd == "plan":
        argv = ["plan", "--planner", draw(st.sampled_from(["ladder", "ladder-noprior", "nope"])),
                "--out", draw(st.sampled_from([files["out"], files["dir"], files["plan"]]))]
        opts = ["--rate", "--seed", "--scenario", "--option", "--iterations", "--particles"]
    elif cmd == "planners":
        argv, opts = ["planners"], ["-v", "--verbose"]
    elif cmd == "mission-check":
        argv, opts = ["mission", "check", draw(st.sampled_from([files["toml"], files["plan"], "missing.toml"]))], []
    elif cmd == "export-ish":
        argv, opts = ["evaluate"], []
    else:
        argv, opts = [draw(st.text(max_size=6))], []
    for _ in range(draw(st.integers(0, 3))):
        if not opts:
            break
        o = draw(st.sampled_from(opts))
        if o in ("-v", "--verbose"):
            argv.append(o)
        elif o == "--scenario":
            argv += [o, draw(st.sampled_from(["ch3", "park", "ch3-threats", "mars"]))]
        elif o == "--json":
            argv += [o, draw(st.sampled_from([files["out"], files["plan"], files["dir"]]))]
        elif o == "--option":
            argv += [o, draw(st.sampled_from(["spacing=0", "spacing=-1", "use_prior=true", "nokey", "=", "a=b"]))]
        else:
            argv += [o, draw(VALUES)]
    return argv


@FUZZ(CLI_EXAMPLES)
@given(data=st.data())
def test_any_command_line_ends_in_0_or_2(cli_files, monkeypatch, capsys, data):
    monkeypatch.setenv("TRAJOPT_SAT_MAX_MEMORY", "3e8")  # caps the work a generated request may ask for
    argv = _argv(data.draw, cli_files)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    capsys.readouterr()
    assert code in (0, 2), argv
    assert not math.isnan(float(code))
