"""``python -m studies.solver_comparison [--quick] [--out DIR]``."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from studies.solver_comparison.run import main as _main


def main(argv: Sequence[str] | None = None) -> int:
    """Run the solver comparison; see :func:`studies.solver_comparison.run.main`."""
    return _main(argv)


if __name__ == "__main__":
    sys.exit(main())
