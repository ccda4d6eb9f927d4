"""Scenarios: the world, the team, the sensor, the prior, threats and the clock.

Built-in scenarios (all SI inside; the seed's units converted here):

* ``"ch3"`` -- Section 3.6: 60 nmi square map, two UAVs from (1.25, 1.25) nmi
  and (58.75, 1.25) nmi, 9,842.5 ft (3,000 m) above sea level, 100 kt,
  turn rate <= 2 deg/s, camera every 10 s, a 2-hour mission at 360
  samples/h, targets per Tables 3.2-3.3.
* ``"ch3-threats"`` -- the same with six SAM sites (kill radius 3 nmi,
  G_m = 20,000) in the low-lying target-rich parts (eq. 3.2, Figure 3.13).
* ``"park"`` -- Section 5.4: the 60 x 60 mile park, two helicopters at
  50 mph for 2 hours, certain detection within 2 miles, a stationary hiker
  (trails 85 %, forest 11 %, campsites 4 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from . import units
from .sensors import CameraSensor, DiskSensor, Sensor
from .targets import HIKER_PRIOR, STATIONARY, Motion, Prior, TargetSet, sample_targets
from .vehicles import DEFAULT_TURN_MARGIN, Team, Vehicle, VehicleError, check_turn_margin, terrain_within
from .world import World


@dataclass(frozen=True)
class Threat:
    """A threat site: certain kill within ``radius`` m of ``position``; losing a UAV costs ``cost``."""

    position: tuple[float, float]
    radius: float
    cost: float = 20_000.0
    appears_at: float = 0.0

    def __post_init__(self) -> None:
        p = tuple(float(c) for c in self.position)
        if len(p) != 2 or not all(math.isfinite(c) for c in p):
            raise ValueError(f"threat position must be two finite coordinates, got {self.position!r}")
        if not (self.radius > 0 and math.isfinite(self.radius)):
            raise ValueError(f"threat radius must be positive, got {self.radius!r}")
        if not (self.cost >= 0 and math.isfinite(self.cost)):
            raise ValueError(f"threat cost must be >= 0, got {self.cost!r}")
        object.__setattr__(self, "position", p)

    def active(self, times) -> np.ndarray:
        """Whether the threat is active at ``times`` (s, any shape): ``t >= appears_at`` (to 1e-9 s)."""
        return np.asarray(times) >= self.appears_at - 1e-9

    def inside(self, points, times=None) -> np.ndarray:
        """Whether ``points`` (..., 2) m are strictly inside the kill radius (and, given ``times``, the threat active).

        ``times`` (s) broadcasts against ``points[..., 0]``, e.g. (K,) for
        positions (B, U, K, 2). This is the evaluator's loss test.
        """
        p = np.asarray(points, dtype=float)
        d2 = (p[..., 0] - self.position[0]) ** 2 + (p[..., 1] - self.position[1]) ** 2
        with np.errstate(over="ignore"):
            inside = d2 < np.square(np.float64(self.radius))  # a huge radius covers everything
        return inside if times is None else inside & self.active(times)


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything a planner and the evaluator need to know about a mission (immutable).

    duration : s; dt : s between samples (the sensor period by default).
    The time grid is ``t_k = k*dt``, ``k = 0..K`` with ``K = duration/dt``
    intervals: ``K + 1`` samples from the start state to the end of the
    mission, with a look at every sample. Grids whose rates differ by an
    integer factor nest exactly (120 and 360 samples/h: 241 and 721 samples),
    so a plan made at one rate is resampled to the other without a gap.
    """

    name: str
    world: World
    vehicles: tuple[Vehicle, ...]
    sensor: Sensor
    prior: Prior
    motion: Motion
    duration: float
    dt: float
    threats: tuple[Threat, ...] = ()
    accel_var: float = (units.NMI ** 2) / units.HOUR ** 4  # Q = I nmi^2/h^4, in m^2/s^4
    velocity_prior_std: float = 10.0  # m/s, velocity std per axis right after a first detection
    length_unit: str = "m"  # display unit for tables and figures
    turn_margin: float = DEFAULT_TURN_MARGIN  # fraction of each turn-rate limit planners keep in reserve
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ValueError("a scenario needs at least one vehicle")
        for name, v in (("duration", self.duration), ("dt", self.dt)):
            if not (math.isfinite(float(v)) and float(v) > 0):
                raise ValueError(f"scenario {name} must be positive and finite, got {v!r}")
        ratio = self.duration / self.dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 2:
            raise ValueError(f"scenario duration {self.duration!r} s must be a whole number (>= 2) of dt = {self.dt!r} s")
        if not isinstance(self.sensor, Sensor):
            missing = [m for m in dir(Sensor) if not m.startswith("_") and not hasattr(self.sensor, m)]
            raise TypeError(f"scenario sensor {self.sensor!r} does not implement trajopt_sat.sensors.Sensor "
                            f"(missing {', '.join(missing)})")
        for v in self.vehicles:
            if not isinstance(v, Vehicle):
                raise TypeError(f"scenario vehicles must be Vehicle objects, got {type(v).__name__} {v!r}")
            v.check_start(self.world.bounds)
            v.check_altitude(self.world.altitude, self.sensor, cell_size=self.world.cell_size,
                             reach=v.speed * float(self.duration))
            v.check_kinematics(self.world.bounds, float(self.dt))
        names = [v.name for v in self.vehicles]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicle names must be distinct, got {names}")
        if not (self.accel_var >= 0 and math.isfinite(self.accel_var)):
            raise ValueError(f"accel_var must be >= 0, got {self.accel_var!r}")
        if not (self.velocity_prior_std > 0 and math.isfinite(self.velocity_prior_std)):
            raise ValueError(f"velocity_prior_std must be positive, got {self.velocity_prior_std!r}")
        object.__setattr__(self, "vehicles", tuple(self.vehicles))
        object.__setattr__(self, "threats", tuple(self.threats))
        object.__setattr__(self, "turn_margin", check_turn_margin(self.turn_margin))

    @classmethod
    def build(cls, world: World, *, vehicles: Sequence[Vehicle], prior: Prior | dict | None = None,
              motion: Motion | dict | None = None, sensor: CameraSensor | DiskSensor | None = None,
              duration: float = units.HOUR, dt: float | None = None, threats: Sequence[Threat] = (),
              name: str | None = None, length_unit: str = "m",
              accel_var: float = (units.NMI ** 2) / units.HOUR ** 4,
              velocity_prior_std: float = 10.0, turn_margin: float = DEFAULT_TURN_MARGIN) -> "Scenario":
        """A scenario from its parts, on any map; every default is stated here (none comes from Chapter 3 silently).

        world : the map (:class:`~trajopt_sat.world.World`, e.g. from
            :meth:`World.from_geotiff` or :meth:`World.from_arrays`).
        vehicles : the team (required): :class:`~trajopt_sat.vehicles.Vehicle`
            objects with distinct names, starting inside the map, flying above
            the highest terrain they can reach in ``duration``.
        prior : where targets are: a :class:`~trajopt_sat.targets.Prior` or a
            dict of shares per class (terrain name or ``"road"``). Default:
            uniform over the map (each terrain's share is its share of the
            cells; no extra weight on roads).
        motion : how targets move: a :class:`~trajopt_sat.targets.Motion` or a
            dict of speeds (m/s) per class. Default: stationary targets.
        sensor : a :class:`~trajopt_sat.sensors.CameraSensor` or
            :class:`~trajopt_sat.sensors.DiskSensor`. Default: the downward
            camera of Section 3.6 (half-angle 51.0 deg, sigma_v = 1 m +
            0.005 dalt) taking a snapshot every ``dt``, with Table 3.1's P_D for
            desert, mountain and forest and, for the terrains Table 3.1 does
            not list (water, campsite, open), the open-ground (desert) values
            0.90 + 0.05 on a road.
        duration : s, default 3,600 (one hour).
        dt : s between samples; default: the sensor's period (10 s for the
            default sensor). ``duration`` must be a whole number of ``dt``.
        threats : :class:`Threat` sites, default none.
        name : default the map's name. length_unit : display unit of tables
            and figures, default ``"m"``.
        accel_var : the tracker's Q = accel_var I, m^2/s^4 (default 1 nmi^2/h^4,
            the seed's). velocity_prior_std : m/s per axis right after a
            first detection (default 10). turn_margin : the fraction of each
            vehicle's turn-rate limit the planners keep in reserve for the
            autopilot (default :data:`~trajopt_sat.vehicles.DEFAULT_TURN_MARGIN`;
            :meth:`Scenario.for_planning`).

        Raises ValueError naming the argument and the value.
        """
        from .sensors import default_camera
        from .world import TERRAIN_NAMES

        if not isinstance(world, World):
            raise ValueError(f"world must be a World, got {type(world).__name__} {world!r}"[:200])
        if isinstance(vehicles, Vehicle):
            vehicles = (vehicles,)
        try:
            vehicles = tuple(vehicles)
        except TypeError:
            raise ValueError(f"vehicles must be a sequence of Vehicle, got {vehicles!r}") from None
        if not vehicles:
            raise ValueError("vehicles must name at least one Vehicle, got an empty sequence")
        for i, v in enumerate(vehicles):
            if not isinstance(v, Vehicle):
                raise ValueError(f"vehicles[{i}] must be a Vehicle, got {type(v).__name__} {v!r}")
        if prior is None:
            counts = np.bincount(world.terrain.ravel().astype(np.int64), minlength=len(TERRAIN_NAMES))
            names = {c: n for n, c in TERRAIN_NAMES.items()}
            prior = Prior({names[c]: float(k) for c, k in enumerate(counts) if k > 0})
        elif isinstance(prior, dict):
            prior = Prior(dict(prior))
        elif not isinstance(prior, Prior):
            raise ValueError(f"prior must be a Prior or a dict of shares per class, got {prior!r}")
        if isinstance(motion, dict):
            motion = Motion(dict(motion))
        elif motion is None:
            motion = STATIONARY
        elif not isinstance(motion, Motion):
            raise ValueError(f"motion must be a Motion or a dict of speeds (m/s) per class, got {motion!r}")
        if dt is not None:
            if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
                raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
            dt = float(dt)
        if sensor is None:
            sensor = default_camera(dt if dt is not None else 10.0)
        elif not isinstance(sensor, (CameraSensor, DiskSensor)):
            raise ValueError(f"sensor must be a CameraSensor or a DiskSensor, got {sensor!r}")
        if dt is None:
            dt = float(sensor.period)
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (
                math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        ratio = duration / dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 2:
            raise ValueError(f"duration {duration!r} s must be a whole number (>= 2) of dt = {dt!r} s")
        for i, v in enumerate(vehicles):
            top = float(terrain_within(world.altitude, world.cell_size, v.start, v.speed * float(duration)).max())
            if v.altitude <= top:
                raise ValueError(f"vehicles[{i}] ({v.name!r}) altitude {v.altitude:g} m is not above the highest "
                                 f"terrain it can reach in {float(duration):g} s ({top:g} m above sea level)")
        threats = tuple(threats)
        for i, t in enumerate(threats):
            if not isinstance(t, Threat):
                raise ValueError(f"threats[{i}] must be a Threat, got {t!r}")
        if length_unit not in units.LENGTH_UNITS:
            raise ValueError(f"length_unit must be one of {sorted(units.LENGTH_UNITS)}, got {length_unit!r}")
        # a class of the prior absent from the map gets no targets (its share goes to the others);
        # none present at all is an error
        prior.effective_shares(world)
        return cls(name=world.name if name is None else str(name), world=world, vehicles=vehicles, sensor=sensor,
                   prior=prior, motion=motion, duration=float(duration), dt=dt, threats=threats,
                   accel_var=accel_var, velocity_prior_std=velocity_prior_std, length_unit=length_unit,
                   turn_margin=check_turn_margin(turn_margin))

    @property
    def n_steps(self) -> int:
        """Number of samples on the time grid (intervals + 1)."""
        return int(round(self.duration / self.dt)) + 1

    @property
    def times(self) -> np.ndarray:
        return self.dt * np.arange(self.n_steps)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.world.bounds

    @property
    def team(self) -> Team:
        """The vehicles as arrays (speeds, turn rates, altitudes, starts, headings)."""
        return Team(self.vehicles)

    def with_rate(self, samples_per_hour: float) -> "Scenario":
        """The same scenario sampled at ``samples_per_hour`` (e.g. 120 while optimising)."""
        if not (samples_per_hour > 0 and math.isfinite(samples_per_hour)):
            raise ValueError(f"samples_per_hour must be positive, got {samples_per_hour!r}")
        return replace(self, dt=units.HOUR / samples_per_hour, _cache={})

    def with_threats(self, threats: Sequence[Threat]) -> "Scenario":
        return replace(self, threats=tuple(threats), _cache={})

    def with_vehicles(self, vehicles: Sequence[Vehicle]) -> "Scenario":
        return replace(self, vehicles=tuple(vehicles), _cache={})

    def replace(self, **changes) -> "Scenario":
        changes.setdefault("_cache", {})
        return replace(self, **changes)

    def for_planning(self) -> "Scenario":
        """The scenario the planners plan on: each turn rate ``(1 - turn_margin) * max_turn_rate``.

        The autopilot that flies a plan needs turn rate left to win back its
        errors (a plan turning at the full limit leaves it none), so every
        planner (through :meth:`trajopt_sat.planning.Planner.plan`) plans on
        this view; :func:`~trajopt_sat.paths.check_plan` on the scenario
        itself still checks the vehicles' true limits. The view has
        ``turn_margin`` 0 (a view of the view is itself) and shares the
        scenario's cache. Raises ValueError naming ``turn_margin`` when the
        region is too small for the larger planning turn radius.
        """
        if self.turn_margin == 0.0:
            return self
        if "for_planning" not in self._cache:  # one view per scenario: planners' caches see one object
            try:
                view = replace(self, vehicles=tuple(v.with_turn_margin(self.turn_margin) for v in self.vehicles),
                               turn_margin=0.0, _cache=self._cache)
            except VehicleError as exc:
                raise ValueError(f"scenario {self.name!r} with turn_margin {self.turn_margin:g}: {exc}; "
                                 f"use a smaller turn_margin") from None
            self._cache["for_planning"] = view
        return self._cache["for_planning"]

    def density(self) -> np.ndarray:
        """(H, W) prior probability mass per cell (sums to 1)."""
        if "density" not in self._cache:
            self._cache["density"] = self.prior.density(self.world)
        return self._cache["density"]

    def sample_targets(self, n: int, rng, *, id_offset: int = 0) -> TargetSet:
        """``n`` targets from the prior, moved over this scenario's time grid."""
        return sample_targets(self.world, n, self.times, rng, prior=self.prior, motion=self.motion,
                              id_offset=id_offset)

    def sample_runs(self, runs: int, n: int, seed: int) -> TargetSet:
        """``runs`` independent sets of ``n`` targets as one set (split with ``.split(runs)``)."""
        return self.sample_targets(runs * n, np.random.default_rng(seed))

    def max_detection_range(self) -> float:
        alt = float(self.team.altitudes.max())
        return self.sensor.max_range(alt, float(self.world.altitude.min()))

    def length_factor(self) -> float:
        return units.length_factor(self.length_unit)

    @classmethod
    def from_toml(cls, path_or_text, *, base_dir=None, samples_per_hour: float | None = None,
                  duration_h: float | None = None) -> "Scenario":
        """A scenario from a scenario file (a path ending ``.toml``) or its TOML text.

        The format is in ``docs/reference/scenario-files.md``
        (:mod:`trajopt_sat.scenario_file`). Paths in the file are relative
        to its folder (for text: to ``base_dir``, default the working
        directory); ``samples_per_hour`` and ``duration_h`` replace its
        ``dt`` and ``duration``. Raises
        :class:`~trajopt_sat.scenario_file.ScenarioFileError` (a ValueError)
        naming the file, the line and the field.
        """
        from .scenario_file import read_scenario

        parts = read_scenario(path_or_text, base_dir=base_dir, samples_per_hour=samples_per_hour,
                              duration_h=duration_h)
        return parts.build(cls, Threat)

    def to_toml(self, map=None, prior_raster: str | None = None) -> str:
        """This scenario as a scenario file's text; :meth:`from_toml` reads it back to an equal scenario.

        ``map`` names the map in the file (a path, or a dict of the map keys
        such as ``{"map": "elevation.tif", "landcover": "landcover.tif"}``);
        a built-in map is named ``"builtin:ch3"`` / ``"builtin:park"`` by
        default. A prior of weights per cell
        (:class:`~trajopt_sat.targets.RasterPrior`) is written as
        ``raster = prior_raster``: save its weights there with
        ``numpy.save``. Raises ValueError for a map that is not built in
        without ``map``, a raster prior without ``prior_raster``, and a
        sensor other than the built-in ones.
        """
        from .scenario_file import scenario_to_toml

        return scenario_to_toml(self, map, prior_raster)


def ch3_vehicles() -> tuple[Vehicle, ...]:
    from .maps import CH3_STARTS

    alt = 3000.0  # 9,842.5 ft
    return tuple(
        Vehicle(name=f"uav{i + 1}", speed=100 * units.KNOT, max_turn_rate=2 * units.DEG, altitude=alt,
                start=tuple(s[:2]), heading=float(s[2]) if len(s) > 2 else math.pi / 2)
        for i, s in enumerate(CH3_STARTS)
    )


def ch3_scenario(*, threats: bool = False, samples_per_hour: float = 360.0, duration_h: float = 2.0) -> Scenario:
    """The Chapter 3 search-and-track scenario (Section 3.6)."""
    from .maps import builtin_map, threat_sites_ch3

    world = builtin_map("ch3")
    th: tuple[Threat, ...] = ()
    if threats:
        th = tuple(Threat(tuple(p), radius=3 * units.NMI, cost=20_000.0) for p in threat_sites_ch3(world, 6))
    return Scenario(
        name="ch3-threats" if threats else "ch3",
        world=world,
        vehicles=ch3_vehicles(),
        sensor=CameraSensor(),
        prior=Prior(),
        motion=Motion(),
        duration=duration_h * units.HOUR,
        dt=units.HOUR / samples_per_hour,
        threats=th,
        length_unit="nmi",
    )


#: m above sea level: the park's helicopters clear its highest terrain (2,487 m) by ~500 m; the definite-range
#: sensor sees the same from any altitude, so the altitude changes no score
PARK_ALTITUDE = 3000.0


def park_scenario(*, samples_per_hour: float = 360.0, duration_h: float = 2.0) -> Scenario:
    """The Chapter 5 lost-hiker scenario (Section 5.4)."""
    from .maps import PARK_STARTS, builtin_map

    world = builtin_map("park")
    vehicles = tuple(
        Vehicle(name=f"heli{i + 1}", speed=50 * units.MPH, max_turn_rate=6 * units.DEG, altitude=PARK_ALTITUDE,
                start=tuple(s[:2]), heading=float(s[2]) if len(s) > 2 else math.pi / 2)
        for i, s in enumerate(PARK_STARTS)
    )
    return Scenario(
        name="park",
        world=world,
        vehicles=vehicles,
        sensor=DiskSensor(radius=2 * units.MILE, period=units.HOUR / samples_per_hour),
        prior=Prior(dict(HIKER_PRIOR)),
        motion=STATIONARY,
        duration=duration_h * units.HOUR,
        dt=units.HOUR / samples_per_hour,
        length_unit="mi",
    )


BUILTIN = {
    "ch3": lambda **kw: ch3_scenario(**kw),
    "ch3-threats": lambda **kw: ch3_scenario(threats=True, **kw),
    "park": lambda **kw: park_scenario(**kw),
}


def builtin_scenario(name: str, **kwargs) -> Scenario:
    """A built-in scenario by name: ``ch3``, ``ch3-threats`` or ``park``."""
    try:
        make = BUILTIN[name]
    except KeyError:
        raise ValueError(f"unknown scenario {name!r}; built-in scenarios: {sorted(BUILTIN)}") from None
    return make(**kwargs)


# ---------------------------------------------------------------------------
# named scenarios beyond the built-in ones (studies and mission files name their scenario)

#: the entry-point group of scenario factories (``name = "module:factory"``)
SCENARIO_ENTRY_POINT_GROUP = "trajopt_sat.scenarios"
_SCENARIOS: dict = {}


def register_scenario(name: str, factory) -> None:
    """Add a named scenario at run time.

    ``factory(samples_per_hour=..., duration_h=...)`` returns a :class:`Scenario`
    (both keywords are passed by studies and mission files). A package adds
    its scenarios the same way through the ``trajopt_sat.scenarios`` entry
    points. A built-in name cannot be replaced.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"scenario name must be a non-empty string, got {name!r}")
    if name in BUILTIN:
        raise ValueError(f"scenario {name!r} is built in and cannot be replaced")
    if not callable(factory):
        raise TypeError(f"scenario factory for {name!r} must be callable, got {factory!r}")
    _SCENARIOS[name] = factory


def _scenario_entry_points() -> dict:
    from importlib import metadata

    eps = {}
    for ep in metadata.entry_points(group=SCENARIO_ENTRY_POINT_GROUP):
        eps.setdefault(ep.name, ep)
    return eps


def available_scenarios() -> list[str]:
    """Every scenario name: the built-in ones, the registered ones and the entry points'."""
    return sorted(set(BUILTIN) | set(_SCENARIOS) | set(_scenario_entry_points()))


def get_scenario(name: str, **kwargs) -> Scenario:
    """A scenario by name (built in, registered, or from an entry point) or from a scenario file, made with ``kwargs``.

    A ``name`` ending ``.toml`` (or a :class:`pathlib.Path`) is a scenario
    file (:meth:`Scenario.from_toml`; relative to the working directory);
    ``samples_per_hour`` and ``duration_h`` then replace its grid.
    """
    from .scenario_file import is_scenario_file

    if is_scenario_file(name):
        unknown = sorted(set(kwargs) - {"samples_per_hour", "duration_h"})
        if unknown:
            raise TypeError(f"get_scenario({str(name)!r}): unknown keyword(s) {unknown} for a scenario file")
        return Scenario.from_toml(name, **kwargs)
    if name in BUILTIN:
        return BUILTIN[name](**kwargs)
    if name not in _SCENARIOS:
        eps = _scenario_entry_points()
        if name not in eps:
            raise ValueError(f"unknown scenario {name!r}; available: {available_scenarios()}")
        _SCENARIOS[name] = eps[name].load()
    sc = _SCENARIOS[name](**kwargs)
    if not isinstance(sc, Scenario):
        raise TypeError(f"scenario factory {name!r} returned {type(sc).__name__}, not a Scenario")
    return sc
