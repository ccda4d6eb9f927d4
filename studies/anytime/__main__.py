"""``python -m studies.anytime [--budgets S,...] [--seeds N,...] [--planners P,...] [--scenarios S,...] [--quick]
[--out DIR]``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from studies.anytime.run import main as _main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the anytime study; see :func:`studies.anytime.run.main`."""
    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
