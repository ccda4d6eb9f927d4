"""Fresh-target gain of :func:`solvers.polish.polish`: ``python -m studies.polish_fresh``."""
