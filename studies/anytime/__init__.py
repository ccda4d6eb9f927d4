"""Anytime planning: score against wall time for the toolkit's planners and the peer baselines."""
