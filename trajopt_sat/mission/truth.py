r"""The truth simulation of a mission and the Kalman tracks fed by its measurements.

Truth. The true targets are :func:`trajopt_sat.targets.sample_targets` over
the whole mission grid (the scenario's prior and motion model) from the
mission seed; the planner never sees them. At every sample each live UAV
*looks*, by the evaluator's look model (:func:`trajopt_sat.looks.detect`): a
target inside its footprint (eq. 3.4, the UAV's altitude above the terrain
under the target) is detected with probability P_D (eq. 3.5-3.6), the
detection uniform of a look being the common random number
:func:`trajopt_sat.looks.look_uniforms` ``(seed, target id, step, UAV)``,
so the evaluator scoring the flown paths against the true targets sees
exactly the detections the mission saw. A detection yields a measurement
``z = true position + v``, ``v ~ N(0, sigma_v^2 I)`` with ``sigma_v`` from the
sensor model (the noise from the mission's own Generator).

Tracks. One nearly-constant-velocity Kalman filter (system 3.3,
:class:`trajopt_sat.tracking.CVFilter`, Q = q I with the scenario's
``accel_var``) per detected target, state ``(x, vx, y, vy)``, run on the real
measurements. A track starts at its first measurement with covariance
``diag(sigma^2, s_v^2, sigma^2, s_v^2)`` (``s_v`` the scenario's
``velocity_prior_std``, the evaluator's convention); at later samples it is
predicted and then updated with every measurement of that sample (several
UAVs: sequential updates, equal to the information-form fusion).

Flown value. At every sample :math:`k` with :math:`I_{n,k} = P_{n,k}^{-1}`
after the updates,

.. math:: G = \sum_k \sum_n \alpha_{n,k} \lambda_k \operatorname{tr}(I_{n,k}),

:math:`\alpha = 1` or :math:`\eta^{d_{n,k}}` (``d`` looks before sample k),
:math:`\Phi_k = \sum_n \operatorname{tr}(I_{n,k})`; tr(I) = 0 before a
target's first detection. The covariance does not depend on the measured
values, so this G equals the evaluator's G of the flown paths against the
true targets (a check the tests make).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..looks import check_look_keys, detect
from ..scenario import Scenario
from ..targets import TargetSet
from ..tracking import ETA_DEFAULT, CVFilter


@dataclass(frozen=True)
class Look:
    """A detection at one sample: truth index ``n``, UAV index ``u``, measurement ``z`` (2,) m, variance (m^2)."""

    n: int
    u: int
    z: tuple[float, float]
    var: float


class Truth:
    """True targets and the look model (see the module docstring)."""

    def __init__(self, scenario: Scenario, targets: TargetSet | None, look_seed: int,
                 noise_rng: np.random.Generator) -> None:
        check_look_keys(len(scenario.vehicles), scenario.n_steps)
        self.scenario = scenario
        self.targets = targets
        self.look_seed = int(look_seed)
        self.rng = noise_rng
        self.r_max = scenario.max_detection_range()
        self._alt = scenario.team.altitudes

    @property
    def n(self) -> int:
        return 0 if self.targets is None else self.targets.n

    def looks(self, k: int, uav_xy: np.ndarray, alive: np.ndarray) -> list[Look]:
        """Detections at sample ``k`` by the live UAVs at ``uav_xy`` (U, 2) m."""
        ts = self.targets
        if ts is None:
            return []
        tp = ts.positions[k].astype(float)  # (N, 2)
        out: list[Look] = []
        for u in np.flatnonzero(alive):
            d2 = (tp[:, 0] - uav_xy[u, 0]) ** 2 + (tp[:, 1] - uav_xy[u, 1]) ** 2
            cand = np.flatnonzero(d2 < self.r_max * self.r_max)
            if cand.size == 0:
                continue
            hit, sig = detect(self.scenario.sensor, self.scenario.world, ts, self.look_seed, cand,
                              np.full(cand.size, k), np.full(cand.size, u), d2[cand], self._alt[u])
            for n, s in zip(cand[hit], sig):
                s = float(s)
                z = tp[n] + s * self.rng.standard_normal(2)
                out.append(Look(int(n), int(u), (float(z[0]), float(z[1])), s * s))
        return out


@dataclass
class Tracks:
    """Kalman tracks of the detected targets (module docstring); mutable, owned by one mission run."""

    scenario: Scenario
    n_steps: int
    importance: str = "constant"
    eta: float = ETA_DEFAULT
    time_factor: float = 1.0
    ids: list[int] = field(default_factory=list)  # truth index of each track
    x: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    P: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    looks_before: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    first_step: list[int] = field(default_factory=list)
    last_seen: list[int] = field(default_factory=list)
    history: list[list[tuple[int, float, float]]] = field(default_factory=list)

    def __post_init__(self) -> None:
        sc = self.scenario
        self.filter = CVFilter(sc.dt, sc.accel_var)
        self.v0 = sc.velocity_prior_std ** 2
        self.phi = np.zeros(self.n_steps)
        self.g = 0.0
        self.observations = 0
        self._index: dict[int, int] = {}

    @property
    def count(self) -> int:
        return len(self.ids)

    def step(self, k: int, looks: list[Look]) -> list[int]:
        """Predict every track to sample ``k``, apply ``looks``; returns truth indices detected for the first time."""
        if self.count:
            self.x, self.P = self.filter.predict(self.x, self.P)
        before = self.looks_before.copy()
        new: list[int] = []
        for lk in looks:
            z = np.asarray(lk.z)
            j = self._index.get(lk.n)
            if j is None:
                j = self.count
                self._index[lk.n] = j
                self.ids.append(lk.n)
                self.first_step.append(k)
                self.last_seen.append(k)
                self.history.append([])
                x0, P0 = self.filter.start(z, lk.var, self.v0)
                self.x = np.vstack([self.x, x0])
                self.P = np.concatenate([self.P, P0[None]])
                self.looks_before = np.append(self.looks_before, 0)
                before = np.append(before, 0)
                new.append(lk.n)
            else:
                self.x[j], self.P[j] = self.filter.update(self.x[j], self.P[j], z, lk.var)
                self.last_seen[j] = k
            self.looks_before[j] += 1
            self.observations += 1
        if self.count:
            tr = self.filter.information_trace(self.P)
            alpha = np.ones(self.count) if self.importance == "constant" else self.eta ** before
            self.phi[k] = float(tr.sum())
            self.g += float(self.time_factor * np.sum(alpha * tr))
            for j in range(self.count):
                self.history[j].append((k, float(self.x[j, 0]), float(self.x[j, 2])))
        return new

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Estimated positions (N, 2) m and velocities (N, 2) m/s of the tracks at the last sample."""
        return self.x[:, [0, 2]].copy(), self.x[:, [1, 3]].copy()


__all__ = ["Look", "Truth", "Tracks"]
