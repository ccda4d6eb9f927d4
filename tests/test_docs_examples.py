"""Every python block of the tutorials and the getting-started page runs as written.

Per page, in order, in one namespace, in a fresh interpreter whose working directory is a temporary folder
(``MPLBACKEND=Agg``): what a reader who pastes the blocks one after another into one session gets. Pages
added under ``docs/tutorials/`` are picked up without an edit here.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
# a fenced block opened by ```python or ```py (attributes after the language allowed), closed at its indent
FENCE = re.compile(r"^(?P<indent>[ \t]*)```(?:python|py)\b[^\n]*\n(?P<body>.*?)^(?P=indent)```", re.S | re.M)

DRIVER = '''
import json, sys, traceback

def main():
    page, blocks = json.load(open(sys.argv[1]))
    ns = {"__name__": "__main__"}
    for i, block in enumerate(blocks, 1):
        try:
            exec(compile(block, f"{page} python block {i}", "exec"), ns)
        except BaseException:
            print(f"{page}: python block {i} of {len(blocks)} failed:\\n{block}", file=sys.stderr)
            traceback.print_exc()
            sys.exit(1)

if __name__ == "__main__":  # worker processes a block starts import this file again
    main()
'''


def pages() -> list[Path]:
    return [DOCS / "getting-started.md", *sorted((DOCS / "tutorials").glob("*.md"))]


def python_blocks(text: str) -> list[str]:
    return [textwrap.dedent(m.group("body")) for m in FENCE.finditer(text)]


def test_python_blocks_are_found():
    text = "intro\n```python\nx = 1\n```\n- item\n\n    ```py title=\"b.py\"\n    y = x + 1\n    ```\n```sh\nls\n```\n"
    assert python_blocks(text) == ["x = 1\n", "y = x + 1\n"]


def test_pages_with_code():
    """The pages this test is for exist and hold python blocks (so the test below runs something)."""
    for name in ("getting-started.md", "tutorials/refine-your-path.md", "tutorials/large-evaluations.md"):
        assert python_blocks((DOCS / name).read_text()), f"docs/{name} has no python block"


@pytest.mark.slow
@pytest.mark.parametrize("page", pages(), ids=lambda p: str(p.relative_to(DOCS)))
def test_page_python_blocks_run(page: Path, tmp_path: Path):
    blocks = python_blocks(page.read_text())
    if not blocks:
        pytest.skip(f"{page.name} has no python block")
    work = tmp_path / "work"
    work.mkdir()
    (tmp_path / "driver.py").write_text(DRIVER)
    (tmp_path / "blocks.json").write_text(json.dumps([str(page.relative_to(ROOT)), blocks]))
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, str(tmp_path / "driver.py"), str(tmp_path / "blocks.json")], cwd=work,
                       env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-4000:]
    written = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert all(work in p.parents or p.parent == tmp_path for p in written), "a block wrote outside its folder"
