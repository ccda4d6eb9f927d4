"""The reader behind TOML input files (mission files and scenario files).

A file is parsed with :mod:`tomllib` and checked table by table against a
schema (table -> key -> (types, required)); every error is raised as
``FILE:LINE: field: message`` (:class:`MissionFileError` or a subclass).

Line numbers. :mod:`tomllib` reports line numbers for syntax errors only, so
the line of a value is found by scanning the source text: the table headers
(``[name]`` and ``[[name]]``, counting array-of-table entries) split the file
into sections, and the line of ``key`` is the first line of its section that
starts with ``key =`` (or ``"key" =``). A missing key is reported at its
table's header (line 1 when the whole table is missing); a key inside an
inline table (``options = {particles = 32}``) at the line of the inline
table's key. Dotted keys and multi-line strings that happen to contain
``key =`` could fool the scan; the field name in the message is always exact.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

# --------------------------------------------------------------------------- errors


class MissionFileError(ValueError):
    """A bad mission file (or scenario file, :class:`trajopt_sat.scenario_file.ScenarioFileError`): ``FILE:LINE: field: message``."""

    def __init__(self, path: str, line: int, fieldname: str, message: str) -> None:
        self.path = str(path)
        self.line = int(line)
        self.field = fieldname
        self.message = message
        super().__init__(f"{self.path}:{self.line}: {fieldname}: {message}")


# --------------------------------------------------------------------------- line finder

_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]\]?\s*(#.*)?$")


class _Lines:
    """Where tables and keys are in the source text (see the module notes)."""

    def __init__(self, text: str) -> None:
        self.sections: dict[tuple[str, int | None], int] = {}
        self.keys: dict[tuple[str, int | None], dict[str, int]] = {("", None): {}}
        counts: dict[str, int] = {}
        current: tuple[str, int | None] = ("", None)
        for ln, raw in enumerate(text.splitlines(), 1):
            m = _HEADER.match(raw)
            if m:
                name = m.group(2).replace('"', "").replace("'", "").strip()
                if m.group(1) == "[[":
                    idx = counts.get(name, 0)
                    counts[name] = idx + 1
                    current = (name, idx)
                else:
                    current = (name, None)
                self.sections.setdefault(current, ln)
                self.keys.setdefault(current, {})
                continue
            km = re.match(r"^\s*\"?([A-Za-z0-9_\-]+)\"?\s*=", raw)
            if km:
                self.keys[current].setdefault(km.group(1), ln)

    def table(self, table: str, index: int | None = None) -> int:
        return self.sections.get((table, index), self.sections.get((table, None), 1))

    def key(self, table: str, key: str, index: int | None = None) -> int:
        found = self.keys.get((table, index), {}).get(key)
        if found is not None:
            return found
        # a sub-table written inline in its parent: "[planner] options = {...}"
        if "." in table:
            parent, sub = table.rsplit(".", 1)
            ln = self.keys.get((parent, None), {}).get(sub)
            if ln is not None:
                return ln
        return self.table(table, index)


# --------------------------------------------------------------------------- the schema

_NUM = (int, float)


def _type_name(t) -> str:
    names = {int: "an integer", float: "a number", str: "a string", bool: "true or false", list: "an array",
             dict: "a table"}
    if isinstance(t, tuple):
        if t == _NUM:
            return "a number"
        return " or ".join(names.get(x, x.__name__) for x in t)
    return names.get(t, t.__name__)


class _Reader:
    """Checks a parsed file's tables against ``schema`` (table -> key -> (types, required)); errors of ``error``."""

    def __init__(self, path: str, text: str, schema: dict | None = None, error: type | None = None) -> None:
        self.path = path
        self.lines = _Lines(text)
        self.schema = schema
        self.error = error or MissionFileError

    def fail(self, table: str, key: str | None, message: str, index: int | None = None) -> MissionFileError:
        where = table if index is None else f"{table}[{index}]"
        fieldname = where if key is None else f"{where}.{key}"
        line = self.lines.table(table, index) if key is None else self.lines.key(table, key, index)
        return self.error(self.path, line, fieldname, message)

    def table(self, data: dict, table: str, index: int | None = None) -> dict:
        schema = self.schema[table]
        for k in data:
            if k not in schema:
                raise self.fail(table, k, f"unknown key; known keys: {', '.join(sorted(schema))}", index)
        for k, (types, required) in schema.items():
            if k not in data:
                if required:
                    raise self.fail(table, k, "missing required key", index)
                continue
            v = data[k]
            ok = isinstance(v, types) and not (isinstance(v, bool) and bool not in (types if isinstance(types, tuple) else (types,)))
            if not ok:
                raise self.fail(table, k, f"expected {_type_name(types)}, got {type(v).__name__} {v!r}", index)
        return data


def _toml_error_line(exc: tomllib.TOMLDecodeError) -> int:
    m = re.search(r"line (\d+)", str(exc))
    return int(m.group(1)) if m else 1


def _positive(r: _Reader, table: str, key: str, value, index=None, *, allow_zero: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise r.fail(table, key, f"must be {'non-negative' if allow_zero else 'positive'} and finite, got {value!r}", index)
    return v


def _finite(r: _Reader, table: str, key: str, value, index=None) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise r.fail(table, key, f"must be finite, got {value!r}", index)
    return v


def _pair(r: _Reader, table: str, key: str, value, f: float, index=None) -> tuple[float, float]:
    if len(value) != 2 or not all(isinstance(c, _NUM) and not isinstance(c, bool) for c in value):
        raise r.fail(table, key, f"expected [x, y] (two numbers), got {value!r}", index)
    x, y = (float(c) * f for c in value)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise r.fail(table, key, f"coordinates must be finite, got {value!r}", index)
    return x, y


def load_toml(text: str, source: str, error: type = MissionFileError) -> dict:
    """``text`` parsed as TOML; a syntax error raises ``error`` at its line (field ``syntax``)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(exc))
        raise error(source, _toml_error_line(exc), "syntax", msg) from None


def read_text(path, error: type = MissionFileError) -> str:
    """The text of the file ``path``; a missing or unreadable file raises ``error`` (line 0, field ``file``)."""
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise error(str(path), 0, "file", "no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error(str(path), 0, "file", f"cannot be read: {exc}") from None


def check_tables(data: dict, r: _Reader, required: tuple = (), arrays: tuple = ()) -> None:
    """Every table of ``data`` known to ``r.schema``, the ``required`` ones present, each checked by ``r.table``.

    ``arrays`` names the arrays of tables (``[[name]]``).
    """
    for k in data:
        if k not in r.schema:
            line = r.lines.table(k) if (k, None) in r.lines.sections or (k, 0) in r.lines.sections else r.lines.key("", k)
            raise r.error(r.path, line, k, f"unknown table; known tables: {', '.join(sorted(r.schema))}")
    for t in required:
        if t not in data:
            raise r.error(r.path, 1, t, f"missing required table [{t}]")
    for t in data:
        if t in arrays:
            if not isinstance(data[t], list) or not all(isinstance(e, dict) for e in data[t]):
                raise r.fail(t, None, f"expected an array of tables ([[{t}]])")
            for i, entry in enumerate(data[t]):
                r.table(entry, t, i)
        elif not isinstance(data[t], dict):
            raise r.error(r.path, r.lines.key("", t), t, "expected a table")
        else:
            r.table(data[t], t)
