"""The README's Python examples run as written (in order, sharing one namespace)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_examples():
    assert len(python_blocks()) >= 4


def test_readme_is_a_front_door():
    """At most 300 lines; the rest lives on the documentation site, whose pages the README links to."""
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    for page in ("docs/getting-started.md", "docs/results/main-job.md", "docs/reference/cli.md"):
        assert f"]({page})" in text and (README.parent / page).is_file(), page
    assert "mkdocs serve" in text


@pytest.mark.slow
def test_readme_python_examples_run(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # anything an example writes lands here
    ns: dict = {"__name__": "__readme__"}
    for i, block in enumerate(python_blocks()):
        try:
            exec(compile(block, f"README.md python block {i + 1}", "exec"), ns)
        except Exception as exc:  # pragma: no cover - the message says which block
            raise AssertionError(f"README python block {i + 1} failed: {type(exc).__name__}: {exc}\n{block}") from exc
    out = capsys.readouterr().out
    assert "ladder" in out  # example 1's metrics table
    assert "max_iterations" in out  # example 2: the refiner stopped at its iteration limit, and said so
    assert "EPSG:32633" in out  # example 3: the GeoTIFF map keeps its CRS
