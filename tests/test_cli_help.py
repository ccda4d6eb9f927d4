"""``--help`` shows each option's default, on every sub-command (any depth); the site's CLI page covers them all."""

from __future__ import annotations

import argparse
import importlib.util
from pathlib import Path

import pytest

from trajopt_sat.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def _hooks():
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "docs" / "_hooks" / "docs_hooks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _options_with_defaults(parser: argparse.ArgumentParser):
    for a in parser._actions:
        if a.option_strings and a.default not in (None, argparse.SUPPRESS) and a.default is not False \
                and not isinstance(a, argparse._HelpAction):
            yield a


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_every_subcommand_help_states_its_defaults():
    commands = list(_hooks().commands(build_parser()))
    assert {" ".join(p) for p, _, _ in commands} >= {"run", "evaluate", "plan", "planners", "mission run",
                                                      "mission check", "export"}
    checked = 0
    for path, parser, _ in commands:
        text = _flat(parser.format_help())
        for a in _options_with_defaults(parser):
            assert f"default: {a.default}" in text, f"{' '.join(path)} {a.option_strings[0]}: no default in --help"
            checked += 1
    assert checked >= 10


def test_help_keeps_own_wording_and_skips_flags(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["evaluate", "--help"])
    assert exit_.value.code == 0
    out = _flat(capsys.readouterr().out)
    assert "--targets TARGETS targets per run (default: 1000)" in out
    assert "--scenario SCENARIO default: ch3" in out
    assert "--workers WORKERS local worker processes (default 1: this one) " in out + " "  # no second default
    assert "(default: False)" not in out and "(default: None)" not in out


def test_cli_reference_page_covers_every_command_and_option():
    hooks = _hooks()
    parser = build_parser()
    page = hooks.on_page_markdown(f"# Command line\n\n{hooks.MARKER}\n", None, None, None)
    assert hooks.MARKER not in page
    for path, sub, _ in hooks.commands(parser):
        assert f"`{' '.join((parser.prog,) + path)}`" in page
        for a in sub._actions:
            for opt in a.option_strings:
                if opt not in ("-h", "--help"):
                    assert f"`{opt}" in page or f", {opt}" in page, f"{' '.join(path)} {opt} not on the page"
    assert "| `--targets TARGETS` | `1000` | targets per run |" in page
    assert "| `--planner PLANNER` | required |" in page


def test_a_page_without_the_marker_is_left_alone():
    hooks = _hooks()
    assert hooks.on_page_markdown("# Units\n", None, None, None) == "# Units\n"
