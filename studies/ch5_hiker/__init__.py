"""Chapter 5 of the seed: PSO and the modified PSO on the lost-hiker park (Figures 5.1-5.5)."""

from .run import HikerConfig, main, run_study

__all__ = ["HikerConfig", "main", "run_study"]
