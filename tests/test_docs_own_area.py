"""The tutorial ``docs/tutorials/own-area.md`` runs as written: its python blocks in order, in one namespace."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "tutorials" / "own-area.md"

pytest.importorskip("rasterio")


def test_own_area_tutorial_runs(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(), flags=re.S)
    assert len(blocks) >= 5
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", "\n".join(blocks)], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    out = r.stdout
    assert "prior (shares as sampled, on this map): road 50.00 %, forest 30.00 %, open 20.00 %" in out
    assert "vehicles[0].altitude: vehicle 'uav1' altitude 800 m is not above the terrain" in out
    assert (tmp_path / "my_area" / "plan_uav1.plan").exists()
    assert (tmp_path / "my_area" / "mission.toml").exists()
