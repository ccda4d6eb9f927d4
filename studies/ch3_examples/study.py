r"""Section 3.5 of the seed: four look patterns scored by G (Figures 3.1–3.6).

No UAV paths and no measurements: each solution is a schedule of looks at one
or two targets, and the CV Kalman filter of system 3.3 (T = 0.1 s,
Q = I m²/s⁴, R = 4 I m²) gives :math:`\operatorname{tr}(I_{n,k})` at each of
the K = 1,000 samples.  Per solution

.. math:: \Phi_k = \sum_n \alpha_{n,k} \lambda_k \operatorname{tr}(I_{n,k}),
          \qquad G = \sum_{k=1}^{1000} \Phi_k,

with α = λ = 1 unless a comparison states otherwise.

Conventions (the seed leaves them open):

* Samples are numbered k = 1..1000; a window "a–b" means looks at every
  sample a ≤ k ≤ b (one look per sample).
* Initial covariance ``p0`` (per axis, right after the first look): two-point
  differencing, the textbook initialisation of a CV track from the first two
  position measurements (Bar-Shalom, Li & Kirubarajan, *Estimation with
  Applications to Tracking and Navigation*, 2001):
  ``[[R, R/T], [R/T, 2R/T²]]`` = ``[[4, 40], [40, 800]]`` (m, m/s)².  The
  position variance is R, as after one look.  :func:`p0_sensitivity` scores
  the early/late pair under other natural choices (diagonal p0 with the
  two-point, a diffuse, or a small velocity variance, and half-open windows);
  across them G moves by about 0.3 %, and the early/late gap (~790) hardly
  at all, because the filter forgets p0 within a few dozen samples.
* Time factor (Figure 3.2): a linear ramp :math:`\lambda_k = k/K`, rising
  from ~0 to 1 over the mission.
* Decaying importance (Figure 3.6): the seed's α of Section 3.6.7,
  :math:`\alpha_{n,k} = \eta^{d_{n,k}}` with η¹⁰ = 0.01 and d the number of
  looks at target n before sample k.

Only the public :func:`trajopt_sat.tracking.information_traces` is used.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from trajopt_sat.files import output_folder
from trajopt_sat.tracking import ETA_DEFAULT, information_traces

#: G reported by the seed for Figure 3.1.
SEED_EARLY_VS_LATE: dict[str, float] = {"early": 16848.0, "late": 16057.0}


@dataclass(frozen=True)
class ExamplesConfig:
    """Model and schedule settings of the Section 3.5 examples (SI units).

    Attributes
    ----------
    n_samples : K, samples per scenario (numbered 1..K).
    dt : sample period T, s.
    accel_var : q, acceleration variance per axis, m²/s⁴.
    meas_var : r, position measurement variance per axis, m².
    eta : importance decay per look for Figure 3.6.
    early, late : look windows (first, last sample, inclusive) of 3.5.1.
    first_track, second_track : windows of 3.5.3 (target 1, then target 2 or
        target 1 again).
    continuous : window of the single, continuously tracked target of 3.5.4.
    brief : the two brief windows (one per target) of 3.5.4.
    """

    n_samples: int = 1000
    dt: float = 0.1
    accel_var: float = 1.0
    meas_var: float = 4.0
    eta: float = ETA_DEFAULT
    early: tuple[int, int] = (200, 700)
    late: tuple[int, int] = (400, 900)
    first_track: tuple[int, int] = (100, 200)
    second_track: tuple[int, int] = (400, 600)
    continuous: tuple[int, int] = (100, 1000)
    brief: tuple[tuple[int, int], tuple[int, int]] = field(default=((100, 200), (500, 600)))


def two_point_p0(meas_var: float, dt: float) -> NDArray[np.float64]:
    """Two-point-differencing covariance of (x, vx, y, vy), (m, m/s)².

    Per axis, position = last measurement and velocity = difference of the
    last two over T: ``[[r, r/T], [r/T, 2r/T²]]``.
    """
    blk = np.array([[meas_var, meas_var / dt], [meas_var / dt, 2.0 * meas_var / dt**2]])
    p0 = np.zeros((4, 4))
    p0[0:2, 0:2] = blk
    p0[2:4, 2:4] = blk
    return p0


def _diag_p0(pos_var: float, vel_var: float) -> NDArray[np.float64]:
    return np.diag([pos_var, vel_var, pos_var, vel_var])


def looks_window(n_samples: int, *windows: tuple[int, int]) -> NDArray[np.bool_]:
    """Boolean looks (K,) with a look at each sample a..b (1-based, inclusive) of each window."""
    looks = np.zeros(n_samples, dtype=bool)
    for a, b in windows:
        looks[a - 1 : b] = True
    return looks


def _traces(looks: NDArray[np.bool_], cfg: ExamplesConfig, p0: NDArray[np.float64]) -> NDArray[np.float64]:
    return information_traces(looks, dt=cfg.dt, accel_var=cfg.accel_var, meas_var=cfg.meas_var, p0=p0)


def _decay(looks: NDArray[np.bool_], eta: float) -> NDArray[np.float64]:
    """α_k = η^{d_k}, d_k = looks strictly before sample k."""
    d = np.concatenate([[0], np.cumsum(looks.astype(np.int64))[:-1]])
    return eta**d


@dataclass(frozen=True)
class Comparison:
    """Two solutions of one comparison: Φ_k per sample and G = Σ Φ_k for each."""

    title: str
    phi: dict[str, NDArray[np.float64]]

    @property
    def g(self) -> dict[str, float]:
        return {name: float(v.sum()) for name, v in self.phi.items()}


def compute(cfg: ExamplesConfig, p0: NDArray[np.float64]) -> dict[str, Comparison]:
    """The four comparisons of Section 3.5 with initial covariance ``p0``."""
    K = cfg.n_samples
    k = np.arange(1, K + 1)
    early = _traces(looks_window(K, cfg.early), cfg, p0)
    late = _traces(looks_window(K, cfg.late), cfg, p0)
    lam = k / K

    first = _traces(looks_window(K, cfg.first_track), cfg, p0)
    new_target = _traces(looks_window(K, cfg.second_track), cfg, p0)
    same_target = _traces(looks_window(K, cfg.first_track, cfg.second_track), cfg, p0)

    cont_looks = looks_window(K, cfg.continuous)
    brief_looks = np.stack([looks_window(K, w) for w in cfg.brief], axis=1)
    cont = _traces(cont_looks, cfg, p0)
    brief = _traces(brief_looks, cfg, p0)  # (K, 2)
    alpha_brief = np.stack([_decay(brief_looks[:, n], cfg.eta) for n in range(2)], axis=1)
    return {
        "early_vs_late": Comparison("3.1: early vs late detection", {"early": early, "late": late}),
        "time_factor": Comparison(
            "3.3: time factor lambda_k = k/K", {"early": lam * early, "late": lam * late}
        ),
        "two_vs_one": Comparison(
            "3.4: a new target vs the same target re-acquired",
            {"two_targets": first + new_target, "one_target": same_target},
        ),
        "importance": Comparison(
            "3.5: importance alpha = 1",
            {"two_targets_brief": brief.sum(axis=1), "one_target_continuous": cont},
        ),
        "importance_decay": Comparison(
            "3.6: importance alpha = eta^d",
            {
                "two_targets_brief": (alpha_brief * brief).sum(axis=1),
                "one_target_continuous": _decay(cont_looks, cfg.eta) * cont,
            },
        ),
    }


def p0_sensitivity(cfg: ExamplesConfig) -> list[dict[str, object]]:
    """G of the early/late pair (3.5.1) under several natural initial covariances.

    Also the same for the default p0 with half-open windows (last sample
    excluded), to show the size of the window-convention effect.
    """
    r, T = cfg.meas_var, cfg.dt
    choices: list[tuple[str, NDArray[np.float64], ExamplesConfig]] = [
        ("two-point differencing [[R, R/T], [R/T, 2R/T^2]] (used)", two_point_p0(r, T), cfg),
        ("diag(R, 2R/T^2) (two-point variances, no correlation)", _diag_p0(r, 2 * r / T**2), cfg),
        ("diag(R, 1e6) (diffuse velocity)", _diag_p0(r, 1e6), cfg),
        ("diag(R, 100) (velocity sd 10 m/s)", _diag_p0(r, 100.0), cfg),
        ("diag(R, 1) (velocity sd 1 m/s)", _diag_p0(r, 1.0), cfg),
        (
            "two-point, windows exclude last sample",
            two_point_p0(r, T),
            ExamplesConfig(
                **{
                    **asdict(cfg),
                    "early": (cfg.early[0], cfg.early[1] - 1),
                    "late": (cfg.late[0], cfg.late[1] - 1),
                    "brief": cfg.brief,
                }
            ),
        ),
    ]
    rows: list[dict[str, object]] = []
    for label, p0, c in choices:
        K = c.n_samples
        e = float(_traces(looks_window(K, c.early), c, p0).sum())
        lt = float(_traces(looks_window(K, c.late), c, p0).sum())
        rows.append(
            {
                "p0": label,
                "early": e,
                "late": lt,
                "early_rel_err": e / SEED_EARLY_VS_LATE["early"] - 1.0,
                "late_rel_err": lt / SEED_EARLY_VS_LATE["late"] - 1.0,
            }
        )
    return rows


_STYLE = {0: {"color": "tab:blue", "linestyle": "-"}, 1: {"color": "tab:red", "linestyle": "-."}}


def _plot(comp: Comparison, path: Path, ylabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    for i, (name, phi) in enumerate(comp.phi.items()):
        k = np.arange(1, phi.size + 1)
        ax.plot(k, phi, label=f"{name}: G = {phi.sum():,.1f}", **_STYLE[i % 2])
    ax.set_xlabel("sample k")
    ax.set_ylabel(ylabel)
    ax.set_title(comp.title)
    ax.legend()
    ax.grid(True, alpha=0.3)
    save_figure(fig, path, dpi=100)


def _plot_time_factor(cfg: ExamplesConfig, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trajopt_sat.plotting import save_figure

    k = np.arange(1, cfg.n_samples + 1)
    fig, ax = plt.subplots(figsize=(7.0, 3.0))
    ax.plot(k, k / cfg.n_samples, color="k")
    ax.set_xlabel("sample k")
    ax.set_ylabel(r"time factor $\lambda_k$")
    ax.set_title("3.2: time factor")
    ax.grid(True, alpha=0.3)
    save_figure(fig, path, dpi=100)


def run(out_dir: str | Path, cfg: ExamplesConfig | None = None, *, figures: bool = True) -> dict[str, object]:
    """Compute the comparisons, write ``results.json`` (and PNG figures) to ``out_dir``.

    Returns the dictionary written to ``results.json``: for each of
    ``early_vs_late``, ``time_factor``, ``two_vs_one``, ``importance`` the two
    G values (``importance`` is Figure 3.6's pair, scored with the decaying
    importance factor; ``importance_alpha_1`` is Figure 3.5's, alpha = 1), the
    seed's values for 3.5.1, the p0 used and its sensitivity table.
    """
    cfg = cfg or ExamplesConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    p0 = two_point_p0(cfg.meas_var, cfg.dt)
    comps = compute(cfg, p0)
    results: dict[str, object] = {
        "early_vs_late": comps["early_vs_late"].g,
        "time_factor": comps["time_factor"].g,
        "two_vs_one": comps["two_vs_one"].g,
        "importance": comps["importance_decay"].g,
        "importance_alpha_1": comps["importance"].g,
        "seed": {
            "early_vs_late": SEED_EARLY_VS_LATE,
            "time_factor": "late > early",
            "two_vs_one": "two_targets > one_target",
            "importance": "two_targets_brief > one_target_continuous (decaying alpha, Figure 3.6)",
            "importance_alpha_1": "one_target_continuous > two_targets_brief (alpha = 1, Figure 3.5)",
        },
        "p0": {
            "choice": "two-point differencing, per axis [[R, R/T], [R/T, 2R/T^2]]",
            "matrix": p0.tolist(),
            "order": ["x", "vx", "y", "vy"],
        },
        "p0_sensitivity": p0_sensitivity(cfg),
        "config": {
            **asdict(cfg),
            "time_factor": "lambda_k = k/K",
            "importance_decay": "alpha_{n,k} = eta^{d_{n,k}}",
            "samples": "k = 1..K, windows inclusive",
        },
    }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    if figures:
        ylabel = r"$\Phi_k$"
        _plot(comps["early_vs_late"], out / "fig3_1_early_vs_late.png", ylabel)
        _plot_time_factor(cfg, out / "fig3_2_time_factor.png")
        _plot(comps["time_factor"], out / "fig3_3_time_factor_applied.png", r"$\lambda_k \Phi_k$")
        _plot(comps["two_vs_one"], out / "fig3_4_two_vs_one.png", ylabel)
        _plot(comps["importance"], out / "fig3_5_importance_alpha1.png", ylabel)
        _plot(comps["importance_decay"], out / "fig3_6_importance_decay.png", r"$\sum_n \alpha_{n,k} tr(I_{n,k})$")
    return results


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m studies.ch3_examples [--out DIR] [--no-figures]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m studies.ch3_examples", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=output_folder, default="out/ch3_examples",
                        help="output folder (default: out/ch3_examples)")
    parser.add_argument("--no-figures", action="store_true", help="write results.json only")
    args = parser.parse_args(argv)
    results = run(args.out, figures=not args.no_figures)
    for key in ("early_vs_late", "time_factor", "two_vs_one"):
        print(key, {k: round(v, 1) for k, v in results[key].items()})  # type: ignore[union-attr]
    for key in ("importance", "importance_alpha_1"):
        print(key, {k: round(v, 3) for k, v in results[key].items()})  # type: ignore[union-attr]
    print(f"wrote {Path(args.out) / 'results.json'}")
    return 0
