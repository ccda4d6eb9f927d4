"""Streaming evaluation: millions of targets in bounded memory, chunk by chunk, locally or on Dask.

:func:`trajopt_sat.evaluation.evaluate` scores a plan against a target set
held in memory: every target's whole trajectory, ~6.5 KB per target on the
Chapter 3 grid (721 samples of float32 positions and an int8 terrain code),
so ten million targets do not fit a 24 GB machine. :func:`evaluate_stream`
scores the targets ``0 .. n-1`` of a seed without ever holding more than a
chunk of them:

* **targets** come from :func:`trajopt_sat.sampling.sample_targets_counter`,
  each a pure function of ``(seed, id)``, so a chunk is drawn on its own;
* **blocks.** Ids are cut into blocks of ``block`` targets (default
  :data:`BLOCK`). The evaluator gives, for each (block, run) pair, the sums of
  G, G1, G2, detections and observations over the pair's targets in id
  order; the run totals are these partial sums added **in (block, run)
  order**. A target's own figures depend on nothing but the target, the plan
  and the seed (its draws are its own, its looks' uniforms are keyed by its
  id, its filter runs alone), so a pair's sum, and the result, are the same
  to the last bit whatever the chunk size, the number of workers or the
  order in which chunks finish, locally or on a Dask cluster. ``block`` is
  part of what is computed (it fixes the order of the floating-point
  additions); ``memory``, the chunks and the executor are not;
* **chunks** are runs of whole blocks, one task each, drawn and scored in
  one call: the memory budget sets how many blocks a chunk holds
  (:func:`chunk_blocks`, from :func:`target_bytes`), so peak memory depends
  on the budget, not on the number of targets;
* **runs** (groups for the standard errors) are consecutive id ranges,
  ``runs`` of (nearly) equal size, as :func:`~trajopt_sat.evaluation.evaluate`
  splits a set.

The per-step information curve (``Evaluation.phi``) is not kept: it would
be a sum over each chunk's tracked targets, whose order depends on the chunk.
Use :func:`~trajopt_sat.evaluation.evaluate` on a sample for it.

A study or a command that must survive being stopped passes a
:class:`~trajopt_sat.executor.RunStore`: each finished chunk's partial sums
are written as it completes (exact: JSON keeps every bit of a float), and a
run started again with the same folder computes only the missing chunks.

The streamed figures are statistically the same as the in-memory
evaluator's on a :func:`~trajopt_sat.targets.sample_targets` set of the same
size (the same law, other draws), not bit-equal to them.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .evaluation import (G1_OBJECTIVE, Evaluation, Objective, check_scored_plan, evaluation_from_runs, kill_steps,
                         run_edges, score_batch)
from .paths import Plan
from .looks import check_look_keys
from .sampling import sample_targets_counter
from .scenario import Scenario

__all__ = ["BLOCK", "evaluate_stream", "chunk_blocks", "target_bytes", "score_chunk", "stream_targets"]

#: targets per block (the unit of the partial sums; see the module docstring)
BLOCK = 4096
#: memory budget of one chunk when none is given, bytes
DEFAULT_MEMORY = 2 ** 30


def target_bytes(scenario: Scenario) -> int:
    """Peak memory of drawing and scoring one target on ``scenario``'s grid, bytes (an estimate).

    The target (8 B of float32 position and 1 B of terrain per sample) and
    the evaluator's work arrays for it, measured at less than as much again
    (about 9.5 KB per target on the 721 samples of Chapter 3).
    """
    return int(2 * 9 * len(scenario.times))


def chunk_blocks(scenario: Scenario, memory: float | None = None, *, block: int = BLOCK) -> int:
    """How many blocks a chunk holds within ``memory`` bytes (at least one: a smaller budget is an error)."""
    memory = DEFAULT_MEMORY if memory is None else memory
    if isinstance(memory, bool) or not isinstance(memory, (int, float, np.integer, np.floating)) \
            or not math.isfinite(memory) or memory <= 0:
        raise ValueError(f"memory must be a positive number of bytes, got {memory!r}")
    one = target_bytes(scenario) * block
    if memory < one:
        raise ValueError(f"memory = {memory / 2 ** 20:.1f} MiB is less than one block of {block:,} targets needs "
                         f"on this scenario ({one / 2 ** 20:.1f} MiB): give more memory (or evaluate_stream a "
                         "smaller block)")
    return max(1, int(memory // one))


def stream_targets(scenario: Scenario, ids: np.ndarray, seed: int, *, out=None):
    """The targets ``ids`` of the stream ``seed`` on ``scenario``'s grid (its prior and motion)."""
    return sample_targets_counter(scenario.world, ids, scenario.times, seed, prior=scenario.prior,
                                  motion=scenario.motion, out=out)


_BUFFERS = threading.local()


def _buffers(K: int, N: int, slot: int) -> tuple[np.ndarray, np.ndarray]:
    """Target arrays for ``N`` targets over ``K`` samples, reused from call to call in this thread.

    A chunk draws into two slots in turn (one is drawn while the other is
    scored); a fresh array of this size costs a page fault per 4 KB, which
    on the Chapter 3 grid is as much time as scoring it.
    """
    pool = getattr(_BUFFERS, "pool", None)
    if pool is None:
        pool = _BUFFERS.pool = {}
    have = pool.get(slot)
    if have is None or have[0].shape[0] != K or have[0].shape[1] < N:
        have = pool[slot] = (np.empty((K, N, 2), np.float32), np.empty((K, N), np.int8))
    P, T = have
    if P.shape[1] == N:
        return P, T
    # a smaller (last) part: the leading columns of a fresh view are not contiguous, so use a new array of its own
    return np.empty((K, N, 2), np.float32), np.empty((K, N), np.int8)


_SUMS = ("G", "G1", "G2", "detections", "observations", "n")


def release_buffers() -> None:
    """Free this thread's reused target buffers (see :func:`score_chunk`)."""
    _BUFFERS.pool = {}


def score_chunk(positions: np.ndarray, scenario: Scenario, *, n: int, runs: int, start: int, stop: int, block: int,
                seed: int, look_seed: int, objective: Objective) -> dict:
    """Draw and score the targets ``start .. stop-1`` of the stream: partial sums per (block, run), JSON-ready.

    positions : (U, K, 2) the plan; ``start`` and ``stop`` on block edges
    (or ``stop = n``). Returns ``{"block": [...], "run": [...], "G": [...],
    ...}``, one entry per (block, run) pair the ids cover, in that order:
    each the sum over the pair's targets in id order, so it does not depend
    on what else the chunk holds. The target arrays are kept for the next
    call only in a thread where :func:`evaluate_stream` runs its chunks one
    after another itself; elsewhere (a worker process, a Dask worker) they
    are freed on return.
    """
    from concurrent.futures import ThreadPoolExecutor

    # two halves (on block edges): the second is drawn (compiled, without the GIL) while the first is scored
    cut = start + max(1, ((stop - start) // block) // 2) * block
    parts = [(start, stop)] if cut >= stop else [(start, cut), (cut, stop)]
    edges = run_edges(n, runs)
    pos = np.asarray(positions, dtype=float)[None]
    out = {k: [] for k in ("block", "run") + _SUMS}
    with ThreadPoolExecutor(max_workers=1) as pool:
        def draw(j):  # the buffers are this (the calling) thread's; the drawing runs in the pool's
            lo, hi = parts[j]
            return pool.submit(stream_targets, scenario, np.arange(lo, hi, dtype=np.int64), seed,
                               out=_buffers(len(scenario.times), hi - lo, j % 2))

        pending = draw(0)
        for j in range(len(parts)):
            ts = pending.result()
            if j + 1 < len(parts):
                pending = draw(j + 1)
            ids = ts.ids
            run = np.searchsorted(edges, ids, side="right") - 1
            pair = (ids // block) * runs + run
            upair, groups = np.unique(pair, return_inverse=True)
            sc = score_batch(pos, scenario, ts, objective=objective, seed=look_seed, groups=groups.ravel(),
                             n_groups=upair.size)
            del ts
            out["block"] += (upair // runs).tolist()
            out["run"] += (upair % runs).tolist()
            for k, v in zip(_SUMS, (sc.g, sc.g1, sc.g2, sc.detections, sc.observations)):
                out[k] += v[0].tolist()
            out["n"] += sc.n_targets.tolist()
    if not getattr(_BUFFERS, "keep", False):
        release_buffers()
    return out


@dataclass(frozen=True)
class StreamInfo:
    """How a streamed evaluation ran: blocks, chunks, the chunks computed now and read from the store."""

    n_targets: int
    block: int
    blocks: int
    chunk_blocks: int
    chunks: int
    computed: int
    stored: int


def evaluate_stream(
    plan: Plan,
    scenario: Scenario,
    n_targets: int,
    *,
    runs: int = 1,
    seed: int = 0,
    look_seed: int | None = None,
    objective: Objective | None = None,
    memory: float | None = None,
    block: int = BLOCK,
    executor=None,
    store=None,
    recompute: bool = False,
    progress: Callable[[int, int], None] | None = None,
    check: bool = True,
    info: list | None = None,
) -> Evaluation:
    """Score ``plan`` against the targets ``0 .. n_targets-1`` of stream ``seed``, chunk by chunk.

    runs : groups for the standard errors (consecutive id ranges).
    seed : the targets' stream (:mod:`trajopt_sat.sampling`); look_seed :
    the common-random-number seed of the detection draws (default ``seed``).
    memory : bytes one chunk may use (default :data:`DEFAULT_MEMORY`); sets
    the chunk size, never the result. block : targets per block (it fixes
    the order of the sums, see the module docstring). executor : a
    :class:`~trajopt_sat.executor.Executor` (default: this process, one chunk
    at a time); store : a :class:`~trajopt_sat.executor.RunStore` or a
    folder, to keep each chunk's sums as it finishes and resume; recompute :
    recompute the stored chunks that other code computed (else
    :class:`~trajopt_sat.executor.StaleResultsError`).
    progress : ``f(chunks_done, chunks)``. ``info``, a list, receives a
    :class:`StreamInfo`.
    """
    from .executor import LocalExecutor, RunStore, Task, run_tasks
    objective = objective or G1_OBJECTIVE
    for name, v, lo in (("n_targets", n_targets, 1), ("runs", runs, 1), ("block", block, 1), ("seed", seed, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    n_targets, runs, block = int(n_targets), int(runs), int(block)
    if runs > n_targets:
        raise ValueError(f"runs = {runs} is more than the {n_targets} targets: each run needs at least one target")
    if n_targets >= 2 ** 40:
        raise ValueError(f"n_targets must be below 2**40 (ids key the common random numbers), got {n_targets}")
    look_seed = seed if look_seed is None else look_seed
    plan = check_scored_plan(plan, scenario, flyable=check)
    check_look_keys(len(scenario.vehicles), len(scenario.times))
    if len(plan.times) != len(scenario.times) or not np.allclose(plan.times, scenario.times, atol=1e-6):
        raise ValueError(f"plan has {len(plan.times)} samples every {plan.dt:g} s; the scenario looks "
                         f"{len(scenario.times)} times every {scenario.dt:g} s: they must match")
    per_chunk = chunk_blocks(scenario, memory, block=block)
    n_blocks = -(-n_targets // block)
    edges = [min(n_targets, c * block) for c in range(0, n_blocks, per_chunk)] + [n_targets]
    positions = plan.positions
    tasks = [Task(key=f"stream/{seed}-{look_seed}/{n_targets}/{runs}/{block}/{lo:012d}-{hi:012d}", fn=score_chunk,
                  kwargs=dict(positions=positions, scenario=scenario, n=n_targets, runs=runs, start=lo, stop=hi,
                              block=block, seed=int(seed), look_seed=int(look_seed), objective=objective))
             for lo, hi in zip(edges[:-1], edges[1:])]
    inline = executor is None or (isinstance(executor, LocalExecutor) and executor.workers == 1)
    executor = executor or LocalExecutor(workers=1)
    _BUFFERS.keep = inline  # chunks run one after another in this thread: reuse their target arrays
    done = [0]

    def tick(n_done=None, *_):
        done[0] = done[0] + 1 if n_done is None else n_done
        if progress is not None:
            progress(done[0], len(tasks))

    computed = len(tasks)
    if store is not None:
        store = store if isinstance(store, RunStore) else RunStore(store)
        before = sum(1 for t in tasks if store.done(t.key, t.digest()))
        try:
            results = run_tasks(tasks, store, executor, progress=tick,
                                on_code_change="recompute" if recompute else "error")
        finally:
            _BUFFERS.keep = False
            release_buffers()
        computed = len(tasks) - before
    else:
        results = {}
        try:
            for t, res, _ in executor.run(tasks):
                results[t.key] = res
                tick()
        finally:
            _BUFFERS.keep = False
            release_buffers()
    rows = sorted((b, r, t.key, i) for t in tasks for i, (b, r) in
                  enumerate(zip(results[t.key]["block"], results[t.key]["run"])))
    if len({(b, r) for b, r, _, _ in rows}) != len(rows) or {b for b, *_ in rows} != set(range(n_blocks)):
        raise RuntimeError(f"streamed evaluation: the chunks' (block, run) pairs do not cover the {n_blocks} blocks "
                           "once each")
    sums = {k: np.zeros(runs) for k in _SUMS}
    for _, r, key, i in rows:  # in (block, run) order: the same additions whatever the chunks were
        res = results[key]
        for k in _SUMS:
            sums[k][r] += res[k][i]
    ks, cost = kill_steps(positions[None], scenario, scenario.times)
    if info is not None:
        info.append(StreamInfo(n_targets, block, n_blocks, per_chunk, len(tasks), computed, len(tasks) - computed))
    return evaluation_from_runs(sums, None, (ks[0], float(cost[0].sum())), plan, objective)
