"""``python -m studies.ch5_hiker [--quick] [--out DIR] [--seed S] [--seeds N]``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from studies.ch5_hiker.run import main as _main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the lost-hiker study; see :func:`studies.ch5_hiker.run.main`."""
    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
