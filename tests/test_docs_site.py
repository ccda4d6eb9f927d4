"""The documentation site's configuration and tools: nav pages exist, nothing is fetched, roles read as code."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / "_hooks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_nav_pages_exist_and_the_build_fetches_nothing():
    config = (ROOT / "mkdocs.yml").read_text()
    pages = re.findall(r":\s*([\w/.-]+\.md)\s*$|^\s*-\s*([\w/.-]+\.md)\s*$", config, flags=re.M)
    pages = [a or b for a, b in pages]
    assert len(pages) >= 20
    missing = [p for p in pages if not (ROOT / "docs" / p).is_file()]
    assert not missing, f"nav pages without a file: {missing}"
    assert re.search(r"^\s*font:\s*false", config, flags=re.M), "Material would load web fonts"
    assert "social" not in config and "privacy" not in config


@pytest.mark.parametrize("text, shown", [
    (":func:`trajopt_sat.geo.clip_lines`", "`trajopt_sat.geo.clip_lines`"),
    (":class:`~trajopt_sat.executor.RunStore`", "`RunStore`"),
    (":meth:`World.from_geotiff <trajopt_sat.world.World.from_geotiff>`", "`World.from_geotiff`"),
    (":py:data:`ETA_DEFAULT`, ``x`` and :math:`\\tau = \\rho`", "`ETA_DEFAULT`, ``x`` and `\\tau = \\rho`"),
    ("no role: a `code` span and time: 10 s", "no role: a `code` span and time: 10 s"),
])
def test_sphinx_roles_read_as_code(text, shown):
    pytest.importorskip("griffe")
    assert _tool("griffe_roles").plain_roles(text) == shown
