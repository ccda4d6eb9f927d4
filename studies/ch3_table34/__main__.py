"""``python -m studies.ch3_table34 [--quick] [--out DIR] [--scheduler ADDR] [--workers N] [--seed S]``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from studies.ch3_table34.study import main as _main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the Table 3.4 study; see :func:`studies.ch3_table34.study.main`."""
    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
