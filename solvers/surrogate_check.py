"""Checks of the NLP's smooth surrogates against the evaluator.

:func:`straight_pass_profile` flies straight passes through the evaluator
and through the NLP's own kernel (:mod:`solvers.nlp_model`) with the
calibration of :mod:`solvers.calibration`, and returns both detection
profiles across the pass.
"""

from __future__ import annotations

import numpy as np

from .calibration import half_point


def straight_pass_profile(scenario, *, kind: str = "cdp", footprint_order: int = 8, calibration: str = "pass",
                          terrain: int = 0, on_road: bool = False, xi: tuple[float, float] = (0.0, 1.6),
                          n_targets: int = 2000, n_seeds: int = 16, bins: int = 80, radius_band: float = 0.05,
                          rng: np.random.Generator | int = 0, looks_per_step: int = 1) -> dict:
    """Pass profile of the evaluator and of the NLP surrogate, measured on a straight pass.

    One vehicle of ``scenario`` (its speed, altitude and the scenario's time
    grid) flies a straight pass east across the middle of the region.
    ``n_targets`` stationary targets of terrain code ``terrain`` (and road flag
    ``on_road``, which set ``P_D``) are placed at random along the pass and
    at random offsets ``xi * r`` from it, ``r`` the sensor's footprint radius
    over each target's own terrain altitude; only targets whose ``r`` is within
    ``radius_band`` of the median are kept (over varied terrain the footprint
    radius differs from target to target, and a curve binned over a mixture of
    radii is not the pass profile of any one of them). Per target:

    * the evaluator (:func:`trajopt_sat.evaluation.score_batch`): detection
      (``"cdp"``, ``"g1"``) or observation count (``"g2"``) averaged over
      ``n_seeds`` common-random-number seeds;
    * the surrogate: the NLP's own per-target kernel
      (:class:`solvers.nlp_model.TeamNLP`) on the same path with the columns
      of :func:`solvers.nlp_model.target_columns` -- ``1 - exp(-hazard)``, or
      for ``"g2"`` the expected observation count (the look weights divided
      by each target's ``(sigma_ref/sigma)^2``).

    Returns a dict with the bin centres ``xi``, the binned curves
    ``evaluator`` and ``surrogate``, their 50 % points (of the curves smoothed over 5 bins) ``half_evaluator`` and
    ``half_surrogate`` (for ``"g2"``: where the count falls to half the
    evaluator's count at the centre), ``centre_evaluator`` /
    ``centre_surrogate`` (mean of the innermost tenth of the xi range) and
    ``pd``, ``rho`` (median footprint radius over the distance per sample).

    ``looks_per_step`` m > 1: the evaluator scores the same pass on the grid m
    times finer (its looks every ``dt / m``) while the surrogate stays on
    ``scenario``'s grid with the look weights for m looks per step: the
    check of a plan planned on a coarse grid and scored on a finer one.
    """
    from dataclasses import replace as _replace

    from trajopt_sat.evaluation import CDP_OBJECTIVE, score_batch
    from trajopt_sat.planning import positive_int
    from trajopt_sat.targets import TargetSet

    from .nlp_model import TeamNLP, target_columns

    mf = positive_int("looks_per_step", looks_per_step)
    gen = np.random.default_rng(rng)
    v0 = scenario.vehicles[0]
    xmin, xmax, ymin, ymax = scenario.bounds
    dt = scenario.dt
    margin = 0.02 * (xmax - xmin)
    length = (xmax - xmin) - 2 * margin
    steps = int(length // (v0.speed * dt))
    y0 = 0.5 * (ymin + ymax)
    veh = _replace(v0, start=(xmin + margin, y0), heading=0.0)
    sc = scenario.replace(vehicles=(veh,), threats=(), duration=steps * dt)
    K = sc.n_steps
    times = sc.times
    path = np.zeros((1, 1, K, 2))
    path[0, 0, :, 0] = xmin + margin + v0.speed * dt * np.arange(K)
    path[0, 0, :, 1] = y0
    sensor = sc.sensor
    m = 6 * n_targets  # candidates; those whose footprint radius is near the median are kept
    x_t = xmin + margin + v0.speed * dt * K * gen.uniform(0.2, 0.8, m)
    want = gen.uniform(xi[0], xi[1], m) * gen.choice([-1.0, 1.0], m)
    y_t = np.full(m, y0)
    for _ in range(4):  # the footprint radius depends on the target's own terrain altitude
        alt = sc.world.altitude_at(np.stack([x_t, y_t], axis=1))
        r = sensor.detection_range(veh.altitude - alt)
        y_t = np.clip(y0 + want * r, ymin, ymax)
    alt = sc.world.altitude_at(np.stack([x_t, y_t], axis=1))
    r = sensor.detection_range(veh.altitude - alt)
    near = np.flatnonzero((r > 0) & (np.abs(r / np.median(r[r > 0]) - 1.0) <= radius_band))[:n_targets]
    if near.size < n_targets // 2:
        raise ValueError(f"only {near.size} of {m} candidate targets have a footprint radius within "
                         f"{radius_band:.0%} of the median; widen radius_band")
    n_targets = near.size
    x_t, y_t, alt, r = x_t[near], y_t[near], alt[near], r[near]
    xi_t = np.abs(y_t - y0) / np.maximum(r, 1e-9)
    pos = np.broadcast_to(np.stack([x_t, y_t], axis=1)[None], (K, n_targets, 2)).astype(np.float32)
    ts = TargetSet(times=times, positions=np.ascontiguousarray(pos),
                   terrain=np.full((K, n_targets), int(terrain), dtype=np.int8),
                   on_road=np.full(n_targets, bool(on_road)), ids=np.arange(n_targets, dtype=np.int64),
                   speeds=np.zeros(n_targets))
    pd = float(sensor.detection_probability(np.array([terrain]), np.array([on_road]))[0])
    if mf > 1:  # the evaluator's grid: m looks per step of the surrogate's
        sc_e = sc.replace(dt=dt / mf)
        path_e = np.zeros((1, 1, sc_e.n_steps, 2))
        path_e[0, 0, :, 0] = xmin + margin + v0.speed * (dt / mf) * np.arange(sc_e.n_steps)
        path_e[0, 0, :, 1] = y0
        pos_e = np.broadcast_to(pos[:1], (sc_e.n_steps, n_targets, 2))
        ts_e = TargetSet(times=sc_e.times, positions=np.ascontiguousarray(pos_e),
                         terrain=np.full((sc_e.n_steps, n_targets), int(terrain), dtype=np.int8),
                         on_road=ts.on_road, ids=ts.ids, speeds=ts.speeds)
    else:
        sc_e, path_e, ts_e = sc, path, ts
    # evaluator, per target, averaged over CRN seeds
    ev = np.zeros(n_targets)
    for seed in range(n_seeds):
        for j, part in enumerate(np.array_split(np.arange(n_targets), 8)):
            sub = ts_e.subset(part)
            groups = np.arange(part.size)
            b = score_batch(path_e, sc_e, sub, objective=CDP_OBJECTIVE, seed=seed, groups=groups,
                            n_groups=part.size, information=False)
            ev[part] += (b.observations[0] if kind == "g2" else b.detections[0])
    ev /= n_seeds
    # surrogate: the NLP's per-target kernel on the same path
    cols = target_columns(sc, ts, kind, footprint_order=footprint_order, calibration=calibration,
                          looks_per_step=mf)
    nlp = TeamNLP(sc, "cdp", n_targets=n_targets, footprint_order=footprint_order, options={"max_iter": 1})
    head = np.zeros((1, K))
    w0 = nlp.layout.pack(head, path[0])
    p = nlp.params(np.array([[veh.start[0], veh.start[1], 0.0]]), columns=cols)
    z = nlp.hazards(w0, p)
    if kind == "g2":
        dalt = veh.altitude - alt
        sig_ref = float(np.median(sensor.sigma(np.maximum(veh.altitude - sc.world.altitude_at(
            pos.reshape(-1, 2).astype(float)), 0.0))))
        sur = z / (sig_ref / sensor.sigma(np.maximum(dalt, 0.0))) ** 2
    else:
        sur = 1.0 - np.exp(-z)
    edges = np.linspace(xi[0], xi[1], bins + 1)
    idx = np.clip(np.digitize(xi_t, edges) - 1, 0, bins - 1)
    cnt = np.bincount(idx, minlength=bins)
    keep = cnt > 0
    ce = 0.5 * (edges[1:] + edges[:-1])[keep]
    e_curve = (np.bincount(idx, weights=ev, minlength=bins)[keep] / cnt[keep])
    s_curve = (np.bincount(idx, weights=sur, minlength=bins)[keep] / cnt[keep])
    inner = ce <= xi[0] + 0.1 * (xi[1] - xi[0])
    c_e, c_s = float(e_curve[inner].mean()), float(s_curve[inner].mean())
    def smooth(y):  # a 5-bin running mean: the crossing of a noisy curve is then not biased outward
        k = np.ones(5) / 5.0
        pad = np.concatenate([np.full(2, y[0]), y, np.full(2, y[-1])])
        return np.convolve(pad, k, mode="valid")

    if kind == "g2":
        h_e, h_s = half_point(ce, smooth(e_curve) / c_e), half_point(ce, smooth(s_curve) / c_e)
    else:
        h_e, h_s = half_point(ce, smooth(e_curve)), half_point(ce, smooth(s_curve))
    rho = float(np.median(r) / (v0.speed * dt / mf))
    return {"xi": ce, "evaluator": e_curve, "surrogate": s_curve, "half_evaluator": h_e, "half_surrogate": h_s,
            "centre_evaluator": c_e, "centre_surrogate": c_s, "pd": pd, "rho": rho, "kind": kind,
            "footprint_order": int(footprint_order), "calibration": calibration, "n_targets": int(n_targets)}


__all__ = ["straight_pass_profile"]
