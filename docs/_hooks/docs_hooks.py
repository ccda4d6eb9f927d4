"""MkDocs hook: the command-line reference, generated from ``trajopt_sat.cli.build_parser()``.

``docs/reference/cli.md`` holds the marker ``<!-- cli-reference -->``; at build time it is replaced by one
section per command and sub-command (any depth), each with its usage line and a table of its arguments:
a sub-command added to ``build_parser`` appears in the site without an edit here or in the page.
"""

from __future__ import annotations

import argparse
import os
from contextlib import contextmanager

MARKER = "<!-- cli-reference -->"
WIDTH = 100  # usage lines are wrapped at this width, whatever the terminal


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 - MkDocs hook signature
    if MARKER not in markdown:
        return markdown
    from trajopt_sat.cli import build_parser

    return markdown.replace(MARKER, render(build_parser()))


def commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = (), summary: str = ""):
    """Yield ``(path, parser, summary)`` for the parser and every sub-parser below it, depth first."""
    yield path, parser, summary
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield from commands(sub, path + (name,), helps.get(name, ""))


def render(parser: argparse.ArgumentParser) -> str:
    """The reference as Markdown: one section per command, its usage and an argument table."""
    return "\n".join(_section(parser.prog, path, sub, summary) for path, sub, summary in commands(parser))


def _section(prog: str, path: tuple[str, ...], parser: argparse.ArgumentParser, summary: str) -> str:
    title = " ".join((prog,) + path)
    level = "#" * min(2 + max(len(path) - 1, 0), 4)
    lines = [f"{level} `{title}`", ""]
    about = summary or parser.description or ""
    if about:
        lines += [_text(about), ""]
    with _columns(WIDTH):
        usage = parser.format_usage().strip()
    lines += ["```text", usage, "```", ""]
    rows = [_row(parser, a) for a in parser._actions if _documented(a)]
    if rows:
        lines += ["| argument | default | description |", "| --- | --- | --- |", *rows, ""]
    return "\n".join(lines)


def _documented(action: argparse.Action) -> bool:
    return not isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)) \
        and action.help is not argparse.SUPPRESS


def _row(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    if action.option_strings:
        name = ", ".join(action.option_strings)
        if action.nargs != 0:
            formatter = parser._get_formatter()
            name += " " + formatter._format_args(action, formatter._get_default_metavar_for_optional(action))
    else:
        name = action.metavar if isinstance(action.metavar, str) else action.dest
    required = action.required and bool(action.option_strings)
    if required:
        default = "required"
    elif action.default is None or action.default is argparse.SUPPRESS or action.nargs == 0:
        default = ""
    else:
        default = f"`{action.default}`"
    text = action.help % {**vars(action), "prog": parser.prog} if action.help else ""
    if action.choices and not isinstance(action, argparse._SubParsersAction):
        text = (text + "; " if text else "") + "one of " + ", ".join(f"`{c}`" for c in action.choices)
    return f"| `{name}` | {default} | {_text(text)} |"


def _text(text: str) -> str:
    """Help text as one table cell: no line breaks, pipes escaped."""
    return " ".join(str(text).split()).replace("|", "\\|")


@contextmanager
def _columns(width: int):
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
