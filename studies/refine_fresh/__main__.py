"""``python -m studies.refine_fresh [--quick] [--out DIR] [--seeds N] [--only LABEL ...]``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from studies.refine_fresh.run import main as _main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study; see :func:`studies.refine_fresh.run.main`."""
    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
