"""Plans by hand: any track or waypoint list on a scenario's grid made flyable with the smallest move.

A hand-written plan (a lawnmower sampled along its lanes and semicircles, a
list of waypoints) rarely lies exactly on the arcs a fixed-wing vehicle
flies: between two samples the vehicle flies one arc at constant speed and
constant turn rate (:mod:`trajopt_sat.paths`). :func:`repair_tracks` moves
the samples onto such arcs as little as possible (least squares), from the
scenario's start states, inside its region and clear of its threats, and
reports the largest move per vehicle.

The solve itself is done by a *repairer*: a function ``fn(scenario,
waypoints, wp_steps) -> Plan`` (``waypoints`` (U, J, 2) m due at the steps
``wp_steps`` (J,) of the scenario's grid). The built-in one, ``"nlp"``, is
:func:`solvers.nlp.repair_plan` (the CasADi NLP). Like the planners it is
found by name through the entry-point group ``trajopt_sat.repairers`` and
loaded on demand, so this module imports nothing of :mod:`solvers`;
:func:`register_repairer` adds one at run time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from importlib import metadata
from typing import Callable, Sequence

import numpy as np

from . import units
from .paths import Plan, check_plan, grid_text, wrap_angle

#: the entry-point group repairers register under (``name = "module:function"``)
REPAIR_ENTRY_POINT_GROUP = "trajopt_sat.repairers"
_REPAIRERS: dict[str, Callable] = {}


class RepairError(ValueError):
    """A plan the repair cannot make flyable near its samples: which vehicle, which sample, why."""


@dataclass(frozen=True, eq=False)
class Track:
    """One vehicle's samples as written by hand (SI units): times (J,) s, positions (J, 2) m, headings or None."""

    name: str
    times: np.ndarray
    positions: np.ndarray
    headings: np.ndarray | None = None


@dataclass(frozen=True)
class Move:
    """The largest move of one vehicle's samples: ``distance`` m at sample ``index`` (time ``t`` s)."""

    vehicle: str
    distance: float
    index: int
    t: float


@dataclass(frozen=True, eq=False)
class RepairResult:
    """A repaired plan, the largest move per vehicle, the solve's wall time (s) and the file's length unit."""

    plan: Plan
    moves: tuple[Move, ...]
    seconds: float
    length_unit: str = "m"

    @property
    def max_move(self) -> float:
        """m: the largest move over the team."""
        return max(m.distance for m in self.moves)


def register_repairer(name: str, fn: Callable) -> None:
    """Add a repairer ``fn(scenario, waypoints, wp_steps) -> Plan`` under ``name`` at run time."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"repairer name must be a non-empty string, got {name!r}")
    if not callable(fn):
        raise TypeError(f"repairer {name!r} must be callable, got {fn!r}")
    _REPAIRERS[name] = fn


def get_repairer(name: str = "nlp") -> Callable:
    """The repairer registered as ``name`` (run time first, then the entry points)."""
    if name not in _REPAIRERS:
        eps = {ep.name: ep for ep in metadata.entry_points(group=REPAIR_ENTRY_POINT_GROUP)}
        if name not in eps:
            raise ValueError(f"unknown repairer {name!r}; available: {sorted(set(eps) | set(_REPAIRERS))} (the "
                             f"built-in one is an entry point of the {REPAIR_ENTRY_POINT_GROUP!r} group: install the "
                             "package, e.g. `pip install -e .`)")
        _REPAIRERS[name] = eps[name].load()
    return _REPAIRERS[name]


def repair_tracks(tracks: Sequence[Track], scenario, *, max_move: float | None = None, repairer: str = "nlp",
                  source: str = "<plan>", length_unit: str = "m") -> RepairResult:
    """The flyable plan nearest (least squares) to hand-written ``tracks`` on ``scenario``'s grid.

    tracks : one per vehicle of the scenario (matched by name when the names
        are the team's, else in order), all at the same times: whole multiples
        of ``scenario.dt`` from 0 to at most its duration -- every step (a
        track) or some of them (waypoints). The plan starts at the
        scenario's start state (position and heading; a sample at t = 0
        should be there, its distance from it counts as a move), ends at the
        last sample's time and takes the team's names. Headings in the tracks
        are not used.
    max_move : m, the largest move a sample may take (default: half the
        distance each vehicle flies in one step, ``v dt / 2``); farther is a
        :class:`RepairError`.
    repairer : the name of the solve (:func:`get_repairer`).

    Returns a :class:`RepairResult` whose plan passes
    :func:`~trajopt_sat.paths.check_plan` on the scenario (cut to the plan's
    end). Raises :class:`RepairError` naming the vehicle, the sample and why:
    a sample outside the region, off the grid, or moved farther than
    ``max_move`` (then with the likely cause: two samples farther apart than
    the vehicle flies between them, or a turn sharper than it can fly).
    """
    if max_move is not None and not (isinstance(max_move, (int, float)) and math.isfinite(max_move) and max_move > 0):
        raise ValueError(f"max_move must be a positive distance in m, got {max_move!r}")
    order = _match_team(tracks, scenario, source)
    steps = _grid_steps(order, scenario, source)
    sc = scenario.replace(duration=scenario.dt * int(steps[-1]))
    _check_region(order, sc, source)
    given = steps > 0
    wps = np.stack([tr.positions[given] for tr in order])
    t0 = time.perf_counter()
    plan = get_repairer(repairer)(sc, wps, steps[given])
    seconds = time.perf_counter() - t0
    feas = check_plan(plan, sc, tol=1e-6)
    if not feas.ok:
        raise RepairError(f"plan {source}: the repairer {repairer!r} returned a plan that is not flyable: "
                          f"{feas.summary(2)}")
    moves = []
    for tr, p, v in zip(order, plan.paths, sc.vehicles):
        d = np.hypot(*(p.positions[steps] - tr.positions).T)
        j = int(np.argmax(d))
        limit = 0.5 * v.speed * sc.dt if max_move is None else float(max_move)
        if d[j] > limit:
            raise RepairError(_too_far(tr, v, sc, j, float(d[j]), limit, source))
        moves.append(Move(v.name, float(d[j]), j, float(tr.times[j])))
    return RepairResult(plan, tuple(moves), seconds, length_unit)


def _match_team(tracks: Sequence[Track], scenario, source: str) -> list[Track]:
    """The tracks in the order of the scenario's vehicles (by name when they are the team's names)."""
    team = [v.name for v in scenario.vehicles]
    if len(tracks) != len(team):
        raise RepairError(f"plan {source} has {len(tracks)} UAVs, scenario {scenario.name!r} has {len(team)} "
                          f"({', '.join(team)})")
    by_name = {tr.name: tr for tr in tracks}
    if set(by_name) == set(team):
        return [by_name[n] for n in team]
    return list(tracks)


def _grid_steps(tracks: Sequence[Track], scenario, source: str) -> np.ndarray:
    """The grid steps (J,) of the tracks' common times, or RepairError naming the vehicle and the sample."""
    dt, n = scenario.dt, scenario.n_steps
    grid = grid_text(dt, n)
    first = tracks[0]
    for tr in tracks:
        t = np.asarray(tr.times, dtype=float)
        if t.shape != first.times.shape or not np.allclose(t, first.times, atol=1e-6):
            raise RepairError(f"plan {source}: {tr.name} is sampled at other times than {first.name}: every UAV "
                              "needs the same times")
        k = t / dt
        off = np.flatnonzero(np.abs(k - np.round(k)) > 1e-6 * np.maximum(1.0, np.abs(k)))
        if off.size:
            j = int(off[0])
            raise RepairError(f"plan {source}: {tr.name} sample {j} at t = {t[j]:g} s is not on scenario "
                              f"{scenario.name!r}'s grid ({grid}): times must be whole multiples of {dt:g} s")
    steps = np.round(np.asarray(first.times) / dt).astype(np.int64)
    bad = np.flatnonzero(np.diff(steps) <= 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise RepairError(f"plan {source}: sample {j} at t = {first.times[j]:g} s does not come after sample "
                          f"{j - 1} (t = {first.times[j - 1]:g} s): times must increase")
    if steps[0] < 0 or steps[-1] > n - 1:
        j = 0 if steps[0] < 0 else len(steps) - 1
        raise RepairError(f"plan {source}: sample {j} at t = {first.times[j]:g} s is outside scenario "
                          f"{scenario.name!r}'s grid ({grid})")
    if steps[-1] < 2:
        raise RepairError(f"plan {source} ends at t = {first.times[-1]:g} s: it needs at least two steps of "
                          f"{dt:g} s")
    return steps


def _check_region(tracks: Sequence[Track], scenario, source: str) -> None:
    """RepairError for the first sample outside the region (no flyable path passes there)."""
    xmin, xmax, ymin, ymax = scenario.bounds
    for tr, v in zip(tracks, scenario.vehicles):
        for j, (x, y) in enumerate(tr.positions):
            for c, val, lo, hi in (("x", x, xmin, xmax), ("y", y, ymin, ymax)):
                if not lo <= val <= hi:
                    side = f"below {c}_min = {lo:.6g} m" if val < lo else f"above {c}_max = {hi:.6g} m"
                    raise RepairError(f"plan {source}: {tr.name} sample {j} (t = {tr.times[j]:g} s) is outside "
                                      f"scenario {scenario.name!r}'s region: {c} = {val:.6g} m {side}; every "
                                      "sample must be inside it")


def _too_far(tr: Track, vehicle, scenario, j: int, dist: float, limit: float, source: str) -> str:
    """Why the nearest flyable path passes ``dist`` m from sample ``j``, in the user's terms."""
    head = (f"plan {source}: {tr.name} sample {j} (t = {tr.times[j]:g} s) would move {dist:.4g} m (more than "
            f"{limit:.4g} m) to lie on arcs {vehicle.name!r} can fly")
    return head + ": " + (_cause(tr, vehicle, scenario, j) or (
        f"the nearest flyable path from the start ({vehicle.speed:g} m/s, turns of at most "
        f"{math.degrees(vehicle.max_turn_rate):.4g} deg/s, inside the region, clear of threats) passes there; "
        "move the sample, or allow more with --max-move / max_move"))


def _cause(tr: Track, vehicle, scenario, j: int) -> str | None:
    """The input's first reach or turn problem nearest to sample ``j`` (None when there is none)."""
    start = np.asarray(vehicle.start, float)
    p = np.asarray(tr.positions, float)
    if tr.times[0] == 0:
        d0 = float(np.hypot(*(p[0] - start)))
        if d0 > 1e-6 * vehicle.speed * scenario.dt and j == 0:
            return (f"sample 0 is {d0:.6g} m from its start ({start[0]:.6g}, {start[1]:.6g}) m in scenario "
                    f"{scenario.name!r}: a plan starts at the scenario's start state")
        t = np.asarray(tr.times, float)
    else:
        t = np.concatenate([[0.0], tr.times])
        p = np.concatenate([start[None], p])
    off = len(t) - len(tr.times)  # 1 when the start was added
    found = []
    d = np.hypot(*np.diff(p, axis=0).T)
    dt = np.diff(t)
    reach = vehicle.speed * dt
    for i in np.flatnonzero(d > reach * (1 + 1e-6)):
        found.append((int(i) + 1, f"samples {_name(i, off)} and {_name(i + 1, off)} are {d[i]:.6g} m apart, "
                                  f"farther than it flies in {dt[i]:g} s ({reach[i]:.6g} m at {vehicle.speed:g} m/s)"))
    c = np.arctan2(np.diff(p[:, 1]), np.diff(p[:, 0]))
    turn = np.abs(wrap_angle(np.diff(np.concatenate([[vehicle.heading], c]))))  # at each sample, from the start heading
    span = np.concatenate([[0.5 * dt[0]], 0.5 * (dt[:-1] + dt[1:])])  # a chord points along its arc's mean heading
    need = turn / span
    for i in np.flatnonzero(need > vehicle.max_turn_rate * (1 + 1e-3)):
        found.append((int(i), f"the turn at sample {_name(i, off)} ({math.degrees(turn[i]):.4g} deg in "
                              f"{span[i]:g} s) needs {math.degrees(need[i]):.4g} deg/s, and it turns at most "
                              f"{math.degrees(vehicle.max_turn_rate):.4g} deg/s (a turn radius of at least "
                              f"{vehicle.turn_radius:.4g} m)"))
    if not found:
        return None
    near = min(found, key=lambda f: abs(f[0] - (j + off)))
    more = [f for f in found if f is not near]
    first = min(f[0] for f in found)
    tail = f" (and {len(more)} more such problems, the first at sample {_name(first, off)})" if more else ""
    return near[1] + tail


def _name(i: int, off: int) -> str:
    """Sample ``i`` of the track with the start prepended (``off`` = 1) in the file's numbering."""
    return "start" if i < off else str(i - off)


def move_lines(result: RepairResult, scenario) -> list[str]:
    """One line per vehicle: its largest move in the scenario's length unit and in metres, and where."""
    unit = scenario.length_unit
    f = units.length_factor(unit)
    out = []
    for m in result.moves:
        both = f"{m.distance:.3g} m" if unit == "m" else f"{m.distance / f:.3g} {unit} ({m.distance:.3g} m)"
        out.append(f"{m.vehicle}: largest move {both} at sample {m.index} (t = {m.t:g} s)")
    return out


__all__ = ["REPAIR_ENTRY_POINT_GROUP", "Move", "RepairError", "RepairResult", "Track", "get_repairer",
           "move_lines", "register_repairer", "repair_tracks"]
