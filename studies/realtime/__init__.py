"""Real-time receding-horizon missions: G against the per-replan budget, with planning latency charged."""

from .run import main

__all__ = ["main"]
