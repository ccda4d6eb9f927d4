"""``python -m studies.main_ratio [--quick] [--out DIR] [--seeds N] [--only LABEL ...]``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from studies.main_ratio.run import main as _main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study; see :func:`studies.main_ratio.run.main`."""
    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
