"""The Poisson planning horizon of the seed's Chapter 4: Figures 4.4, 4.8 and a Monte Carlo check of eq. 4.4."""

from .run import main

__all__ = ["main"]
