r"""The CasADi model of a team's flyable paths, its surrogates and its back ends.

Transcription (the *lifted* form). For every UAV ``u`` the decision vector
holds its headings :math:`\psi_{u,k}` (rad) and positions
:math:`p_{u,k} = (x, y)` (in km, :data:`SCALE` metres per unit) at the
scenario's K samples. The constraints are

* the start state: :math:`p_{u,0} = s_u`, :math:`\psi_{u,0} = \psi^0_u`
  (parameters, so a receding-horizon mission or a PSO loop re-solves without
  rebuilding);
* the exact arc step (:mod:`trajopt_sat.paths`)
  :math:`p_{k+1} = p_k + v\,\Delta t\,\mathrm{sinc}(\Delta\psi/2)
  (\cos(\psi_k + \Delta\psi/2), \sin(\psi_k + \Delta\psi/2))`, the sinc
  written with a guarded branch (a Taylor polynomial for
  :math:`|\Delta\psi/2| < 10^{-3}`, ``sin(x)/x`` with a safe denominator
  elsewhere), so neither branch produces NaN at :math:`\Delta\psi = 0`;
* the turn bound :math:`|\psi_{k+1} - \psi_k| \le \omega_{max}\Delta t`;
* the region (variable bounds, ``margin`` metres plus one arc's bulge,
  :func:`trajopt_sat.paths.arc_bulge`, inside the edge, so the arcs between
  samples stay inside too);
* threat keep-out :math:`|p_k - c_m|^2 \ge (r_m + \text{margin})^2` at every
  step the threat is active;
* optionally an end constraint :math:`|p_{K-1} - e_u| \le r_{end}`
  (``e`` a parameter).

Objectives (chosen when the model is built):

``"repair"``
    least squares to time-stamped waypoints (parameters) plus a small
    turn-rate regulariser: the flyable path nearest given waypoints.
``"cdp"``
    the smooth cumulative detection probability of guide targets,
    :math:`\sum_n w_n [1 - \exp(-z_n)]` with the per-target *hazard*
    :math:`z_n = \sum_{u,k} \lambda_{n,k}\, g(d_{u,k,n})` (summed in the
    per-target kernel, or a variable per target with ``lifted=True``), where
    :math:`\lambda_{n,k} = -\ln(1 - \min(P_D, p_{cap}))` is the per-look
    detection hazard and
    :math:`g(d) = \exp(-\ln 2\,(d^2/r^2)^m)` a smooth footprint (1 at the
    centre, 1/2 at the footprint radius ``r``, ``m`` = ``footprint_order``).
    For a look with ``g`` in {0, 1} this is exactly
    :math:`1 - \prod(1 - P_D)`. Only exponentials of non-positive numbers
    appear, so values and gradients are finite everywhere (the naive logistic
    surrogate is not).
``"g1"`` / ``"g2"``
    smooth surrogates of :math:`\sum_k \sum_n \alpha_{n,k}\mathrm{tr}(I_{n,k})`.
    With :math:`e_{n,k} = \sum_u (P_D \sigma_{ref}^2/\sigma^2_{u,k,n})\, g(d_{u,k,n})`
    the expected (information-weighted) observations of target ``n`` at step
    ``k`` and :math:`E_{n,k} = \sum_{j \le k} e_{n,j}` their running sum, the
    value is :math:`\sum_n w_n \sum_k \phi(E_{n,k})` with

    * ``"g1"`` (constant importance): :math:`\phi(E) = 1 - e^{-E}` with the
      looks weighted by the detection hazard :math:`\lambda` (as ``"cdp"``),
      the probability the target is in track at step k -- tr(I) is 0 before the
      first detection and, once a track exists, the CV filter's information
      varies far less between paths than *when* the track starts, so the
      expected number of steps in track (a remaining-time weighting of each
      detection) ranks paths like G does;
    * ``"g2"`` (decaying importance :math:`\alpha = \eta^d`):
      :math:`\phi(E) = E\,\eta^{E}` -- each look's information persists for
      the rest of the mission, and later looks at a well-observed target are
      worth less.

    * ``"g1info"`` (constant importance, the track's information): the
      value is :math:`\sum_n w_n \sum_k (1 - e^{-E_{n,k}})\,\mathrm{tr}(Y_{n,k})`
      with :math:`Y_{n,k}` the information matrix (one axis, 2 x 2; the
      trace counts both) of the seed's CV filter fed with the expected
      observations :math:`o_{n,k} = \sum_u (P_D/\sigma^2_{u,k,n})\,g(d_{u,k,n})`
      (1/m^2) in information form, from :math:`Y = \mathrm{diag}(0, 1/v_0^2)`
      (the evaluator's first-look covariance ``diag(1/w, v0^2)`` once a look
      adds ``w``). The predict step is the rank-one Sherman-Morrison form of
      :math:`(F Y^{-1} F^T + q g g^T)^{-1}`, finite for a singular Y, so no
      look is ever divided by. Unlike ``"g1"`` it pays for looks at a target
      already in track (a second 6-look pass 40 min after the first adds
      62 % of the first pass's G1 on Chapter 3) and for when in the
      mission a track starts, as the evaluator does.

    Measured on random flyable paths, both rank paths like the evaluator's G
    (Spearman >= 0.9; ``tests/test_nlp.py``, ``studies/solver_comparison``).
    They are used to *rank* paths locally, never as a score.

The model is assembled from named pieces (:meth:`TeamNLP._build`): the
kinematics (start state, arc step, turn bound, regulariser), the threat
keep-out, the optional end constraint, the region (variable bounds) and the
objective each add their variables' bounds, constraints and parameters to a
builder that names every block. The blocks of the decision, constraint and
parameter vectors are :attr:`TeamNLP.variables` (per UAV ``psi{u}``,
``x{u}``, ``y{u}``, then ``hazard``), :attr:`TeamNLP.constraints`
(``start``, ``arc``, ``turn``, ``keep_out``, ``end``, ``hazard``) and
:attr:`TeamNLP.parameters` (``start``, ``end``, then ``waypoints`` or
``columns``, ``weights``, ``scale``), each a :class:`NamedBlocks` of slices;
blocks a model does not have (``end`` without an end constraint) are absent.

Targets enter as parameters: per target a column of its track (K x 2, km),
:math:`1/r^2` per (UAV, step) (the camera's footprint shrinks over high
terrain) and the per-look weight (hazard or information weight) per (UAV,
step). Per-target SX kernels are mapped over targets with
:meth:`casadi.Function.map`, which keeps the expression graph small. The
default Hessian is L-BFGS (``hessian_approximation=limited-memory``); the
repair uses the exact (sparse) Hessian.
"""

from __future__ import annotations

import functools
import math
import time
import weakref
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from trajopt_sat.paths import arc_bulge
from trajopt_sat.scenario import Scenario
from trajopt_sat.targets import TargetSet
from trajopt_sat.tracking import ETA_DEFAULT

from trajopt_sat.planning import Status, UnknownOptionError, positive_int

SCALE = 1000.0  #: metres per NLP length unit
#: order m of the smooth footprint exp(-ln2 (d/r)^(2m)) for a definite-range sensor (P_D = 1 everywhere)
DEFAULT_FOOTPRINT_ORDER = 8
#: the order for a sensor with P_D < 1 somewhere (e.g. the Chapter 3 camera)
SOFT_FOOTPRINT_ORDER = 2


def default_footprint_order(scenario: Scenario) -> int:
    """Footprint order of the surrogates for ``scenario``: 8 for certain detection in range, 2 otherwise.

    Both are calibrated over a pass (:mod:`solvers.calibration`), so the
    choice is about shape. With certain detection the evaluator's pass
    profile is a step at the footprint radius and the sharp footprint follows
    it: on the park, 3 km moves around the trail plan are ranked with
    Spearman 0.99 (order 2: 0.95) and the refinement gains more on fresh
    hikers. With P_D < 1 the pass profile is gradual, and the long tails of
    order 2 let a refinement from a rough plan feel targets beyond the
    footprint: on Chapter 3, refining the informed ladder raised G1 on fresh
    targets 1.51x with order 2 against 1.22x with order 8 (seed 0,
    100 iterations).
    """
    sensor = scenario.sensor
    codes = np.unique(scenario.world.terrain)
    pd = np.concatenate([sensor.detection_probability(codes, np.zeros(codes.size, bool)),
                         sensor.detection_probability(codes, np.ones(codes.size, bool))])
    return DEFAULT_FOOTPRINT_ORDER if bool(np.all(pd >= 1.0)) else SOFT_FOOTPRINT_ORDER
OBJECTIVES = ("repair", "cdp", "g1", "g2", "g1info")

# ---------------------------------------------------------------------------
# back ends and options

#: generic nlpsol options (every plugin accepts them at the top level)
_GENERIC = {
    "expand", "print_time", "error_on_fail", "verbose", "verbose_init", "iteration_callback",
    "iteration_callback_step", "iteration_callback_ignore_errors", "bound_consistency", "calc_lam_x",
    "calc_lam_p", "calc_f", "calc_g", "calc_multipliers", "min_lam", "no_nlp_grad", "warn_initial_bounds",
    "eval_errors_fatal", "record_time", "show_eval_warnings", "common_options", "specific_options",
    "regularity_check", "discrete", "equality", "oracle_options", "sens_linsol", "sens_linsol_options",
    "detect_simple_bounds", "ad_weight", "ad_weight_sp", "max_num_dir", "jit", "compiler", "jit_options",
    "jit_name", "print_in", "print_out", "dump", "dump_in", "dump_out",
}

#: IPOPT / CasADi return_status -> canonical status
_STATUS = {
    "Solve_Succeeded": Status.SUCCESS,
    "Solved_To_Acceptable_Level": Status.SUCCESS,
    "Feasible_Point_Found": Status.SUCCESS,
    "Search_Direction_Becomes_Too_Small": Status.SUCCESS,
    "Maximum_Iterations_Exceeded": Status.MAX_ITERATIONS,
    "Maximum_CpuTime_Exceeded": Status.TIME_LIMIT,
    "Maximum_WallTime_Exceeded": Status.TIME_LIMIT,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
    "Restoration_Failed": Status.SOLVER_ERROR,
    "Error_In_Step_Computation": Status.SOLVER_ERROR,
    "Invalid_Number_Detected": Status.SOLVER_ERROR,
    "Diverging_Iterates": Status.SOLVER_ERROR,
    "Not_Enough_Degrees_Of_Freedom": Status.SOLVER_ERROR,
    "Invalid_Problem_Definition": Status.SOLVER_ERROR,
    "Invalid_Option": Status.SOLVER_ERROR,
    "User_Requested_Stop": Status.SOLVER_ERROR,
    # sqpmethod / other plugins
    "Maximum_iterations_reached": Status.MAX_ITERATIONS,
    "Search_Direction_Too_Small": Status.SUCCESS,
    "Solve_Failed": Status.SOLVER_ERROR,
}
_UNIFIED = {
    "SOLVER_RET_SUCCESS": Status.SUCCESS,
    "SOLVER_RET_LIMITED": Status.MAX_ITERATIONS,
    "SOLVER_RET_INFEASIBLE": Status.INFEASIBLE,
    "SOLVER_RET_NAN": Status.SOLVER_ERROR,
    "SOLVER_RET_EXCEPTION": Status.SOLVER_ERROR,
    "SOLVER_RET_UNKNOWN": Status.SOLVER_ERROR,
}


def canonical_status(stats: Mapping[str, Any]) -> Status:
    """Map a CasADi solver's ``stats()`` (``return_status`` etc.) to :class:`~trajopt_sat.planning.Status`.

    Unknown codes become ``SOLVER_ERROR`` unless the plugin reports success.
    """
    rs = str(stats.get("return_status", ""))
    if rs in _STATUS:
        return _STATUS[rs]
    if bool(stats.get("success", False)):
        return Status.SUCCESS
    return _UNIFIED.get(str(stats.get("unified_return_status", "")), Status.SOLVER_ERROR)


def check_solver(name: str) -> str:
    """``name`` if CasADi has that NLP plugin, else ValueError naming it."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"NLP solver must be a plugin name, got {name!r}")
    try:
        ok = ca.has_nlpsol(name)
    except Exception:  # pragma: no cover - casadi raises for malformed names
        ok = False
    if not ok:
        known = [s for s in ("ipopt", "sqpmethod", "blocksqp", "fatrop", "feasiblesqpmethod", "bonmin")
                 if ca.has_nlpsol(s)]
        raise ValueError(f"unknown NLP solver {name!r}; available CasADi NLP back ends include {known}")
    return name


#: IPOPT option sets already probed and accepted: a fact about the installed IPOPT, not about a model, so it is
#: kept for the process (built models are kept in a :class:`ModelCache`)
_IPOPT_CHECKED: dict[tuple, None] = {}


def _probe_ipopt(opts: Mapping[str, Any]) -> bool:
    """True when IPOPT accepts every option in ``opts`` (a one-variable test solve)."""
    x = ca.SX.sym("x")
    o = {"ipopt": dict(opts, print_level=0, sb="yes"), "print_time": False}
    try:
        s = ca.nlpsol("probe", "ipopt", {"x": x, "f": (x - 1) ** 2}, o)
        s(x0=0)
    except RuntimeError:
        return False
    return s.stats().get("return_status") != "Invalid_Option"


def solver_options(solver: str, options: Mapping[str, Any] | None, *, hessian: str) -> dict:
    """CasADi options for ``solver``: user ``options`` routed and validated.

    ``options`` keys are CasADi's generic or plugin options (``max_iter`` for
    sqpmethod, ``print_time``...) or, for IPOPT, IPOPT's own options with or
    without the ``ipopt.`` prefix (``max_iter``, ``tol``, ``linear_solver``).
    An option no layer knows raises :class:`~trajopt_sat.planning.UnknownOptionError`
    naming it. ``hessian``: ``"exact"`` or ``"limited-memory"``.
    """
    check_solver(solver)
    user = dict(options or {})
    plugin = set(ca.nlpsol_options(solver))
    top: dict[str, Any] = {"print_time": False}
    nested: dict[str, Any] = {}
    if solver == "ipopt":
        nested.update(print_level=0, sb="yes", hessian_approximation=hessian, constr_viol_tol=1e-7)
        for k, v in user.items():
            key = k[len("ipopt."):] if k.startswith("ipopt.") else k
            if not k.startswith("ipopt.") and (k in _GENERIC or (k in plugin and k != "ipopt")):
                top[k] = v
            else:
                nested[key] = v
        ipopt_user = {k: v for k, v in nested.items()}
        cache_key = tuple(sorted((k, repr(v)) for k, v in ipopt_user.items()))
        if cache_key not in _IPOPT_CHECKED:
            if not _probe_ipopt(ipopt_user):
                bad = [k for k, v in ipopt_user.items() if not _probe_ipopt({k: v})]
                raise UnknownOptionError(
                    f"NLP solver 'ipopt': unknown option(s) or invalid value(s) {bad or sorted(ipopt_user)}")
            _IPOPT_CHECKED[cache_key] = None
        top["ipopt"] = nested
    else:
        if "hessian_approximation" in plugin:
            top["hessian_approximation"] = hessian
        if solver == "sqpmethod":
            top.update(print_header=False, print_iteration=False, print_status=False, qpsol="qrqp",
                       qpsol_options={"print_iter": False, "print_header": False, "error_on_fail": False},
                       error_on_fail=False)
        if solver in ("blocksqp",):
            top.update(print_header=False, print_iteration=False)
        unknown = sorted(k for k in user if k not in plugin and k not in _GENERIC)
        if unknown:
            raise UnknownOptionError(
                f"NLP solver {solver!r}: unknown option(s) {unknown}; its options: {sorted(plugin)}")
        top.update(user)
    return top


# ---------------------------------------------------------------------------
# symbolic pieces


def sinc_half(dpsi):
    """``sin(dpsi/2)/(dpsi/2)``, safe at 0 (guarded branch; Taylor for |dpsi/2| < 1e-3)."""
    x = 0.5 * dpsi
    small = ca.fabs(x) < 1e-3
    xs = ca.if_else(small, 1.0, x)
    taylor = 1 - x * x / 6 + x ** 4 / 120
    return ca.if_else(small, taylor, ca.sin(xs) / xs)


class NamedBlocks:
    """Named blocks of one flat vector (decision variables, constraints or parameters).

    Blocks are added in order and are contiguous, so the order in which they
    are added *is* the vector's order; ``blocks[name]`` is the block's slice.
    A block may also be named by a strided slice over blocks already added
    (:meth:`alias`), e.g. every fourth entry of an interleaved vector.
    """

    def __init__(self) -> None:
        self._slices: dict[str, slice] = {}
        self.size = 0

    def add(self, name: str, n: int) -> slice:
        """Append a block of ``n`` entries named ``name``; returns its slice."""
        if name in self._slices:
            raise ValueError(f"block {name!r} is already defined")
        sl = slice(self.size, self.size + int(n))
        self._slices[name] = sl
        self.size += int(n)
        return sl

    def alias(self, name: str, sl: slice) -> slice:
        """Name ``sl`` (within the vector) without adding entries."""
        if name in self._slices:
            raise ValueError(f"block {name!r} is already defined")
        self._slices[name] = sl
        return sl

    @classmethod
    def interleaved(cls, names, size: int) -> "NamedBlocks":
        """A vector of ``size`` entries in which the ``i``-th of ``names`` is every ``len(names)``-th entry
        from ``i`` (e.g. the stage-wise ``[x, y, psi, delta]`` of each stage)."""
        b = cls()
        b.size = int(size)
        for i, name in enumerate(names):
            b.alias(name, slice(i, b.size, len(names)))
        return b

    def __getitem__(self, name: str) -> slice:
        return self._slices[name]

    def __contains__(self, name: object) -> bool:
        return name in self._slices

    def names(self) -> tuple[str, ...]:
        """Block names, in the vector's order."""
        return tuple(self._slices)

    def __repr__(self) -> str:
        items = ", ".join(f"{k}={v.start}:{v.stop}" + (f":{v.step}" if v.step else "") for k, v in self._slices.items())
        return f"NamedBlocks({items})"


@dataclass(frozen=True)
class Layout:
    """Decision vector of the team NLP: per UAV ``u`` the blocks ``psi{u}`` (K), ``x{u}`` (K), ``y{u}`` (K),
    then ``hazard`` (``n_extra``: the lifted hazards, possibly empty)."""

    U: int
    K: int
    n_extra: int = 0

    @functools.cached_property
    def blocks(self) -> NamedBlocks:
        """The named blocks of the decision vector (see the class docstring)."""
        b = NamedBlocks()
        for u in range(self.U):
            for name in ("psi", "x", "y"):
                b.add(f"{name}{u}", self.K)
        b.add("hazard", self.n_extra)
        return b

    @property
    def n_path(self) -> int:
        return self.blocks["hazard"].start

    @property
    def n(self) -> int:
        return self.blocks.size

    def pack(self, headings: np.ndarray, positions_m: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
        """Decision vector from headings (U, K) rad and positions (U, K, 2) m."""
        b = self.blocks
        h = np.asarray(headings, float).reshape(self.U, self.K)
        p = np.asarray(positions_m, float).reshape(self.U, self.K, 2) / SCALE
        w = np.zeros(self.n)
        for u in range(self.U):
            w[b[f"psi{u}"]], w[b[f"x{u}"]], w[b[f"y{u}"]] = h[u], p[u, :, 0], p[u, :, 1]
        if extra is not None:
            w[b["hazard"]] = np.asarray(extra, float).ravel()
        return w

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(headings (U, K) rad, positions (U, K, 2) m) from a decision vector."""
        b = self.blocks
        a = np.asarray(w, float).ravel()
        h = np.stack([a[b[f"psi{u}"]] for u in range(self.U)])
        p = np.stack([np.stack([a[b[f"x{u}"]], a[b[f"y{u}"]]], axis=-1) for u in range(self.U)])
        return h, p * SCALE


def column_rows(kind: str, U: int, K: int) -> int:
    """Rows of one target's column for objective ``kind``: 2K + 2UK, or 2K + 3UK for ``"g1info"``."""
    return 2 * K + (3 if kind == "g1info" else 2) * U * K


def target_columns(scenario: Scenario, targets: TargetSet, kind: str, *, footprint_order: int | None = None,
                   calibration: str = "pass", p_cap: float = 0.99, looks_per_step: int = 1) -> np.ndarray:
    """Per-target parameter columns, shape (:func:`column_rows`, N).

    Rows: track x (K) and y (K) in km; ``1/r^2`` (km^-2) per (UAV, step),
    UAV-major; the per-look weight per (UAV, step); for ``"g1info"`` then
    the per-look observation weight ``P_D/sigma^2`` (1/m^2) per (UAV, step),
    times :func:`solvers.calibration.observation_scale` with ``"pass"``.
    Looks the sensor cannot make (UAV not above the terrain) get weight 0.

    The look weight of ``"cdp"`` and ``"g1"`` is a detection hazard. With
    ``calibration="pass"`` (the default) it is
    :func:`solvers.calibration.calibrated_hazard` of the look's ``P_D`` and
    of ``rho = r / (v dt)`` (footprint radius over the distance flown per
    sample of this grid) for the footprint ``footprint_order`` (None:
    :func:`default_footprint_order`): a straight
    pass of the smooth footprint then detects a target with probability 1/2
    at the same offset as the evaluator on this grid, and the hazard does not
    saturate as the ~``2 rho`` looks of a pass accumulate. With
    ``calibration="look"`` it is the single-look ``-ln(1 - min(P_D, p_cap))``.
    The look weight of ``"g2"`` is the information weight
    ``P_D * (sigma_ref/sigma)^2`` (sigma_ref = the sensor's sigma at the
    median height above the targets), times
    :func:`solvers.calibration.observation_scale` with ``"pass"`` (a centred
    pass counts the evaluator's expected observations).

    ``looks_per_step`` m > 1: the plan is scored on a grid m times finer than
    ``scenario``'s (the sensor looks m times per step). Each step then stands
    for m looks, so its weight is m times the per-look weight calibrated on
    the finer grid (``rho = m r / (v dt)``): the surrogate's sum over a
    pass, ``m lambda_m rho/m G = lambda_m rho G``, is the finer grid's, and
    its 50 % point is the evaluator's on that grid.
    """
    from .calibration import calibrated_hazard, observation_scale

    if footprint_order is None:
        footprint_order = default_footprint_order(scenario)
    if calibration not in ("pass", "look"):
        raise ValueError(f"calibration must be 'pass' or 'look', got {calibration!r}")
    m = positive_int("looks_per_step", looks_per_step)
    sensor = scenario.sensor
    K, N = targets.n_steps, targets.n
    U = len(scenario.vehicles)
    pos = targets.positions.astype(float)  # (K, N, 2)
    alt = scenario.world.altitude_at(pos.reshape(-1, 2)).reshape(K, N)
    pd = sensor.detection_probability(targets.terrain, targets.on_road_steps)  # (K, N)
    inv_r2 = np.empty((U, K, N))
    wgt = np.empty((U, K, N))
    obs = np.zeros((U, K, N)) if kind == "g1info" else None
    dalts = scenario.team.altitudes[:, None, None] - alt  # (U, K, N)
    sig_ref = float(np.median(sensor.sigma(np.maximum(dalts, 0.0))))
    for u, v in enumerate(scenario.vehicles):
        dalt = dalts[u]
        r_m = sensor.detection_range(dalt)
        r = r_m / SCALE
        ok = r > 1e-6
        inv_r2[u] = np.where(ok, 1.0 / np.maximum(r, 1e-6) ** 2, 1e6)
        if kind in ("cdp", "g1", "g1info"):
            if calibration == "pass":
                w = m * calibrated_hazard(pd, m * r_m / (v.speed * scenario.dt), footprint_order)
            else:
                w = -m * np.log1p(-np.minimum(pd, p_cap))
            if kind == "g1info":
                ow = m * pd / sensor.sigma(np.maximum(dalt, 0.0)) ** 2
                if calibration == "pass":
                    ow = ow * observation_scale(footprint_order)
                obs[u] = np.where(ok, ow, 0.0)
        else:
            sig = sensor.sigma(np.maximum(dalt, 0.0))
            w = m * pd * (sig_ref / sig) ** 2
            if calibration == "pass":
                w = w * observation_scale(footprint_order)
        wgt[u] = np.where(ok, w, 0.0)
    cols = np.concatenate([
        pos[..., 0] / SCALE, pos[..., 1] / SCALE,
        inv_r2.reshape(U * K, N), wgt.reshape(U * K, N),
    ] + ([] if obs is None else [obs.reshape(U * K, N)]), axis=0)
    return np.ascontiguousarray(cols)


def _information_trace(o, T: float, q: float, y22: float):
    """Per-step traces of the CV filter's information (both axes) fed with observation weights ``o`` (K,) 1/m^2.

    Information form of one axis, Y = [[y11, y12], [y12, y22]], from
    ``diag(0, y22)``; per step the predict
    ``A = F^-T Y F^-1``, ``Y = A - q h h^T / (1 + q g^T h)`` with
    ``h = A g``, ``g = (T^2/2, T)`` (Sherman-Morrison for the rank-one process
    noise ``q g g^T``: finite when Y is singular), then the update
    ``y11 += o_k`` -- the evaluator's per-axis recursion
    (:mod:`trajopt_sat.tracking`) written on ``P^-1``. Step 0 has no predict.
    """
    K = o.size1()
    y11, y12 = ca.SX(0), ca.SX(0)
    y22 = ca.SX(y22)
    g1, g2 = T * T / 2.0, T
    out = []
    for k in range(K):
        if k:
            a11, a12 = y11, y12 - T * y11
            a22 = y22 - 2 * T * y12 + T * T * y11
            h1, h2 = a11 * g1 + a12 * g2, a12 * g1 + a22 * g2
            den = q / (1 + q * (h1 * g1 + h2 * g2))
            y11, y12, y22 = a11 - den * h1 * h1, a12 - den * h1 * h2, a22 - den * h2 * h2
        y11 = y11 + o[k]
        out.append(2 * (y11 + y22))
    return ca.vertcat(*out)


def _target_kernel(U: int, K: int, kind: str, order: int, eta: float,
                   tracker: tuple[float, float, float] | None = None) -> ca.Function:
    """SX kernel for one target: positions (2, U*K) km and its column -> hazard or value.

    tracker : ``(T s, q m^2/s^4, 1/v0^2 s^2/m^2)`` of the CV filter, for ``"g1info"``.
    """
    P = ca.SX.sym("P", 2, U * K)
    c = ca.SX.sym("c", column_rows(kind, U, K))
    tx, ty = c[0:K], c[K:2 * K]
    q = c[2 * K:2 * K + U * K]
    a = c[2 * K + U * K:2 * K + 2 * U * K]
    txr = ca.repmat(tx, U, 1)
    tyr = ca.repmat(ty, U, 1)
    d2 = (P[0, :].T - txr) ** 2 + (P[1, :].T - tyr) ** 2
    u = d2 * q
    g = ca.exp(-math.log(2.0) * u ** order)
    look = a * g  # (U*K,)

    def per_step(v):  # (U*K,) UAV-major -> (K,) summed over the UAVs
        s = v[0:K]
        for j in range(1, U):
            s = s + v[j * K:(j + 1) * K]
        return s

    if kind == "cdp":
        out = ca.sum1(look)
    else:
        E = ca.cumsum(per_step(look))
        if kind == "g1":
            out = ca.sum1(1 - ca.exp(-E))
        elif kind == "g1info":
            o = per_step(c[2 * K + 2 * U * K:] * g)
            out = ca.sum1((1 - ca.exp(-E)) * _information_trace(o, *tracker))
        else:
            out = ca.sum1(E * ca.exp(math.log(eta) * E))
    return ca.Function("target_term", [P, c], [out])


# ---------------------------------------------------------------------------
# the model


class _IterateRecorder(ca.Callback):
    """IPOPT / CasADi iteration callback: keeps every ``every``-th iterate and stops the solve at ``limit`` iterations.

    The first call is the initial point (iteration 0); returning 1 asks the
    solver to stop (IPOPT reports ``User_Requested_Stop``).
    """

    def __init__(self, nx: int, ng: int, npar: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, ng, npar
        self.reset(0, None)
        self.construct("iterate_recorder", {})

    def reset(self, every: int, limit: int | None, deadline: float | None = None) -> None:
        self.every, self.limit, self.deadline = int(every), limit, deadline
        self.calls = 0
        self.iterates: list[tuple[int, np.ndarray]] = []
        self.stopped = False
        self.timed_out = False

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.dense(1)
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if n == "lam_p":
            return ca.Sparsity.dense(self.npar)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        it = self.calls
        self.calls += 1
        if self.every > 0 and it > 0 and it % self.every == 0:
            self.iterates.append((it, np.asarray(arg[0], dtype=float).ravel().copy()))
        if self.limit is not None and it >= self.limit:
            self.stopped = True
            return [1]
        if self.deadline is not None and time.perf_counter() >= self.deadline:
            self.stopped = self.timed_out = True
            return [1]
        return [0]


class _Builder:
    """The team NLP in named blocks, as :meth:`TeamNLP._build`'s pieces add to it.

    ``x`` (the :class:`Layout`'s blocks), ``g`` and ``p`` name the blocks of
    the decision, constraint and parameter vectors; a block's place in its
    vector is the order in which it was added. The model is made in two
    levels:

    * the *path* level, one SX function of the path variables (``w``, per
      UAV :meth:`path_of`) and of the parameters declared with
      :meth:`path_parameter`; its outputs are the constraint blocks declared
      with :meth:`path_block` (filled by :meth:`subject_to`), the regulariser
      (:meth:`regularise`) and the positions (2, U*K) km;
    * the *problem* level (MX), made by :meth:`close`: the decision vector
      ``X`` and parameter vector ``P`` (blocks by :meth:`var` and
      :meth:`param`), the path function's outputs (:attr:`positions`,
      :attr:`regulariser`) and further constraint blocks (:meth:`subject_to`
      after :meth:`close`).

    Bounds: :meth:`bound` for variables (default unbounded), ``lb``/``ub``
    per constraint block.
    """

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self.x = layout.blocks
        self.g = NamedBlocks()
        self.p = NamedBlocks()
        self.lbx = np.full(layout.n, -np.inf)
        self.ubx = np.full(layout.n, np.inf)
        self.w = ca.SX.sym("w", layout.n_path)
        self._path_in: list[tuple[str, ca.SX]] = []
        self._path_g: dict[str, list] = {}  # block -> [(expr, lb, ub)], path level
        self._reg = 0
        self._rows: list = []  # problem-level constraint blocks, in the order of g
        self._lb: list[np.ndarray] = []
        self._ub: list[np.ndarray] = []
        self.X = self.P = self.positions = self.regulariser = None

    @property
    def closed(self) -> bool:
        return self.X is not None

    # path level
    def path_of(self, u: int) -> tuple:
        """(psi, x, y) SX variables (K each) of UAV ``u``."""
        b = self.x
        return self.w[b[f"psi{u}"]], self.w[b[f"x{u}"]], self.w[b[f"y{u}"]]

    def path_parameter(self, name: str, n: int):
        """A parameter block of ``n`` entries used by the path function; returns its SX symbol."""
        self._not_closed()
        self.p.add(name, n)
        sym = ca.SX.sym(name, n)
        self._path_in.append((name, sym))
        return sym

    def path_block(self, name: str) -> None:
        """Declare the path-level constraint block ``name`` (its place in g)."""
        self._not_closed()
        if name in self._path_g:
            raise ValueError(f"constraint block {name!r} is already declared")
        self._path_g[name] = []

    def regularise(self, term) -> None:
        """Add ``term`` to the regulariser."""
        self._reg = self._reg + term

    def parameter(self, name: str, n: int) -> None:
        """A problem-level parameter block (after the path parameters in P); see :meth:`param`."""
        self._not_closed()
        self.p.add(name, n)

    def bound(self, name: str, lb: float, ub: float) -> None:
        """Bounds of the variable block ``name``."""
        sl = self.x[name]
        self.lbx[sl], self.ubx[sl] = lb, ub

    def subject_to(self, name: str, expr, lb: float, ub: float) -> None:
        """lb <= expr <= ub, appended to the constraint block ``name``.

        Before :meth:`close`: a declared path block (SX, path variables);
        after: the problem-level block ``name``, added to g now (MX).
        """
        n = int(expr.size1())
        if not self.closed:
            if name not in self._path_g:
                raise ValueError(f"path constraint block {name!r} was not declared")
            self._path_g[name].append((expr, np.full(n, lb), np.full(n, ub)))
            return
        self.g.add(name, n)
        self._rows.append(expr)
        self._lb.append(np.full(n, lb))
        self._ub.append(np.full(n, ub))

    # problem level
    def close(self) -> None:
        """Make the path function and call it on the problem's decision and parameter vectors."""
        self._not_closed()
        L = self.layout
        outs = [ca.vertcat(*[e for e, _, _ in parts]) if parts else ca.SX(0, 1) for parts in self._path_g.values()]
        xs = ca.vertcat(*[self.path_of(u)[1] for u in range(L.U)])
        ys = ca.vertcat(*[self.path_of(u)[2] for u in range(L.U)])
        path = ca.Function("kinematics", [self.w] + [s for _, s in self._path_in],
                           outs + [self._reg, ca.vertcat(xs.T, ys.T)])
        self.P = ca.MX.sym("p", self.p.size)
        self.X = ca.MX.sym("x", L.n)
        res = path(self.X[:L.n_path], *[self.P[self.p[name]] for name, _ in self._path_in])
        for (name, parts), out in zip(self._path_g.items(), res):
            self.g.add(name, int(out.size1()))
            self._rows.append(out)
            self._lb.append(np.concatenate([lb for _, lb, _ in parts]) if parts else np.zeros(0))
            self._ub.append(np.concatenate([ub for _, _, ub in parts]) if parts else np.zeros(0))
        self.regulariser, self.positions = res[-2], res[-1]

    def var(self, name: str):
        """The MX decision variables of block ``name``."""
        return self.X[self.x[name]]

    def param(self, name: str):
        """The MX parameters of block ``name``."""
        return self.P[self.p[name]]

    def constraints(self):
        """g (MX), its blocks in order."""
        return ca.vertcat(*self._rows)

    def lbg(self) -> np.ndarray:
        return np.concatenate(self._lb)

    def ubg(self) -> np.ndarray:
        return np.concatenate(self._ub)

    def _not_closed(self) -> None:
        if self.closed:
            raise ValueError("the path function is already made")


@dataclass
class Solution:
    """One solve: headings (U, K) rad, positions (U, K, 2) m (the solver's iterate, not yet re-integrated)."""

    headings: np.ndarray
    positions: np.ndarray
    extra: np.ndarray
    status: Status
    return_status: str
    iterations: int
    solve_time: float
    objective: float
    max_violation: float
    #: (iteration, decision vector) every ``record_every`` iterations (see :meth:`TeamNLP.solve`), the returned
    #: point excepted (it is the solution itself)
    iterates: list = field(default_factory=list)


@dataclass
class TeamNLP:
    """The NLP of one scenario's team, built once and solved many times.

    scenario : its grid (K steps, dt), vehicles, region and threats are fixed
        at build time; start states, waypoints, targets and weights are
        parameters.
    kind : one of :data:`OBJECTIVES`.
    n_targets : guide targets (columns) of the surrogate objectives.
    wp_steps : (J,) step indices of the waypoints (``"repair"``).
    end_radius : m; add the end constraint |p_{K-1} - e_u| <= end_radius.
    solver, options : CasADi NLP plugin and its options (see :func:`solver_options`).
    hessian : ``"exact"`` or ``"limited-memory"`` (default: exact for repair,
        limited-memory otherwise).
    margin : m kept inside the region and outside threats, so that the exact
        re-integration of the solution stays flyable.
    footprint_order : m of the smooth footprint ``exp(-ln2 (d/r)^(2m))``
        (None: :func:`default_footprint_order` of the scenario).
    eta : decay per observation of ``"g2"``.
    smoothing : weight of the turn-rate regulariser sum((dpsi/(omega dt))^2)
        (relative to the objective's scale).
    parallel : ``"serial"`` or ``"thread"`` evaluation of the mapped target kernels.
    lifted : ``"cdp"`` with one hazard variable per target (``z_n = H_n(p)`` as
        equality constraints): keeps the exact Hessian sparse, but the
        constraint Jacobian has N dense rows; with the default L-BFGS Hessian
        the direct form ``sum_n w_n (1 - exp(-H_n(p)))`` (same maths, hazards
        summed inside the per-target kernel) is far cheaper to build and run.

    After the build, :attr:`variables`, :attr:`constraints` and
    :attr:`parameters` (:class:`NamedBlocks`) name the slices of the
    decision, constraint and parameter vectors; :attr:`layout` packs and
    unpacks decision vectors.
    """

    scenario: Scenario
    kind: str
    n_targets: int = 0
    wp_steps: tuple[int, ...] = ()
    end_radius: float | None = None
    solver: str = "ipopt"
    options: Mapping[str, Any] | None = None
    hessian: str | None = None
    margin: float = 5.0
    footprint_order: int | None = None
    eta: float = ETA_DEFAULT
    smoothing: float = 1e-4
    parallel: str = "serial"
    lifted: bool = False
    build_time: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        if self.kind not in OBJECTIVES:
            raise ValueError(f"NLP objective must be one of {OBJECTIVES}, got {self.kind!r}")
        check_solver(self.solver)
        if self.hessian is None:
            self.hessian = "exact" if self.kind == "repair" else "limited-memory"
        if self.hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if self.kind == "repair" and not self.wp_steps:
            raise ValueError("a repair NLP needs waypoint steps")
        if self.kind != "repair" and self.n_targets < 1:
            raise ValueError(f"a {self.kind!r} NLP needs at least one guide target")
        if self.footprint_order is None:
            self.footprint_order = default_footprint_order(self.scenario)
        if int(self.footprint_order) != self.footprint_order or self.footprint_order < 1:
            raise ValueError(f"footprint_order must be a positive integer, got {self.footprint_order!r}")
        if self.parallel not in ("serial", "thread", "openmp"):
            raise ValueError(f"parallel must be 'serial', 'thread' or 'openmp', got {self.parallel!r}")
        K = self.scenario.n_steps
        steps = tuple(int(s) for s in self.wp_steps)
        if steps and (any(b <= a for a, b in zip(steps, steps[1:])) or steps[0] < 1 or steps[-1] > K - 1):
            raise ValueError(f"waypoint steps must increase within 1..{K - 1}, got {list(steps)}")
        self.wp_steps = steps
        self._opts = solver_options(self.solver, self.options, hessian=self.hessian)
        t0 = time.perf_counter()
        self._build()
        self.build_time = time.perf_counter() - t0

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        """The NLP from its pieces, in the vectors' order (see :class:`_Builder`).

        Parameters: ``start`` (3U), ``end`` (2U, with an end constraint),
        then the objective's (``waypoints``, or ``columns``, ``weights``,
        ``scale``). Constraints: ``start``, ``arc``, ``turn``, ``keep_out``,
        ``end`` (with an end constraint), ``hazard`` (lifted ``"cdp"``).
        """
        sc = self.scenario
        U, K = len(sc.vehicles), sc.n_steps
        N = self.n_targets if self.kind != "repair" else 0
        self.layout = Layout(U, K, N if (self.kind == "cdp" and self.lifted) else 0)
        b = _Builder(self.layout)
        self._kinematics(b)
        self._keep_out(b)
        if self.end_radius is not None:
            self._end_constraint(b)
        self._region(b)
        if self.kind == "repair":
            b.parameter("waypoints", 2 * U * len(self.wp_steps))
        else:
            b.parameter("columns", column_rows(self.kind, U, K) * N)
            b.parameter("weights", N)
            b.parameter("scale", 1)
        b.close()
        f = self._repair_objective(b) if self.kind == "repair" else self._surrogate_objective(b)
        g = b.constraints()
        self.variables, self.constraints, self.parameters = b.x, b.g, b.p
        self._lbg, self._ubg = b.lbg(), b.ubg()
        self._g_fun = ca.Function("g", [b.X, b.P], [g])
        self._lbx, self._ubx = b.lbx, b.ubx
        opts = dict(self._opts)
        self._recorder = None
        if self.kind != "repair" and "iteration_callback" not in opts:
            self._recorder = _IterateRecorder(self.layout.n, int(g.size1()), int(b.P.size1()))
            opts["iteration_callback"] = self._recorder
        try:
            self._solver = ca.nlpsol("team_nlp", self.solver, {"x": b.X, "p": b.P, "f": f, "g": g}, opts)
        except RuntimeError as exc:
            msg = str(exc)
            raise UnknownOptionError(f"NLP solver {self.solver!r} rejected its options: {msg.splitlines()[-1] if msg else msg}") from None

    # the pieces: each adds its parameters, constraints, bounds or objective terms to the builder

    def _kinematics(self, b: "_Builder") -> None:
        """Start state (parameter ``start``: x, y km and heading per UAV), exact arc step, turn bound, and
        the turn regulariser sum((dpsi/(omega dt))^2)."""
        sc = self.scenario
        dt = sc.dt
        s = b.path_parameter("start", 3 * len(sc.vehicles))
        b.path_block("start")
        b.path_block("arc")
        b.path_block("turn")
        for u, v in enumerate(sc.vehicles):
            psi, x, y = b.path_of(u)
            b.subject_to("start", ca.vertcat(x[0] - s[3 * u], y[0] - s[3 * u + 1], psi[0] - s[3 * u + 2]), 0.0, 0.0)
            dpsi = psi[1:] - psi[:-1]
            step = v.speed * dt / SCALE * sinc_half(dpsi)
            mid = psi[:-1] + 0.5 * dpsi
            b.subject_to("arc", ca.vertcat(x[1:] - x[:-1] - step * ca.cos(mid), y[1:] - y[:-1] - step * ca.sin(mid)),
                         0.0, 0.0)
            lim = v.max_turn_rate * dt
            b.subject_to("turn", dpsi, -lim, lim)
            b.regularise(ca.sumsqr(dpsi / lim))

    def _keep_out(self, b: "_Builder") -> None:
        """Threat keep-out |p_k - c_m|^2 >= (r_m + margin)^2 at every step threat m is active."""
        sc = self.scenario
        m_km = self.margin / SCALE
        b.path_block("keep_out")
        for u in range(len(sc.vehicles)):
            _, x, y = b.path_of(u)
            for th in sc.threats:
                act = np.flatnonzero(th.active(sc.times))
                if act.size == 0:
                    continue
                cx, cy = th.position[0] / SCALE, th.position[1] / SCALE
                b.subject_to("keep_out", (x[act] - cx) ** 2 + (y[act] - cy) ** 2, (th.radius / SCALE + m_km) ** 2,
                             np.inf)

    def _end_constraint(self, b: "_Builder") -> None:
        """|p_{K-1} - e_u|^2 <= end_radius^2 (parameter ``end``: x, y km per UAV)."""
        U, K = self.layout.U, self.layout.K
        e = b.path_parameter("end", 2 * U)
        b.path_block("end")
        for u in range(U):
            _, x, y = b.path_of(u)
            b.subject_to("end", (x[K - 1] - e[2 * u]) ** 2 + (y[K - 1] - e[2 * u + 1]) ** 2, 0.0,
                         (self.end_radius / SCALE) ** 2)

    def _region(self, b: "_Builder") -> None:
        """The region, ``margin`` plus one arc's bulge (:func:`trajopt_sat.paths.arc_bulge`) inside its edge,
        as bounds of the position variables; hazards >= 0."""
        xmin, xmax, ymin, ymax = self.scenario.bounds
        for u in range(self.layout.U):
            # samples this far inside keep the arcs between them inside too
            v = self.scenario.vehicles[u]
            m = self.margin + arc_bulge(v.speed, v.max_turn_rate, self.scenario.dt)
            b.bound(f"x{u}", (xmin + m) / SCALE, (xmax - m) / SCALE)
            b.bound(f"y{u}", (ymin + m) / SCALE, (ymax - m) / SCALE)
        if self.layout.n_extra:
            b.bound("hazard", 0.0, np.inf)

    def _repair_objective(self, b: "_Builder"):
        """Least squares to the waypoints (parameter ``waypoints``: x, y km per (UAV, waypoint)) plus the
        regulariser."""
        U, K = self.layout.U, self.layout.K
        wp = ca.reshape(b.param("waypoints"), 2, U * len(self.wp_steps))  # columns (u, j), u-major
        cols = [u * K + k for u in range(U) for k in self.wp_steps]
        sel = b.positions[:, cols]
        self._value_fun = None
        return ca.sumsqr(sel - wp) + self.smoothing * b.regulariser

    def _surrogate_objective(self, b: "_Builder"):
        """-scale * (surrogate over the guide targets) plus the regulariser (parameters ``columns``, per-target
        ``weights``, ``scale``); with ``lifted``, the hazard variables and their defining constraints
        ``hazard``. Also the surrogate of given positions (:meth:`surrogate`) and the hazards (:meth:`hazards`)."""
        U, K, N = self.layout.U, self.layout.K, self.n_targets
        rows = column_rows(self.kind, U, K)
        cols = ca.reshape(b.param("columns"), rows, N)
        weights = b.param("weights")
        scale = b.param("scale")
        sc = self.scenario
        tracker = (float(sc.dt), float(sc.accel_var), 1.0 / float(sc.velocity_prior_std) ** 2)
        kern = _target_kernel(U, K, self.kind, int(self.footprint_order), self.eta, tracker)
        mapped = kern.map(N, self.parallel, 2) if self.parallel != "serial" else kern.map(N)
        terms = mapped(b.positions, cols).T  # (N, 1)
        if self.kind == "cdp" and self.lifted:
            z = b.var("hazard")
            b.subject_to("hazard", z - terms, 0.0, 0.0)
            value = ca.dot(weights, 1 - ca.exp(-z))
        elif self.kind == "cdp":
            value = ca.dot(weights, 1 - ca.exp(-terms))
        else:
            value = ca.dot(weights, terms)
        # surrogate of given positions (no decision variables): pos (2, U*K) km
        Pp = ca.MX.sym("pos", 2, U * K)
        Pc = ca.MX.sym("cols", rows, N)
        Pw = ca.MX.sym("w", N)
        t2 = mapped(Pp, Pc).T
        v2 = ca.dot(Pw, 1 - ca.exp(-t2)) if self.kind == "cdp" else ca.dot(Pw, t2)
        self._value_fun = ca.Function("surrogate", [Pp, Pc, Pw], [v2])
        self._grad_fun = ca.Function("surrogate_grad", [Pp, Pc, Pw], [v2, ca.gradient(v2, Pp)])
        self._terms_fun = ca.Function("terms", [b.X, b.P], [terms])
        return -scale * value + self.smoothing * b.regulariser

    # ------------------------------------------------------------------ parameters
    def params(self, starts: np.ndarray, *, waypoints: np.ndarray | None = None, columns: np.ndarray | None = None,
               weights: np.ndarray | None = None, scale: float = 1.0, ends: np.ndarray | None = None) -> np.ndarray:
        """Parameter vector (its blocks: :attr:`parameters`).

        starts : (U, 3) start x m, y m, heading rad; waypoints : (U, J, 2) m
        (repair); columns : (:func:`column_rows`, N) from :func:`target_columns`;
        weights : (N,) per-target weights; scale : objective multiplier;
        ends : (U, 2) m (end constraint).
        """
        U = self.layout.U
        blocks = self.parameters
        p = np.zeros(blocks.size)
        st = np.asarray(starts, float).reshape(U, 3).copy()
        st[:, :2] /= SCALE
        p[blocks["start"]] = st.ravel()
        if self.end_radius is not None:
            if ends is None:
                raise ValueError("this NLP has an end constraint: give ends (U, 2) m")
            p[blocks["end"]] = np.asarray(ends, float).reshape(U * 2) / SCALE
        if self.kind == "repair":
            wp = np.asarray(waypoints, float).reshape(U, len(self.wp_steps), 2) / SCALE
            p[blocks["waypoints"]] = wp.reshape(-1, 2).T.ravel(order="F")
        else:
            c = np.asarray(columns, float)
            N = self.n_targets
            if c.shape[1] != N:
                raise ValueError(f"this NLP was built for {N} targets, got {c.shape[1]}")
            p[blocks["columns"]] = c.ravel(order="F")
            p[blocks["weights"]] = np.ones(N) if weights is None else np.asarray(weights, float).reshape(N)
            p[blocks["scale"]] = float(scale)
        return p

    def surrogate(self, positions: np.ndarray, columns: np.ndarray, weights: np.ndarray | None = None,
                  *, gradient: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Surrogate values (B,) and, if ``gradient``, gradients (B, U, K, 2) (per km) of positions (B, U, K, 2) m."""
        if self._value_fun is None:
            raise ValueError("a repair NLP has no surrogate")
        pos = np.asarray(positions, float)
        B, U, K = pos.shape[:3]
        wts = np.ones(self.n_targets) if weights is None else np.asarray(weights, float)
        vals = np.empty(B)
        grads = np.empty((B, U, K, 2)) if gradient else None
        cols = ca.DM(np.asarray(columns, float))
        for b in range(B):
            pk = (pos[b].reshape(U * K, 2) / SCALE).T
            if gradient:
                v, gr = self._grad_fun(pk, cols, wts)
                grads[b] = np.asarray(gr).T.reshape(U, K, 2)
            else:
                v = self._value_fun(pk, cols, wts)
            vals[b] = float(v)
        return vals, grads

    def hazards(self, w0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Per-target kernel values (N,) at decision vector ``w0`` (initialises the hazard variables)."""
        return np.asarray(self._terms_fun(w0, p)).ravel()

    # ------------------------------------------------------------------ solve
    def position_bounds(self, centre_m: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds with every position within ``radius`` m (per axis) of ``centre_m`` (U, K, 2) m.

        The trust region of a refinement, intersected with the region's
        bounds (less the margin); headings and other variables keep theirs.
        """
        L = self.layout
        c = np.asarray(centre_m, float).reshape(L.U, L.K, 2) / SCALE
        lbx, ubx = self._lbx.copy(), self._ubx.copy()
        r = float(radius) / SCALE
        for u in range(L.U):
            for a, axis in enumerate("xy"):
                sl = self.variables[f"{axis}{u}"]
                lbx[sl] = np.maximum(lbx[sl], c[u, :, a] - r)
                ubx[sl] = np.minimum(ubx[sl], c[u, :, a] + r)
        return lbx, ubx

    def solve(self, w0: np.ndarray, p: np.ndarray, *, lbx: np.ndarray | None = None, ubx: np.ndarray | None = None,
              record_every: int = 0, max_iter: int | None = None, deadline: float | None = None) -> Solution:
        """Solve from the initial decision vector ``w0`` with parameters ``p``.

        lbx, ubx : variable bounds (default: the model's; see
        :meth:`position_bounds` for a trust region). record_every : keep every
        such iterate in :attr:`Solution.iterates` (surrogate models only),
        except the returned point itself when the solve ended on a recorded
        iteration (it is the solution, not another iterate).
        max_iter : stop after this many iterations (surrogate models; below
        the back end's own limit); the status is then MAX_ITERATIONS.
        deadline : a ``time.perf_counter()`` instant after which the solve
            stops at its next iteration (surrogate models); the status is then
            TIME_LIMIT.
        """
        t0 = time.perf_counter()
        rec = self._recorder
        if rec is not None:
            rec.reset(record_every, max_iter, deadline)
        elif record_every or max_iter is not None or deadline is not None:
            raise ValueError("record_every, max_iter and deadline need a surrogate model with the iterate recorder")
        try:
            r = self._solver(x0=w0, p=p, lbx=self._lbx if lbx is None else lbx,
                             ubx=self._ubx if ubx is None else ubx, lbg=self._lbg, ubg=self._ubg)
            stats = self._solver.stats()
            status = canonical_status(stats)
            if rec is not None and rec.stopped and stats.get("return_status") == "User_Requested_Stop":
                status = Status.TIME_LIMIT if rec.timed_out else Status.MAX_ITERATIONS
            wopt = np.asarray(r["x"]).ravel()
            fval = float(r["f"])
        except RuntimeError as exc:  # a plugin that raises instead of reporting
            stats = {"return_status": f"exception: {str(exc).splitlines()[-1] if str(exc) else exc}"}
            status = Status.SOLVER_ERROR
            wopt = np.asarray(w0, float)
            fval = float("nan")
        el = time.perf_counter() - t0
        if not np.all(np.isfinite(wopt)):
            status, wopt = Status.SOLVER_ERROR, np.asarray(w0, float)
        gv = np.asarray(self._g_fun(wopt, p)).ravel()
        viol = float(np.max(np.concatenate([[0.0], self._lbg - gv, gv - self._ubg])))
        h, pos = self.layout.unpack(wopt)
        its = list(rec.iterates) if rec is not None else []
        if its and np.array_equal(its[-1][1], wopt):
            # the solve stopped (or converged) at a recorded iteration: the returned point is that iterate, and
            # a caller confirming "the recorded iterates and the last one" would score it twice
            its.pop()
        return Solution(h, pos, wopt[self.variables["hazard"]], status, str(stats.get("return_status", "")),
                        int(stats.get("iter_count", 0) or 0), el, fval, viol, its)


class ModelCache:
    """Built NLP models, kept per scenario and settings so that later solves only re-solve.

    A model is built once for a scenario *object* and the settings it was
    built with, and reused after that (a PSO loop repairs its particles,
    a planner re-plans, on the models it built first). Scenarios are held
    weakly: their models go when the scenario does. Each NLP planner owns
    one (its ``models`` attribute); :func:`solvers.nlp.repair_positions` and
    :func:`solvers.nlp.refine` take one as ``models=``, and use
    :data:`solvers.nlp.DEFAULT_MODELS` without it.
    """

    def __init__(self) -> None:
        self._per: "weakref.WeakKeyDictionary[Scenario, dict]" = weakref.WeakKeyDictionary()

    def get(self, scenario: Scenario, key: tuple, build: Callable[[], Any]) -> Any:
        """The model of ``scenario`` under ``key``, made by ``build()`` the first time."""
        per = self._per.setdefault(scenario, {})
        if key not in per:
            per[key] = build()
        return per[key]

    def team(self, scenario: Scenario, **settings: Any) -> "TeamNLP":
        """The :class:`TeamNLP` of ``scenario`` with these settings (keyword arguments of :class:`TeamNLP`)."""
        opts = settings.get("options") or {}
        key = tuple(sorted((k, repr(v)) for k, v in settings.items() if k != "options")) + (
            tuple(sorted((k, repr(v)) for k, v in opts.items())),)
        return self.get(scenario, key, lambda: TeamNLP(scenario, **settings))

    def count(self, scenario: Scenario) -> int:
        """Models built for ``scenario`` and kept."""
        return len(self._per.get(scenario, {}))

    def clear(self) -> None:
        """Forget every model."""
        self._per.clear()


def starts_of(scenario: Scenario) -> np.ndarray:
    """(U, 3) start states (x m, y m, heading rad) of the scenario's vehicles."""
    return scenario.team.states


__all__ = ["SCALE", "DEFAULT_FOOTPRINT_ORDER", "SOFT_FOOTPRINT_ORDER", "default_footprint_order", "OBJECTIVES", "TeamNLP", "Solution", "Layout", "NamedBlocks", "ModelCache", "canonical_status", "check_solver",
           "solver_options", "sinc_half", "target_columns", "starts_of"]
