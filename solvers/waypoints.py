"""Waypoint grids and the geometric repair: waypoints flown into flyable paths.

The swarms (:mod:`solvers.pso`) and the NLP refiner (:mod:`solvers.nlp`)
both steer a team through waypoints due at given steps; this module is that
shared piece (:func:`trajopt_sat.vehicles.steer_to_waypoints` over a batch).
"""

from __future__ import annotations

import numpy as np

from trajopt_sat.planning import positive_int
from trajopt_sat.scenario import Scenario
from trajopt_sat.steering import steer_to_waypoints


def waypoint_steps(n_steps: int, every: int) -> np.ndarray:
    """(J,) steps at which the waypoints are due: ``min(every*(j+1), n_steps-1)``, no duplicates."""
    every = positive_int("waypoint_every", every)
    if n_steps < 2:
        raise ValueError(f"the scenario grid needs at least 2 steps, got {n_steps}")
    s = np.arange(every, n_steps - 1 + every, every)
    s = np.minimum(s, n_steps - 1)
    return np.unique(s).astype(np.int64)


def repair_geometric(scenario: Scenario, waypoints: np.ndarray, wp_steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fly waypoints (B, U, J, 2) m with :func:`steer_to_waypoints`.

    Returns positions (B, U, K, 2) m and headings (B, U, K) rad of flyable
    paths from each vehicle's start state.
    """
    wps = np.asarray(waypoints, dtype=float)
    B, U, J, _ = wps.shape
    team = scenario.team
    if U != len(team):
        raise ValueError(f"waypoints hold {U} UAVs, scenario {scenario.name!r} has {len(team)}")
    start = np.tile(team.starts, (B, 1))
    head = np.tile(team.headings, B)
    speed = np.tile(team.speeds, B)
    rate = np.tile(team.turn_rates, B)
    H, P = steer_to_waypoints(start, head, wps.reshape(B * U, J, 2), wp_steps, scenario.n_steps,
                              speed=speed, max_turn_rate=rate, dt=scenario.dt, bounds=scenario.bounds)
    return P.reshape(B, U, scenario.n_steps, 2), H.reshape(B, U, scenario.n_steps)


__all__ = ["waypoint_steps", "repair_geometric"]
