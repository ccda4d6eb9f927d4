"""``python -m studies.flight_check [--quick] [--out DIR] [--only NAME ...] [--recompute]``."""

from __future__ import annotations

import sys

from studies.flight_check.run import main

if __name__ == "__main__":
    sys.exit(main())
