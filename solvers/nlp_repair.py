r"""The repair NLP solved one UAV at a time in stage-wise (optimal-control) form.

The repair NLP of :class:`solvers.nlp_model.TeamNLP` (``kind="repair"``) is
*separable* over the UAVs of a team: its objective is a sum of per-UAV terms
(least squares to that UAV's waypoints plus its turn regulariser) and every
constraint (start state, arc dynamics, turn bound, region, threat keep-out)
involves one UAV only. The team's optimum is therefore the set of the UAVs'
own optima, and this module solves one small NLP per UAV and candidate:

* stage ``k`` (``k = 0..K-1``) has the state :math:`X_k = (x_k, y_k, \psi_k)`
  (km, km, rad) and, for ``k < K-1``, the control :math:`\delta_k` (rad), the
  heading change over the step;
* the exact arc step :math:`X_{k+1} = (x_k + s\,\mathrm{sinc}(\delta_k/2)
  \cos(\psi_k + \delta_k/2),\ y_k + s\,\mathrm{sinc}(\delta_k/2)
  \sin(\psi_k + \delta_k/2),\ \psi_k + \delta_k)` with :math:`s = v\,\Delta t`
  (km), the same guarded sinc as the team model;
* the turn bound :math:`|\delta_k| \le \omega_{max}\Delta t` and the region
  (``margin`` m plus one arc's bulge, :func:`trajopt_sat.paths.arc_bulge`,
  inside the edge, so the arcs between samples stay inside too) as variable
  bounds;
* threat keep-out :math:`|p_k - c_m|^2 \ge (r_m + \text{margin})^2` at every
  step the threat is active, and the start state :math:`X_0 = s_u`, as
  constraints of their stage;
* the objective :math:`\sum_j |p_{k_j} - w_j|^2 + \text{smoothing}
  \sum_k (\delta_k / (\omega_{max}\Delta t))^2` (km\ :sup:`2`), i.e. the
  team objective restricted to one UAV.

This is the team NLP with the heading differences named as variables, so the
optimum is the same. Variables and constraints are ordered stage by stage, so
the structure-exploiting interior point solver FATROP (a Riccati recursion per
iteration, linear in the horizon) solves it; IPOPT and the other CasADi
plugins accept the same model. Start state, step length, turn limit and
waypoints are parameters, so one model serves every UAV and candidate of a
scenario.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from typing import Any, Callable, Mapping

import casadi as ca
import numpy as np

from trajopt_sat.paths import arc_bulge
from trajopt_sat.scenario import Scenario

from trajopt_sat.planning import Status, UnknownOptionError
from .nlp_model import _GENERIC, SCALE, NamedBlocks, canonical_status, check_solver, sinc_half, solver_options

#: default options per back end (FATROP's own options are routed into its ``fatrop`` dict)
DEFAULTS: dict[str, dict[str, Any]] = {
    "fatrop": {"expand": True, "max_iter": 300, "tol": 1e-4},
    "ipopt": {"expand": True, "mu_strategy": "adaptive", "max_iter": 300},
}

#: FATROP option sets already probed and accepted (a fact about the installed FATROP, kept for the process)
_FATROP_CHECKED: dict[tuple, None] = {}


def _probe_fatrop(opts: Mapping[str, Any]) -> str | None:
    """None when FATROP accepts every option in ``opts`` (a three-variable test solve), else the error."""
    x = ca.SX.sym("x", 3)
    o = {"structure_detection": "none", "print_time": False, "fatrop": dict(opts, print_level=0)}
    try:
        s = ca.nlpsol("probe", "fatrop", {"x": x, "f": ca.sumsqr(x - 1), "g": x[0] + x[1]}, o)
        s(x0=0, lbg=0, ubg=1)
    except RuntimeError as exc:
        return str(exc).splitlines()[-1] if str(exc) else repr(exc)
    return None


def fatrop_options(options: Mapping[str, Any] | None) -> dict:
    """CasADi options for FATROP: generic/plugin keys at the top, FATROP's own (``max_iter``, ``tol``,
    ``mu_init``...) in its ``fatrop`` dict (with or without a ``fatrop.`` prefix).

    An option FATROP does not know raises :class:`~trajopt_sat.planning.UnknownOptionError` naming it.
    """
    plugin = set(ca.nlpsol_options("fatrop"))
    top: dict[str, Any] = {"print_time": False}
    nested: dict[str, Any] = {"print_level": 0}
    for k, v in dict(options or {}).items():
        if k.startswith("fatrop."):
            nested[k[len("fatrop."):]] = v
        elif k == "fatrop" and isinstance(v, Mapping):
            nested.update(v)
        elif k in _GENERIC or k in plugin:
            top[k] = v
        else:
            nested[k] = v
    user = {k: v for k, v in nested.items() if k != "print_level"}
    key = tuple(sorted((k, repr(v)) for k, v in user.items()))
    if key not in _FATROP_CHECKED:
        if _probe_fatrop(user) is not None:
            bad = [k for k, v in user.items() if _probe_fatrop({k: v}) is not None]
            raise UnknownOptionError(
                f"NLP solver 'fatrop': unknown option(s) or invalid value(s) {bad or sorted(user)}")
        _FATROP_CHECKED[key] = None
    top["fatrop"] = nested
    return top


class _CompileError(RuntimeError):
    """The C compiler failed on the model (jit)."""


class UavRepairNLP:
    """The repair NLP of one UAV of ``scenario`` in stage-wise form, built once and solved many times.

    wp_steps : (J,) strictly increasing step indices in 1..K-1; solver :
    CasADi NLP plugin (``"fatrop"`` uses the stage structure; others see a
    plain sparse NLP); options : its options, used as given (see
    :func:`fatrop_options`, or :func:`solvers.nlp_model.solver_options` for
    the other plugins; :data:`DEFAULTS` holds the repair's defaults);
    margin : metres kept inside the region and outside threats; smoothing :
    weight (km^2) of the turn regulariser sum((delta/(omega dt))^2);
    jit : compile the model's functions to C with gcc (CasADi's JIT, about
    1 s once; the solves then take about a third less time); None compiles
    when gcc is on the PATH and falls back to the interpreted model if the
    compilation fails. Without it the model is expanded to SX (option
    ``expand``, on by default).

    Decision vector per stage ``k``: ``[x_k (km), y_k (km), psi_k (rad)]``
    then, for ``k < K-1``, ``delta_k`` (rad); :attr:`variables` names the
    four interleaved blocks ``x``, ``y``, ``psi``, ``delta``. Parameters
    (:attr:`parameters`): ``start`` ``[x0 (km), y0 (km), psi0 (rad)]``,
    ``arc`` ``[v dt (km), omega_max dt (rad)]``, ``waypoints`` (2J, km, x/y
    interleaved).
    """

    def __init__(self, scenario: Scenario, wp_steps, *, solver: str = "fatrop",
                 options: Mapping[str, Any] | None = None, margin: float = 5.0, smoothing: float = 1e-4,
                 jit: bool | None = None) -> None:
        self.scenario = scenario
        self.jit = check_jit(jit)
        self._called = False  # the first solve compiles derivative functions (see _jit_workdir)
        auto_jit = jit is None
        self.wp_steps = tuple(int(s) for s in wp_steps)
        self.solver = check_solver(solver)
        self.margin = float(margin)
        self.smoothing = float(smoothing)
        K = scenario.n_steps
        if not self.wp_steps or any(b <= a for a, b in zip(self.wp_steps, self.wp_steps[1:])) \
                or self.wp_steps[0] < 1 or self.wp_steps[-1] > K - 1:
            raise ValueError(f"waypoint steps must increase within 1..{K - 1}, got {list(self.wp_steps)}")
        if solver == "fatrop":
            self._opts = fatrop_options(options)
        else:
            self._opts = solver_options(solver, options, hessian="exact")
        try:
            self._build()
        except _CompileError:
            if not auto_jit:
                raise
            self.jit = False  # no working compiler after all: the interpreted model
            self._build()

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        sc = self.scenario
        K, J = sc.n_steps, len(self.wp_steps)
        m_km = self.margin / SCALE
        # one stage in SX: the arc step and the turn regulariser
        Xs, ds, prs = ca.SX.sym("X", 3), ca.SX.sym("d"), ca.SX.sym("pr", 2)  # pr: step length km, turn limit rad
        arc = prs[0] * sinc_half(ds)
        mid = Xs[2] + 0.5 * ds
        stage = ca.Function("arc_step", [Xs, ds, prs],
                            [ca.vertcat(Xs[0] + arc * ca.cos(mid), Xs[1] + arc * ca.sin(mid), Xs[2] + ds),
                             self.smoothing * (ds / prs[1]) ** 2])
        thr = [(th.position[0] / SCALE, th.position[1] / SCALE, (th.radius / SCALE + m_km) ** 2,
                th.active(sc.times)) for th in sc.threats]
        thr = [t for t in thr if t[3].any()]
        nT = len(thr)
        self.variables = NamedBlocks.interleaved(("x", "y", "psi", "delta"), 4 * K - 1)
        self.parameters = pb = NamedBlocks()
        pb.add("start", 3)
        pb.add("arc", 2)
        pb.add("waypoints", 2 * J)
        # the whole horizon in MX: the stage functions mapped over the K-1 steps
        p = ca.MX.sym("p", pb.size)
        W = ca.MX.sym("w", self.variables.size)
        Wm = ca.reshape(ca.vertcat(W, ca.MX(1, 1)), 4, K)  # column k: x_k, y_k, psi_k, delta_k
        X, D = Wm[0:3, :], Wm[3, 0:K - 1]
        nxt, reg = stage.map(K - 1)(X[:, 0:K - 1], D, ca.repmat(p[pb["arc"]], 1, K - 1))
        gap = X[:, 1:] - nxt  # (3, K-1)
        f = ca.sumsqr(X[0:2, list(self.wp_steps)] - ca.reshape(p[pb["waypoints"]], 2, J)) + ca.sum2(reg)
        init = X[:, 0] - p[pb["start"]]
        lo_thr = np.full((nT, K), -np.inf)
        if nT:
            Xt = ca.SX.sym("Xt", 3)
            dist = ca.Function("threat_d2", [Xt], [ca.vertcat(*[(Xt[0] - cx) ** 2 + (Xt[1] - cy) ** 2
                                                               for cx, cy, _, _ in thr])])
            T = dist.map(K)(X)  # (nT, K)
            for i, (_, _, r2, act) in enumerate(thr):
                lo_thr[i, act] = r2  # inactive steps: the row is unbounded
            path = ca.vertcat(gap, T[:, 0:K - 1])
            G = ca.vertcat(gap[:, 0], init, T[:, 0], ca.reshape(path[:, 1:], -1, 1), T[:, K - 1])
        else:
            G = ca.vertcat(gap[:, 0], init, ca.reshape(gap[:, 1:], -1, 1))
        # bounds in the same order: stage k = [gap_k (3), path rows of stage k]
        lbg = [np.zeros(3), np.zeros(3), lo_thr[:, 0]]
        for k in range(1, K - 1):
            lbg += [np.zeros(3), lo_thr[:, k]]
        lbg.append(lo_thr[:, K - 1])
        self._lbg = np.concatenate(lbg)
        self._ubg = np.where(self._lbg == 0.0, 0.0, np.inf)  # equalities; keep-out rows (and unbounded ones)
        xmin, xmax, ymin, ymax = sc.bounds
        vb = self.variables
        lbw = np.full(vb.size, -np.inf)
        ubw = np.full(vb.size, np.inf)
        # samples this far inside keep the arcs between them inside too
        m = self.margin + max(arc_bulge(v.speed, v.max_turn_rate, sc.dt) for v in sc.vehicles)
        lbw[vb["x"]], ubw[vb["x"]] = (xmin + m) / SCALE, (xmax - m) / SCALE
        lbw[vb["y"]], ubw[vb["y"]] = (ymin + m) / SCALE, (ymax - m) / SCALE
        self._lbw, self._ubw = lbw, ubw
        self.n_params = pb.size
        opts = dict(self._opts)
        if self.jit:
            opts.pop("expand", None)
            opts.update(jit=True, compiler="shell", jit_options={"flags": ["-O2"], "verbose": False},
                        jit_name="trajopt_sat_repair")
        if self.solver == "fatrop":
            opts.update(structure_detection="manual", N=K - 1, nx=[3] * K, nu=[1] * (K - 1) + [0],
                        ng=[3 + nT] + [nT] * (K - 1))
        try:
            with _jit_workdir(self.jit):
                self._solver = ca.nlpsol("uav_repair", self.solver, {"x": W, "p": p, "f": f, "g": G}, opts)
        except RuntimeError as exc:
            msg = str(exc)
            last = msg.splitlines()[-1] if msg else msg
            if self.jit and ("compil" in msg.lower() or "jit" in msg.lower()):
                raise _CompileError(f"compiling the repair model failed: {last}") from None
            raise UnknownOptionError(f"NLP solver {self.solver!r} rejected its options: {last}") from None
        self._g_fun = ca.Function("g", [W, p], [G]).expand()

    # ------------------------------------------------------------------ data
    def pack(self, headings: np.ndarray, positions_m: np.ndarray) -> np.ndarray:
        """Decision vector from one UAV's headings (K,) rad and positions (K, 2) m."""
        h = np.asarray(headings, float)
        p = np.asarray(positions_m, float) / SCALE
        vb = self.variables
        out = np.empty(vb.size)
        out[vb["x"]], out[vb["y"]], out[vb["psi"]] = p[:, 0], p[:, 1], h
        out[vb["delta"]] = np.diff(h)
        return out

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(headings (K,) rad, positions (K, 2) m) from a decision vector."""
        a = np.asarray(w, float).ravel()
        vb = self.variables
        return a[vb["psi"]].copy(), np.stack([a[vb["x"]], a[vb["y"]]], axis=-1) * SCALE

    def params(self, start: np.ndarray, speed: float, max_turn_rate: float, waypoints: np.ndarray) -> np.ndarray:
        """Parameters from a start (x m, y m, heading rad), speed m/s, turn rate rad/s and waypoints (J, 2) m."""
        st = np.asarray(start, float)
        wp = np.asarray(waypoints, float).reshape(len(self.wp_steps), 2) / SCALE
        pb = self.parameters
        out = np.empty(pb.size)
        out[pb["start"]] = st[0] / SCALE, st[1] / SCALE, st[2]
        out[pb["arc"]] = speed * self.scenario.dt / SCALE, max_turn_rate * self.scenario.dt
        out[pb["waypoints"]] = wp.ravel()
        return out

    def bounds(self, max_turn_rate: float) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds (lbx, ubx) for a UAV turning at most ``max_turn_rate`` rad/s."""
        lim = max_turn_rate * self.scenario.dt
        lbx, ubx = self._lbw.copy(), self._ubw.copy()
        lbx[self.variables["delta"]], ubx[self.variables["delta"]] = -lim, lim
        return lbx, ubx

    # ------------------------------------------------------------------ solve
    def solve(self, w0: np.ndarray, p: np.ndarray, lbx: np.ndarray, ubx: np.ndarray
              ) -> tuple[np.ndarray, Status, float]:
        """Solve from ``w0``: (decision vector, canonical status, max constraint violation in model units).

        A plugin that raises or returns non-finite values gives SOLVER_ERROR and ``w0``.
        """
        try:
            with _jit_workdir(self.jit and not self._called):  # derivative functions compile at the first call
                r = self._solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg)
            self._called = True
            status = canonical_status(self._solver.stats())
            wopt = np.asarray(r["x"]).ravel()
        except RuntimeError:
            status, wopt = Status.SOLVER_ERROR, np.asarray(w0, float)
        if not np.all(np.isfinite(wopt)):
            status, wopt = Status.SOLVER_ERROR, np.asarray(w0, float)
        gv = np.asarray(self._g_fun(wopt, p)).ravel()
        viol = float(np.max(np.concatenate([[0.0], self._lbg - gv, gv - self._ubg, lbx - wopt, wopt - ubx])))
        return wopt, status, viol

    @property
    def iterations(self) -> int:
        """Iterations of the last solve."""
        return int(self._solver.stats().get("iter_count", 0) or 0)


def solve_batch(model: UavRepairNLP, scenario: Scenario, starts: np.ndarray, waypoints: np.ndarray,
                headings0: np.ndarray, positions0: np.ndarray, *,
                retry: Callable[[], UavRepairNLP] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Solve every UAV of every candidate; returns headings (B, U, K) rad and usable (B, U) bool.

    starts : (U, 3) x m, y m, heading rad; waypoints : (B, U, J, 2) m;
    headings0 (B, U, K) rad, positions0 (B, U, K, 2) m : the warm starts.
    A solve is usable when it ended with a constraint violation of at most
    1e-3 model units (km or rad), whatever the solver's status (the exact
    re-integration and check follow). Each solve depends on its own
    candidate only. retry : builds the model that re-solves, from the same
    warm start, the UAVs whose solve was not usable.
    """
    B, U, K = np.asarray(headings0).shape
    n = B * U
    W0 = np.empty((n, model.variables.size))
    Pm = np.empty((n, model.n_params))
    LB = np.empty_like(W0)
    UB = np.empty_like(W0)
    for b in range(B):
        for u, v in enumerate(scenario.vehicles):
            i = b * U + u
            LB[i], UB[i] = model.bounds(v.max_turn_rate)
            W0[i] = np.clip(model.pack(headings0[b, u], positions0[b, u]), LB[i], UB[i])
            Pm[i] = model.params(starts[u], v.speed, v.max_turn_rate, waypoints[b, u])
    W = np.empty_like(W0)
    ok = np.empty(n, dtype=bool)
    for i in range(n):
        W[i], _, viol = model.solve(W0[i], Pm[i], LB[i], UB[i])
        ok[i] = viol <= 1e-3
    if retry is not None and not ok.all():
        second = retry()
        for i in np.flatnonzero(~ok):
            w, _, viol = second.solve(W0[i], Pm[i], LB[i], UB[i])
            if viol <= 1e-3:
                W[i], ok[i] = w, True
    heads = np.stack([model.unpack(w)[0] for w in W]).reshape(B, U, K)
    return heads, ok.reshape(B, U)


def compiler_available() -> bool:
    """True when ``gcc`` (the compiler CasADi's JIT calls) is on the PATH."""
    return shutil.which("gcc") is not None


_JIT_DIR: list[str] = []


def _jit_dir() -> str:
    """This process's private folder for CasADi's compiled code (under the system's temporary folder).

    Made again if it has gone (a temporary-folder cleaner, or a forked
    worker whose parent's folder was removed)."""
    if not _JIT_DIR or not os.path.isdir(_JIT_DIR[0]):
        _JIT_DIR[:] = [tempfile.mkdtemp(prefix="trajopt_sat-casadi-")]
    return _JIT_DIR[0]


@contextlib.contextmanager
def _jit_workdir(active: bool):
    """While compiling, CasADi works in a private folder under the system's temporary folder.

    CasADi writes the generated C file and the compiled library to its
    temporary work directory (the current directory by default) and removes
    them only when the compiled function is destroyed, which an interpreter
    exit or a killed process may skip: a user's working directory would
    collect ``jit_tmp*.c`` and ``tmp_casadi_compiler_shell*.so`` files. What
    CasADi does not remove stays in the system's temporary folder; the
    previous setting is restored. It changes the process's current
    directory while it is active (the model's build and its first solve), so
    it is not safe while other threads use relative paths.
    """
    if not active:
        yield
        return
    before_tmp, before_cwd = ca.GlobalOptions.getTempWorkDir(), os.getcwd()
    os.chdir(_jit_dir())  # the generated C file is written to the current directory
    ca.GlobalOptions.setTempWorkDir(_jit_dir() + os.sep)
    try:
        yield
    finally:
        ca.GlobalOptions.setTempWorkDir(before_tmp)
        os.chdir(before_cwd)


def check_jit(jit) -> bool:
    """``jit`` as a bool (None: compile when a C compiler is available); ValueError naming a bad value."""
    if jit is None:
        return compiler_available()
    if not isinstance(jit, (bool, np.bool_)):
        raise ValueError(f"jit must be True, False or None (compile when a C compiler is available), got jit={jit!r}")
    if jit and not compiler_available():
        raise ValueError("jit=True needs the C compiler gcc on the PATH; use jit=False")
    return bool(jit)


def check_method(method: str) -> str:
    """``method`` if it is a repair method (``"uav"`` or ``"team"``), else ValueError naming it."""
    if method not in ("uav", "team"):
        raise ValueError(f"repair method must be 'uav' (one stage-wise NLP per UAV) or 'team' "
                         f"(one team NLP per candidate), got method={method!r}")
    return method


__all__ = ["UavRepairNLP", "solve_batch", "fatrop_options", "check_method",
           "check_jit", "compiler_available", "DEFAULTS"]
