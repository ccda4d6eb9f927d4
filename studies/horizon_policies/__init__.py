"""Horizon policies in search-and-track missions (the seed's Section 6.2 future work)."""

from .run import main

__all__ = ["main"]
