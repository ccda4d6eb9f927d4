"""The README's "your own area" example runs verbatim in a fresh interpreter (so it cannot rot)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def own_area_code() -> str:
    """The README's python block that reads a GeoTIFF map (it imports all it uses)."""
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    mine = [b for b in blocks if "World.from_geotiff" in b]
    assert len(mine) == 1, f"expected one README python block reading a GeoTIFF, found {len(mine)}"
    return mine[0]


def test_readme_own_area_runs_verbatim(tmp_path):
    code = own_area_code()
    assert "Scenario.build" in code and "World.from_geotiff" in code
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "EPSG:32633" in r.stdout
    for name in ("plan.geojson", "plan_uav1.plan", "plan_uav2.plan", "plan_uav1.waypoints", "plan.kml", "map.html"):
        assert (tmp_path / "my_area" / name).exists(), name
