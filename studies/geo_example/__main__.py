"""``python -m studies.geo_example [--quick] [--out DIR] [--seed S]``."""

from __future__ import annotations

import sys

from studies.geo_example.run import main

if __name__ == "__main__":
    sys.exit(main())
