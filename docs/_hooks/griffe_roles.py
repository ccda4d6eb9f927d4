"""Griffe extension for the API reference: the docstrings' Sphinx roles shown as code.

The docstrings name other objects the Sphinx way (``:func:`trajopt_sat.geo.clip_lines```,
``:class:`~trajopt_sat.executor.RunStore```, ``:meth:`title <target>```). mkdocstrings renders Markdown, where
these would show as raw text: each becomes a code span of what Sphinx would display (the last component after
``~``, the title before ``<target>``). Loaded by mkdocs.yml (``extensions`` of the python handler).
"""

from __future__ import annotations

import re

from griffe import Extension

ROLE = re.compile(r":(?:[a-z]+:)?[a-z]+:`(?P<text>[^`]+)`")


def show_role(match: re.Match) -> str:
    text = match.group("text").strip()
    if text.endswith(">") and "<" in text:
        text = text[:text.index("<")].strip()
    elif text.startswith("~"):
        text = text[1:].rsplit(".", 1)[-1]
    return f"`{text}`"


def plain_roles(docstring: str) -> str:
    return ROLE.sub(show_role, docstring)


class SphinxRoles(Extension):
    def on_instance(self, *, obj, **kwargs) -> None:  # noqa: ARG002 - griffe's hook signature
        if obj.docstring is not None:
            obj.docstring.value = plain_roles(obj.docstring.value)
