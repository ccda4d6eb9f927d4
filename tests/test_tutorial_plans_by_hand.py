"""The plans-by-hand tutorial's Python blocks run as written (in order, one namespace, in a temporary folder)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

PAGE = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "plans-by-hand.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)


@pytest.mark.slow
def test_plans_by_hand_tutorial_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    blocks = python_blocks()
    assert len(blocks) >= 5
    ns: dict = {"__name__": "__tutorial__"}
    for i, block in enumerate(blocks):
        try:
            exec(compile(block, f"plans-by-hand.md python block {i + 1}", "exec"), ns)
        except Exception as exc:  # pragma: no cover - the message says which block
            raise AssertionError(f"plans-by-hand.md python block {i + 1} failed: {type(exc).__name__}: {exc}\n"
                                 f"{block}") from exc
    out = capsys.readouterr().out
    assert "heli1: largest move" in out and "repaired lawnmower" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fixed.csv", "lawnmower.csv", "waypoints.csv"]
