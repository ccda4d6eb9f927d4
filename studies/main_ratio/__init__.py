"""The main job's ``mpso-nlp`` plan against the informed ladder, on tuning targets (see ``run.py``)."""

from .run import VARIANTS, main, run_row

__all__ = ["VARIANTS", "main", "run_row"]
