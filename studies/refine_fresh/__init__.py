"""The NLP refiner on targets never used in planning: guide-set size, guide form, polish, mpso-nlp."""

from .run import CONFIGS, main, run_row

__all__ = ["CONFIGS", "main", "run_row"]
