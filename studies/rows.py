"""Running a study's rows one at a time into a resumable folder (the small row-per-task studies share it)."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path


def run_rows(tasks: Sequence, out: Path, *, line: Callable[[dict], str], table: Callable[[list[dict]], str],
             recompute: bool = False) -> int:
    """Run (or resume) ``tasks`` (:class:`trajopt_sat.executor.Task`) one at a time into ``out``.

    Each finished row is kept in ``out/runs`` (:class:`trajopt_sat.executor.RunStore`) and reported as
    ``[done/total] KEY: line(row)``; then ``out/results.json`` (``{"rows": [...]}``, by key) and
    ``out/table.txt`` (``table(rows)``) are written and the table printed. Returns 0, or 2 (one line on
    stderr) when the folder holds rows that other code computed and ``recompute`` is False.
    """
    from trajopt_sat.executor import LocalExecutor, RunStore, StaleResultsError, run_tasks

    store = RunStore(out)

    def progress(done: int, total: int, key: str, wall: float) -> None:
        print(f"[{done}/{total}] {key}: {line(store.get(key))}", flush=True)

    try:
        results = run_tasks(tasks, store, LocalExecutor(1), progress=progress,
                            on_code_change="recompute" if recompute else "error")
    except StaleResultsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows = [results[k] for k in sorted(results)]
    (out / "results.json").write_text(json.dumps({"rows": rows}, indent=1))
    t = table(rows)
    (out / "table.txt").write_text(t + "\n")
    print(t)
    return 0


def run_cells(tasks: Sequence, out: Path, *, workers: int | None, recompute: bool = False) -> dict | None:
    """Run (or resume) ``tasks`` over ``workers`` local processes into ``out``, each reported on stderr as it ends.

    Returns the results by key, or None (one line on stderr) when the folder holds results that other
    code computed and ``recompute`` is False.
    """
    from trajopt_sat.executor import LocalExecutor, RunStore, StaleResultsError, run_tasks

    def progress(done: int, total: int, key: str, wall: float) -> None:
        print(f"[{done}/{total}] {key} {wall:.1f} s", file=sys.stderr, flush=True)

    try:
        with LocalExecutor(workers) as ex:
            return run_tasks(tasks, RunStore(out), ex, progress=progress,
                             on_code_change="recompute" if recompute else "error")
    except StaleResultsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None
