"""Solver comparison: patterns, PSO, modified PSO, NLP refinement, against the CDP bound."""
