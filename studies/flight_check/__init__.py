"""The flight check study: the toolkit's plans exported, flown in JSBSim and scored (``python -m studies.flight_check``)."""
