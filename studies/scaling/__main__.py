"""``python -m studies.scaling [--quick] [--out DIR] [--only targets|vehicles|hours]``."""

from .run import main

if __name__ == "__main__":
    raise SystemExit(main())
