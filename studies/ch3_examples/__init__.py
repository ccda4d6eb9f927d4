"""Section 3.5 examples: how G scores simple look schedules (Figures 3.1–3.6)."""

from studies.ch3_examples.study import ExamplesConfig, compute, main, p0_sensitivity, run, two_point_p0

__all__ = ["ExamplesConfig", "compute", "main", "p0_sensitivity", "run", "two_point_p0"]
