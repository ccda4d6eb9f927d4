"""``python -m studies.ch3_examples --out DIR``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from studies.ch3_examples.study import main as _main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the Section 3.5 examples; see :func:`studies.ch3_examples.study.main`."""
    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
