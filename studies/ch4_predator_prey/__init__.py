"""Predator–prey check of the Poisson planning horizon (seed Sections 4.5–4.6)."""

from .run import main, run_study
from .simulation import PursuitModel, PreyHistories, simulate_block

__all__ = ["PreyHistories", "PursuitModel", "main", "run_study", "simulate_block"]
