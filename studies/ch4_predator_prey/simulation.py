"""Exact event-driven predator–prey simulation of the seed's Section 4.5.

Model (SI units throughout)
---------------------------
* Prey: speed ``prey_speed`` (2.0 m/s), starts at distance ``d0`` from the
  predator with a uniform random heading; it turns to a fresh uniform random
  heading after exponential times of rate ``turn_rate`` λ (0.1 /s, mean 10 s).
* Predator: speed ``predator_speed`` (2.5 m/s). It plans at t = 0, at every
  prey turn and whenever its current plan ends. A plan lasts τ = ρ/λ and is a
  straight line at full speed. The predator knows the prey's current position
  and velocity and predicts straight-line motion over the plan.
* Capture: the first time the distance is ≤ ``capture_radius``.

Plan rule — what "minimise the distance at the end of the plan" means
-------------------------------------------------------------------------
With ``r = Q − P`` (prey minus predator) and ``u`` the prey velocity, the
predicted prey position at the plan end is ``Z = Q + uτ``.

* ``"intercept"`` (default). Let t* be the earliest time at which a
  full-speed predator can meet the predicted prey, ``|r + u t*| = v_p t*``
  (it always exists, the predator being faster). If t* ≤ τ the predator flies
  the collision course to the intercept point ``Q + u t*``: capture is
  absorbing, so under the prediction the distance at the plan end is zero,
  the minimum possible. If t* > τ no straight full-speed motion reaches ``Z``
  in time, and heading straight for ``Z`` minimises the predicted end
  distance (to |r + uτ| − v_pτ). Short horizons are thus close to pure
  pursuit (aim at where the prey is now), long ones to a full collision
  course computed as if the prey would never turn.
* ``"endpoint"``. Always head straight for ``Z``. When Z is reachable early
  the predator arrives before the prey and overshoots it (the literal
  minimiser of |P(τ) − Z| over full-speed straight lines, ignoring capture
  en route). Offered for comparison.

Exact integration
-----------------
Between events (prey turns, plan ends) both move in straight lines, so the
relative position is ``r0 + v_rel s`` and the capture time in the interval
is the smallest root of ``|r0 + v_rel s|² = R²``; there is no time step.
All runs of a block are advanced together one event at a time (numpy arrays
over runs), and finished runs are dropped from the working arrays.

Common random numbers
---------------------
The prey's motion does not depend on the predator, so one block of prey
histories (initial headings, turn gaps and headings) is drawn once and reused
for every ρ. Turn data are drawn in columns of ``_CHUNK`` turns, extended on
demand from the block's generator; column k is always drawn k-th, so the
histories are the same whichever ρ first needed them.

Censoring
---------
A run not captured by ``t_max`` stops there and is reported as censored; its
capture time enters the mean as ``t_max`` (the mean is then a lower bound).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

PlanRule = Literal["intercept", "endpoint"]

_CHUNK = 64  # prey turns drawn per extension of the prey histories


@dataclass(frozen=True)
class PursuitModel:
    """Parameters of the predator–prey model (SI units).

    Attributes
    ----------
    predator_speed : float
        m/s (seed: 2.5).
    prey_speed : float
        m/s (seed: 2.0).
    turn_rate : float
        λ, prey turns per second (seed: 0.1, mean 10 s between turns).
    capture_radius : float
        m; the seed does not state one. 1 m is 0.4 s of predator travel and
        small against every initial distance studied.
    t_max : float
        s; runs still going at ``t_max`` are censored.
    plan_rule : {"intercept", "endpoint"}
        How a plan minimises the predicted distance at its end (module docs).
    """

    predator_speed: float = 2.5
    prey_speed: float = 2.0
    turn_rate: float = 0.1
    capture_radius: float = 1.0
    t_max: float = 20_000.0
    plan_rule: PlanRule = "intercept"

    def __post_init__(self) -> None:
        for name in ("predator_speed", "prey_speed", "turn_rate", "capture_radius", "t_max"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        if self.predator_speed <= self.prey_speed:
            raise ValueError(
                f"predator_speed must exceed prey_speed, got {self.predator_speed!r} <= {self.prey_speed!r}"
            )
        if self.plan_rule not in ("intercept", "endpoint"):
            raise ValueError(f"plan_rule must be 'intercept' or 'endpoint', got {self.plan_rule!r}")


class PreyHistories:
    """Prey turn gaps and headings for a block of runs, extended on demand (common random numbers).

    ``gaps[i, k]`` (s) is the time from the prey's k-th heading to its
    (k+1)-th, ``headings[i, k]`` (rad) the k-th heading; heading 0 is the
    initial one.
    """

    def __init__(self, n_runs: int, turn_rate: float, rng: np.random.Generator) -> None:
        self._rng = rng
        self._rate = turn_rate
        self.n_runs = n_runs
        self.gaps = np.empty((n_runs, 0))
        self.headings = np.empty((n_runs, 0))
        self.extend_to(_CHUNK)

    def extend_to(self, n_cols: int) -> None:
        while self.gaps.shape[1] < n_cols:
            g = self._rng.exponential(1.0 / self._rate, size=(self.n_runs, _CHUNK))
            h = self._rng.uniform(0.0, 2.0 * np.pi, size=(self.n_runs, _CHUNK))
            self.gaps = np.concatenate([self.gaps, g], axis=1)
            self.headings = np.concatenate([self.headings, h], axis=1)


def _plan_velocity(
    rx: np.ndarray, ry: np.ndarray, ux: np.ndarray, uy: np.ndarray, tau: float, vp: float, vq: float, rule: PlanRule
) -> tuple[np.ndarray, np.ndarray]:
    """Predator velocity (m/s) for a new plan; r = prey − predator (m), u = prey velocity (m/s)."""
    zx = rx + ux * tau
    zy = ry + uy * tau
    zn = np.hypot(zx, zy)
    safe = np.where(zn > 0, zn, 1.0)
    wx = np.where(zn > 0, vp * zx / safe, 0.0)
    wy = np.where(zn > 0, vp * zy / safe, 0.0)
    if rule == "intercept":
        # earliest t with |r + u t| = vp t: (vq² − vp²) t² + 2 (r·u) t + |r|² = 0
        a = vq * vq - vp * vp  # < 0
        b = rx * ux + ry * uy
        c = rx * rx + ry * ry
        s = np.sqrt(b * b - a * c)
        denom = s - b
        tstar = np.where(denom > 0, c / np.where(denom > 0, denom, 1.0), 0.0)
        reach = (tstar <= tau) & (tstar > 0)
        ts = np.where(reach, tstar, 1.0)
        wx = np.where(reach, (rx + ux * ts) / ts, wx)
        wy = np.where(reach, (ry + uy * ts) / ts, wy)
    return wx, wy


@dataclass(frozen=True)
class BlockResult:
    """Capture times (s) of one block of runs for one ρ; ``censored`` marks runs stopped at t_max."""

    capture_time: np.ndarray
    censored: np.ndarray
    n_plans: np.ndarray


def simulate_block(prey: PreyHistories, d0: float, rho: float, model: PursuitModel) -> BlockResult:
    """Simulate every run of ``prey`` for horizon factor ``rho`` from initial distance ``d0`` (m).

    The predator starts at the origin, the prey at (d0, 0). Returns per-run
    capture times (s), censoring flags and the number of plans made.
    """
    if not (np.isfinite(d0) and d0 > 0):
        raise ValueError(f"d0 must be positive and finite, got {d0!r}")
    if not (np.isfinite(rho) and rho > 0):
        raise ValueError(f"rho must be positive and finite, got {rho!r}")
    vp, vq, R, tmax = model.predator_speed, model.prey_speed, model.capture_radius, model.t_max
    tau = rho / model.turn_rate
    n = prey.n_runs
    out_t = np.full(n, tmax)
    out_c = np.ones(n, dtype=bool)
    out_np = np.zeros(n, dtype=np.int64)

    idx = np.arange(n)
    px = np.zeros(n)
    py = np.zeros(n)
    qx = np.full(n, float(d0))
    qy = np.zeros(n)
    k = np.zeros(n, dtype=np.int64)  # index of the prey's current heading
    h = prey.headings[:, 0]
    ux = vq * np.cos(h)
    uy = vq * np.sin(h)
    t = np.zeros(n)
    t_turn = prey.gaps[:, 0].copy()
    wx, wy = _plan_velocity(qx - px, qy - py, ux, uy, tau, vp, vq, model.plan_rule)
    t_plan = np.full(n, tau)
    nplans = np.ones(n, dtype=np.int64)

    # already inside the capture radius at t = 0
    inside = np.hypot(qx - px, qy - py) <= R
    if np.any(inside):
        out_t[idx[inside]] = 0.0
        out_c[idx[inside]] = False
        out_np[idx[inside]] = 1
    keep = ~inside
    arrays = [idx, px, py, qx, qy, k, ux, uy, t, t_turn, wx, wy, t_plan, nplans]
    idx, px, py, qx, qy, k, ux, uy, t, t_turn, wx, wy, t_plan, nplans = (x[keep] for x in arrays)

    while idx.size:
        t_next = np.minimum(np.minimum(t_turn, t_plan), tmax)
        dt = t_next - t
        # capture within [t, t_next]: |r0 + v s|² = R², r0 = predator − prey, v = w − u
        r0x = px - qx
        r0y = py - qy
        vx = wx - ux
        vy = wy - uy
        a = vx * vx + vy * vy
        b = r0x * vx + r0y * vy
        c = r0x * r0x + r0y * r0y - R * R
        disc = b * b - a * c
        hit = (b < 0) & (disc >= 0) & (a > 0)
        sq = np.sqrt(np.where(hit, disc, 0.0))
        # smaller root, in the cancellation-free form c / (−b + sqrt(disc))
        s_hit = np.where(hit, c / np.where(hit, sq - b, 1.0), np.inf)
        cap = hit & (s_hit <= dt)
        if np.any(cap):
            out_t[idx[cap]] = t[cap] + s_hit[cap]
            out_c[idx[cap]] = False
            out_np[idx[cap]] = nplans[cap]
        timeout = ~cap & (t_next >= tmax)
        if np.any(timeout):
            out_np[idx[timeout]] = nplans[timeout]
        alive = ~(cap | timeout)
        if not np.all(alive):
            arrays = [idx, px, py, qx, qy, k, ux, uy, t, t_turn, wx, wy, t_plan, nplans, t_next, dt]
            idx, px, py, qx, qy, k, ux, uy, t, t_turn, wx, wy, t_plan, nplans, t_next, dt = (
                x[alive] for x in arrays
            )
            if not idx.size:
                break
        # advance to the event
        px = px + wx * dt
        py = py + wy * dt
        qx = qx + ux * dt
        qy = qy + uy * dt
        t = t_next
        turned = t_turn <= t
        if np.any(turned):
            k = np.where(turned, k + 1, k)
            need = int(k.max()) + 1
            if need >= prey.gaps.shape[1]:
                prey.extend_to(need + 1)
            hk = prey.headings[idx, k]
            ux = np.where(turned, vq * np.cos(hk), ux)
            uy = np.where(turned, vq * np.sin(hk), uy)
            t_turn = np.where(turned, t_turn + prey.gaps[idx, k], t_turn)
        # replan at a turn or at the end of the plan (one plan if both coincide)
        replan = turned | (t_plan <= t)
        nwx, nwy = _plan_velocity(qx - px, qy - py, ux, uy, tau, vp, vq, model.plan_rule)
        wx = np.where(replan, nwx, wx)
        wy = np.where(replan, nwy, wy)
        t_plan = np.where(replan, t + tau, t_plan)
        nplans = nplans + replan
    return BlockResult(capture_time=out_t, censored=out_c, n_plans=out_np)
