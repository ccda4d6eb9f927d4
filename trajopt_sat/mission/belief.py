r"""The mission's belief about targets not yet detected: a gridded prior with negative information.

State. Per target class ``c`` (a terrain name, or ``"road"``) a mass array
``m_c`` over the map's cells, with :math:`\sum_c \sum_{cells} m_c = 1`: where an
undetected target is, given everything seen so far; and ``n_expected``
(:math:`\hat N`), the expected number of undetected targets. The initial
masses are the scenario's prior (each class's share spread uniformly over its
cells, :meth:`trajopt_sat.targets.Prior.density`).

Negative information (one look step). A cell whose centre lies inside a live
UAV's footprint (eq. 3.4 with the cell's altitude) is *covered*; a target of
class ``c`` there would have been detected with probability ``p_c`` (eq.
3.5-3.6: the terrain's P_D, plus the road bonus for the road class). After
the step, with no new detection of it, :math:`m_c \leftarrow m_c (1 - p_c)^{n}`
over covered cells (``n`` the number of UAVs covering the cell) and the masses
are renormalised. For a Poisson number of targets the undetected ones are
again Poisson with the thinned mean, so :math:`\hat N \leftarrow \hat N\,S`
with ``S`` the mass left before renormalising; for a fixed, known number
:math:`\hat N = N - \text{detected}`.

Motion (a simple diffusion). Targets move at their class speed ``s_c``
(Table 3.3) in a direction the belief does not know. Each class accumulates
elapsed time ``t_c``; once the displacement a target could have made,
:math:`\sigma = s_c t_c / \sqrt 2` per axis, reaches half a cell, its mass is
blurred with a Gaussian of that standard deviation, kept on the class's cells
(mass blurred off them is removed and the class's total restored, because
targets stay in their terrain) and ``t_c`` restarts. Stationary classes never
blur. This under-spreads straight-moving targets over long times (a random
walk of legs of half a cell); it is a documented simplification.

Planning targets. :meth:`Belief.sample` draws targets from the current masses
(class and cell by mass, uniform within the cell), gives each its class speed
and a uniform random heading, and moves it straight over the planning window,
reflecting at the region's edge (terrain under it looked up per step; road
targets get the road bonus).

Event rate. :meth:`Belief.event_rate` is
:func:`trajopt_sat.horizon.detection_event_rate` in ``mode="random"``
(Koopman's random search: the team's swept area rate
:math:`A' = \sum_u 2 \bar r_u v_u` spread over the region) with the current
density :math:`\sum_c m_c`, the mass-weighted P_D per cell and
``n_targets`` = :math:`\hat N`; ``\bar r_u`` is the footprint radius
averaged over the map's cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter

from ..horizon import detection_event_rate
from ..scenario import Scenario
from ..targets import ROAD, TargetSet
from ..vehicles import Vehicle


@dataclass
class Belief:
    """Mutable belief (owned by one mission run). See the module docstring."""

    scenario: Scenario
    classes: tuple[str, ...]
    mass: np.ndarray  # (C, H, W)
    masks: np.ndarray  # (C, H, W) bool
    pd: np.ndarray  # (C, H, W) detection probability of a target of the class in the cell when covered
    speeds: np.ndarray  # (C,) m/s
    n_expected: float
    poisson: bool
    elapsed: np.ndarray  # (C,) s since the class was last blurred

    @classmethod
    def from_prior(cls, scenario: Scenario, n_expected: float, *, poisson: bool) -> "Belief":
        world = scenario.world
        prior = scenario.prior
        shares = prior.effective_shares(world)
        all_masks = prior.class_masks(world)
        classes = tuple(shares)
        masks = np.stack([all_masks[c] for c in classes])
        class_mass = prior.class_mass(world)
        mass = np.stack([class_mass[c] for c in classes])
        pd = np.stack([
            scenario.sensor.detection_probability(world.terrain, np.full(world.shape, c == ROAD)) for c in classes
        ]).astype(float)
        speeds = np.array([scenario.motion.speed(c) for c in classes], dtype=float)
        return cls(scenario, classes, mass, masks, pd, speeds, float(n_expected), bool(poisson),
                   np.zeros(len(classes)))

    # ------------------------------------------------------------------ queries
    def density(self) -> np.ndarray:
        """(H, W) probability mass per cell of an undetected target (sums to 1, or 0 if nothing is left)."""
        return self.mass.sum(axis=0)

    def pd_cells(self) -> np.ndarray:
        """(H, W) mass-weighted detection probability per cell."""
        d = self.density()
        num = (self.mass * self.pd).sum(axis=0)
        return np.where(d > 0, num / np.where(d > 0, d, 1.0), 0.0)

    def sweep_rate(self, vehicles: tuple[Vehicle, ...]) -> float:
        """Team swept area rate A' = sum_u 2 r_u v_u (m^2/s), r_u the footprint radius averaged over the map."""
        alt = self.scenario.world.altitude
        total = 0.0
        for v in vehicles:
            r = float(np.mean(self.scenario.sensor.detection_range(v.altitude - alt)))
            total += 2.0 * r * v.speed
        return total

    def event_rate(self, vehicles: tuple[Vehicle, ...]) -> float:
        """Expected detection-event rate λ̂ (1/s) now (module docstring)."""
        if not vehicles or self.n_expected <= 0:
            return 0.0
        d = self.density()
        d = d / max(1.0, float(d.sum()))  # guards a sum of 1 + rounding
        return detection_event_rate(d, self.pd_cells(), self.scenario.world.cell_size ** 2,
                                    self.sweep_rate(vehicles), self.n_expected, mode="random")

    # ------------------------------------------------------------------ updates
    def covered(self, positions: np.ndarray, altitudes: np.ndarray) -> np.ndarray:
        """(H, W) int: how many of the UAVs at ``positions`` (U, 2) m cover each cell centre."""
        w = self.scenario.world
        sensor = self.scenario.sensor
        H, W = w.shape
        cs = w.cell_size
        out = np.zeros((H, W), dtype=np.int64)
        amin = float(w.altitude.min())
        for (x, y), h in zip(np.asarray(positions, dtype=float), np.asarray(altitudes, dtype=float)):
            r = sensor.max_range(float(h), amin)
            j0, j1 = max(0, int((x - r) // cs)), min(W, int((x + r) // cs) + 1)
            i0, i1 = max(0, int((y - r) // cs)), min(H, int((y + r) // cs) + 1)
            if j0 >= j1 or i0 >= i1:
                continue
            xs = (np.arange(j0, j1) + 0.5) * cs
            ys = (np.arange(i0, i1) + 0.5) * cs
            d = np.hypot(xs[None, :] - x, ys[:, None] - y)
            out[i0:i1, j0:j1] += sensor.visible(d, h - w.altitude[i0:i1, j0:j1])
        return out

    def look(self, positions: np.ndarray, altitudes: np.ndarray, *, detected_so_far: int,
             n_fixed: int | None) -> float:
        """Negative information of one step's looks; returns the mass fraction S left before renormalising."""
        if len(positions) == 0:
            return 1.0
        cov = self.covered(positions, altitudes)
        if cov.any():
            keep = (1.0 - self.pd) ** cov[None]
            self.mass *= keep
        s = float(self.mass.sum())
        if s > 0:
            self.mass /= s
        if self.poisson:
            self.n_expected *= s
        else:
            self.n_expected = float(max(0, (n_fixed or 0) - detected_so_far))
        return s

    def diffuse(self, dt: float) -> list[str]:
        """Advance the motion model by ``dt`` s; returns the classes blurred this step."""
        cs = self.scenario.world.cell_size
        self.elapsed += dt
        blurred = []
        for c in range(len(self.classes)):
            s = self.speeds[c]
            if s <= 0:
                continue
            sigma = s * self.elapsed[c] / math.sqrt(2.0)
            if sigma < 0.5 * cs:
                continue
            tot = float(self.mass[c].sum())
            self.elapsed[c] = 0.0
            if tot <= 0:
                continue
            b = gaussian_filter(self.mass[c], sigma / cs, mode="constant", truncate=3.0) * self.masks[c]
            bs = float(b.sum())
            if bs > 0:
                self.mass[c] = b * (tot / bs)
            blurred.append(self.classes[c])
        return blurred

    # ------------------------------------------------------------------ planning targets
    def sample(self, n: int, times: np.ndarray, rng: np.random.Generator, *, id_offset: int = 0) -> TargetSet | None:
        """``n`` planning targets drawn from the belief, moved straight over ``times`` (s, from 0); None if empty."""
        flat = self.mass.ravel()
        tot = float(flat.sum())
        if n < 1 or tot <= 0:
            return None
        w = self.scenario.world
        C, H, W = self.mass.shape
        pick = rng.choice(flat.size, size=int(n), p=flat / tot)
        c, rest = np.divmod(pick, H * W)
        i, j = np.divmod(rest, W)
        u = rng.random((n, 2))
        p0 = np.stack([(j + u[:, 0]) * w.cell_size, (i + u[:, 1]) * w.cell_size], axis=1)
        heading = rng.uniform(0.0, 2.0 * np.pi, size=n)
        speed = self.speeds[c]
        vel = speed[:, None] * np.stack([np.cos(heading), np.sin(heading)], axis=1)
        on_road = np.array([self.classes[k] == ROAD for k in c], dtype=bool)
        return moving_targets(self.scenario, p0, vel, times, on_road=on_road, speeds=speed, id_offset=id_offset)


def _reflect(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    span = hi - lo
    y = np.mod(x - lo, 2.0 * span)
    return lo + np.where(y > span, 2.0 * span - y, y)


def moving_targets(scenario: Scenario, p0: np.ndarray, vel: np.ndarray, times: np.ndarray, *,
                   on_road: np.ndarray | None = None, speeds: np.ndarray | None = None,
                   id_offset: int = 0) -> TargetSet:
    """Targets from ``p0`` (N, 2) m moving at ``vel`` (N, 2) m/s over ``times`` (K,) s, reflected at the region's edge.

    The terrain under each target is looked up per step; ``on_road`` (N,)
    defaults to the road mask at the start position.
    """
    w = scenario.world
    times = np.asarray(times, dtype=float)
    t = times - times[0]
    p0 = np.asarray(p0, dtype=float)
    vel = np.asarray(vel, dtype=float)
    n = p0.shape[0]
    xmax, ymax = w.width * (1 - 1e-9), w.height * (1 - 1e-9)
    px = _reflect(p0[None, :, 0] + t[:, None] * vel[None, :, 0], 0.0, xmax)
    py = _reflect(p0[None, :, 1] + t[:, None] * vel[None, :, 1], 0.0, ymax)
    P = np.stack([px, py], axis=-1).astype(np.float32)
    T = w.terrain_at(P.astype(float)).astype(np.int8)
    road = w.road_at(p0) if on_road is None else np.asarray(on_road, dtype=bool)
    sp = np.hypot(vel[:, 0], vel[:, 1]) if speeds is None else np.asarray(speeds, dtype=float)
    ids = np.arange(n, dtype=np.int64) + int(id_offset)
    return TargetSet(times=times, positions=P, terrain=T, on_road=road, ids=ids, speeds=sp)


__all__ = ["Belief", "moving_targets"]
