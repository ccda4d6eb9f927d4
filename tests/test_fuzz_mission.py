"""Fuzzing the mission-file reader: any text ends in success or ``MissionFileError`` (CLI exit 2), never another exception.

Three generators (hypothesis, bounded so the file runs in CI in well under a minute):

* ``test_mutated_missions_are_read_or_refused`` -- a valid mission with 1 to
  4 mutations: a key set to a value of any TOML type (huge, tiny, negative,
  NaN and infinite numbers, strings, arrays, tables), a key deleted, an
  unknown key added, a table deleted or replaced by a value
  (:data:`MUTATED_EXAMPLES` examples), through ``trajopt-sat mission check``;
* ``test_junk_text_is_refused`` -- random text, and random TOML-looking lines
  (:data:`JUNK_EXAMPLES` examples), through :func:`trajopt_sat.mission.load_mission`;
* ``test_checked_missions_run`` -- plausible numbers in the fields that
  size a mission (speeds, turn rates, altitudes, grids, counts,
  :data:`RUN_EXAMPLES` examples): whatever ``mission check`` accepts runs
  to the end (the check catches what the run would fail on).
"""

from __future__ import annotations

import copy
import json
import math
import re
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from trajopt_sat import cli, mission
from trajopt_sat.mission import MissionFileError
from trajopt_sat.mission.spec import _SCHEMA

MUTATED_EXAMPLES = 150
JUNK_EXAMPLES = 150
RUN_EXAMPLES = 20

BASE = """\
[mission]
name = "fuzz"
duration = 600.0
dt = 10.0
seed = 3

[scenario]
name = "ch3"

[[vehicles]]
start = [30.0, 24.0]
heading = 90.0

[[threats]]
position = [5.0, 55.0]
radius = 3.0
appears_at = 300.0

[sensor]
half_angle = 30.0

[objective]
importance = "constant"

[planner]
name = "ladder"
samples_per_hour = 120
targets = 30

[horizon]
policy = "fixed"
tau = 300.0

[events]
replan_on = ["detection"]

[targets]
count = 5
"""
BASE_DATA = tomllib.loads(BASE)

FUZZ = settings(deadline=5000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
                derandomize=True, database=None)


# --------------------------------------------------------------------------- TOML text from Python values

def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(data: dict) -> str:
    """A TOML text of ``data``: top-level values first, then ``[table]`` and ``[[array]]`` sections."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines += [f"{_key(a)} = {_value(b)}" for a, b in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for entry in v:
                lines.append(f"\n[[{_key(k)}]]")
                lines += [f"{_key(a)} = {_value(b)}" for a, b in entry.items()]
    return "\n".join(lines) + "\n"


def test_the_writer_round_trips():
    assert tomllib.loads(to_toml(BASE_DATA)) == BASE_DATA


# --------------------------------------------------------------------------- strategies

INTERESTING = ["ch3", "ch3-threats", "park", "mpso", "ladder", "trail", "poisson", "fixed", "greedy", "none",
               "detection", "uav_lost", "nmi", "km", "m", "decaying", "constant", "", "missing.npz"]
names = st.sampled_from(sorted({k for t in _SCHEMA.values() for k in t} | {"uavs", "speed", "x", "options"}))
scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-2**63, max_value=2**63 - 1),
    st.sampled_from([0, 1, 2, -1, 10**9, 10**12, 2**63 - 1]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, 1e9, 1e6, 0.5, 90.0, 3600.0, 5e-324]),
    st.text(max_size=8),
    st.sampled_from(INTERESTING),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(names, inner, max_size=3)), max_leaves=6)
tables = st.sampled_from(sorted(_SCHEMA) + ["uavs"])
#: the numbers that break arithmetic (overflow, underflow, division, huge allocations)
extremes = st.sampled_from([5e-324, 1e-300, 1e-9, 1e300, 1.7e308, math.inf, -math.inf, math.nan, 0, 0.0, -1, -1e9,
                            10**9, 10**18, 2**63 - 1, -2**63])


#: every (table, key) of the schema that holds a number
NUMERIC = sorted((t, k) for t, keys in _SCHEMA.items() for k, (types, _) in keys.items()
                 if types in (int, float) or (isinstance(types, tuple) and int in types))


@st.composite
def mutated(draw) -> dict:
    data = copy.deepcopy(BASE_DATA)
    for _ in range(draw(st.integers(1, 4))):
        table = draw(tables)
        kind = draw(st.sampled_from(["set", "set", "set", "number", "number", "delete_key", "delete_table",
                                     "table_value", "add_entry"]))
        if kind == "number":  # an extreme number in a numeric field
            table, key = draw(st.sampled_from(NUMERIC))
            entry = data.setdefault(table, [{}] if table in ("vehicles", "threats") else {})
            if isinstance(entry, list):
                entry = entry[0] if entry and isinstance(entry[0], dict) else {}
            if isinstance(entry, dict):
                entry[key] = draw(extremes)
            continue
        if kind == "delete_table":
            data.pop(table, None)
            continue
        if kind == "table_value":
            data[table] = draw(values)
            continue
        target = data.get(table)
        if isinstance(target, list):
            if not target or kind == "add_entry":
                target.append({})
            target = target[draw(st.integers(0, len(target) - 1))]
        if not isinstance(target, dict):
            target = data[table] = {}
        if kind == "add_entry" and isinstance(data.get(table), dict):
            kind = "set"
        key = draw(st.sampled_from(sorted(_SCHEMA.get(table, {}))) if _SCHEMA.get(table) and draw(st.booleans())
                   else names)
        if kind == "delete_key":
            target.pop(key, None)
        else:
            target[key] = draw(st.one_of(extremes, values))
    return data


def _check_cli(text: str, capsys) -> int:
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "m.toml"
        f.write_text(text)
        code = cli.main(["mission", "check", str(f)])
        err = capsys.readouterr().err
        assert code in (0, 2)
        if code == 2:
            assert re.match(rf"trajopt-sat: error: {re.escape(str(f))}:\d+: [^:\n]+: ", err), err
        return code


@settings(FUZZ, max_examples=MUTATED_EXAMPLES)
@given(data=mutated())
def test_mutated_missions_are_read_or_refused(data, capsys):
    _check_cli(to_toml(data), capsys)


junk_lines = st.lists(st.one_of(
    st.text(max_size=30),
    st.builds(lambda t: f"[{t}]", st.one_of(tables, st.text(max_size=6))),
    st.builds(lambda t: f"[[{t}]]", st.one_of(tables, st.text(max_size=6))),
    st.builds(lambda k, v: f"{k} = {v}", names, st.one_of(st.text(max_size=10), values.map(_value))),
), max_size=12).map("\n".join)


@settings(FUZZ, max_examples=JUNK_EXAMPLES)
@given(text=st.one_of(st.text(max_size=200), junk_lines, st.binary(max_size=64).map(lambda b: b.decode("latin-1"))))
def test_junk_text_is_refused(text):
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "m.toml"
        f.write_text(text, encoding="utf-8")
        try:
            mission.load_mission(f)
        except MissionFileError as exc:
            assert str(exc).startswith(f"{f}:")


RUN_FIELDS = st.fixed_dictionaries({}, optional={
    ("vehicles", "speed"): st.floats(1.0, 5000.0),
    ("vehicles", "turn_rate"): st.floats(0.01, 60.0),
    ("vehicles", "altitude"): st.floats(-100.0, 5e4),
    ("mission", "dt"): st.sampled_from([5.0, 10.0, 20.0, 30.0, 60.0, 300.0]),
    ("mission", "duration"): st.sampled_from([300.0, 600.0, 900.0, 1200.0]),
    ("planner", "samples_per_hour"): st.sampled_from([6.0, 12.0, 60.0, 120.0, 360.0, 720.0]),
    ("planner", "targets"): st.integers(1, 80),
    ("targets", "count"): st.integers(0, 30),
    ("horizon", "tau"): st.floats(1.0, 5000.0),
    ("sensor", "half_angle"): st.floats(0.5, 89.0),
    ("threats", "radius"): st.floats(0.01, 50.0),
})


@settings(FUZZ, max_examples=RUN_EXAMPLES, deadline=None)
@given(fields=RUN_FIELDS)
def test_checked_missions_run(fields):
    data = copy.deepcopy(BASE_DATA)
    for (table, key), v in fields.items():
        (data[table][0] if isinstance(data[table], list) else data[table])[key] = v
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "m.toml"
        f.write_text(to_toml(data))
        try:
            spec = mission.load_mission(f)
        except MissionFileError:
            return
        res = mission.run_mission(spec)
        assert res.metrics["flyable"]


@pytest.mark.parametrize("n", [MUTATED_EXAMPLES, JUNK_EXAMPLES, RUN_EXAMPLES])
def test_example_counts_are_bounded(n):
    assert 0 < n <= 200
