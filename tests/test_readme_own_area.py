"""The README's "Your own area" section runs verbatim (so it cannot rot)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def own_area_code() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("\n## Your own area")
    end = text.find("\n## ", start + 1)
    section = text[start:end if end > 0 else None]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert blocks, "the README's 'Your own area' section has no python block"
    return "\n".join(blocks)


def test_readme_own_area_runs_verbatim(tmp_path):
    code = own_area_code()
    assert "Scenario.build" in code and "World.from_geotiff" in code
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "EPSG:32633" in r.stdout
    for name in ("plan.geojson", "plan_uav1.plan", "plan_uav2.plan", "plan_uav1.waypoints", "plan.kml"):
        assert (tmp_path / "my_area" / name).exists(), name
