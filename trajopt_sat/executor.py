"""Running a study's independent tasks locally or on a Dask cluster, resumably.

A study's Monte Carlo work is a list of :class:`Task` values -- a string key,
a module-level function and a dict of picklable keyword arguments. ::

    store = RunStore("out/my_study")
    results = run_tasks(tasks, store, LocalExecutor(workers=2))

:func:`run_tasks` runs only the tasks whose result is not yet in the store,
writes each result to the store *as it completes*, and returns every task's
result read back from the store. Because results always come from the store
(JSON), a study killed part way (even by SIGKILL) and run again with the same
folder ends with exactly the results of one uninterrupted run, provided each
task is a deterministic function of its keyword arguments.

Seeds: derive each task's seed from the study seed and a name with
:func:`derive_seed` (a :class:`numpy.random.SeedSequence` of the study seed
and a hash of the name) and pass it in the task's kwargs. Results then do not
depend on the executor, the number of workers or the order of completion.

Executors
---------
* :class:`LocalExecutor` -- ``workers`` processes through
  :class:`concurrent.futures.ProcessPoolExecutor` (default: one per CPU);
  ``workers=1`` runs the tasks inline in the calling process (tests,
  debugging, profiling).
* :class:`DaskExecutor` -- a ``dask.distributed`` scheduler given by address
  (``tcp://HOST:PORT``), a cluster object (e.g. ``LocalCluster``) or an
  existing ``Client``. ``dask`` and ``distributed`` are the optional extra
  ``dask`` (``pip install "trajopt_sat[dask]"``) and are imported only here.

The store
---------
:class:`RunStore` keeps one JSON file per finished task under ``DIR/runs/``:
``{"key", "digest", "result", "wall_time"}``. A file is written to a
temporary name in the same folder, flushed and fsynced, then renamed over
the final name with :func:`os.replace` (atomic on POSIX), so a reader sees
either no file or a complete one. ``digest`` is a hash of the task's function
name and kwargs: a stored result counts as done only for the same task, so a
folder reused with other settings recomputes what changed. ``code`` is the
fingerprint of the code that computed it (:func:`code_fingerprint`: a hash
of every source file of ``trajopt_sat``, ``solvers`` and the task function's
own package): :func:`run_tasks` refuses to resume a folder whose results were
computed by other code (:class:`StaleResultsError`, naming how many and the
folder) unless told to recompute them, so a study never mixes rows of two
versions. Wall times are kept in the record, never in the result.

Worker processes watch their parent: when it dies (killed, or its terminal
closed) they exit instead of computing on with nobody to store the result.
"""

from __future__ import annotations

import abc
import dataclasses
import hashlib
import json
import os
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from .files import atomic_write_text

RECORD_FORMAT = "trajopt_sat.run/1"
#: packages whose source is always part of the code fingerprint
FINGERPRINT_PACKAGES = ("trajopt_sat", "solvers")
_FINGERPRINTS: dict[tuple[str, ...], str] = {}


def code_fingerprint(*packages: str) -> str:
    """SHA-256 (hex, 16 characters) of the source files of ``FINGERPRINT_PACKAGES`` and ``packages``.

    Every ``*.py`` file under each package's folder, by relative path and
    content, in sorted order; computed once per process.
    """
    import importlib.util

    names = tuple(sorted(set(FINGERPRINT_PACKAGES) | {p for p in packages if p}))
    if names in _FINGERPRINTS:
        return _FINGERPRINTS[names]
    h = hashlib.sha256()
    for name in names:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            h.update(f"{name}:missing".encode())
            continue
        for root in sorted(spec.submodule_search_locations):
            base = Path(root)
            for f in sorted(base.rglob("*.py")):
                h.update(f"{name}/{f.relative_to(base).as_posix()}\0".encode())
                h.update(f.read_bytes())
    _FINGERPRINTS[names] = h.hexdigest()[:16]
    return _FINGERPRINTS[names]


class StaleResultsError(RuntimeError):
    """A results folder holds results computed by other code than the running one."""

# ---------------------------------------------------------------------------
# tasks and seeds


@dataclass(frozen=True)
class Task:
    """One unit of work: ``fn(**kwargs)`` identified by ``key``.

    key : non-empty string, unique within a run (e.g. ``"eval/ladder/03"``).
    fn : a module-level callable (picklable by reference, so it can run in
        another process or on a Dask worker), deterministic in its kwargs;
        it must return a JSON value (dict, list, str, number, bool, None)
        when its result is stored (:func:`run_tasks`), and any picklable
        value when an executor's ``run`` is used directly.
    kwargs : picklable keyword arguments.
    """

    key: str
    fn: Callable[..., Any]
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not self.key:
            raise ValueError(f"task key must be a non-empty string, got {self.key!r}")
        if not callable(self.fn):
            raise TypeError(f"task {self.key!r}: fn must be callable, got {self.fn!r}")
        qual = getattr(self.fn, "__qualname__", "")
        if "<locals>" in qual or "<lambda>" in qual or not getattr(self.fn, "__module__", None):
            raise ValueError(f"task {self.key!r}: fn must be a module-level function (picklable by name), "
                             f"got {qual or self.fn!r}")
        if not isinstance(self.kwargs, Mapping):
            raise TypeError(f"task {self.key!r}: kwargs must be a mapping, got {type(self.kwargs).__name__}")
        object.__setattr__(self, "kwargs", dict(self.kwargs))

    @property
    def function_name(self) -> str:
        return f"{self.fn.__module__}:{self.fn.__qualname__}"

    def digest(self) -> str:
        """Hash of the function name and kwargs (what makes a stored result this task's)."""
        text = json.dumps({"fn": self.function_name, "kwargs": self.kwargs}, sort_keys=True,
                          default=_digest_default, allow_nan=True)
        return hashlib.sha256(text.encode()).hexdigest()


def _digest_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return {"__ndarray__": obj.dtype.str, "shape": list(obj.shape),
                "sha256": hashlib.sha256(np.ascontiguousarray(obj).tobytes()).hexdigest()}
    if isinstance(obj, (np.integer, np.floating, np.bool_)):
        return obj.item()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj, key=repr)
    if isinstance(obj, tuple):
        return list(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        # by content, field by field (arrays by their bytes): a repr shortens large arrays with "..."
        out = {"__dataclass__": f"{type(obj).__module__}.{type(obj).__qualname__}"}
        for f in dataclasses.fields(obj):
            if f.compare:
                out[f.name] = getattr(obj, f.name)
        return out
    if callable(obj) and hasattr(obj, "__qualname__"):
        return {"__callable__": f"{getattr(obj, '__module__', '')}:{obj.__qualname__}"}
    return repr(obj)


def derive_seed(seed: int, name: str) -> int:
    """A 63-bit seed from the study ``seed`` and a ``name`` (e.g. a task key).

    ``SeedSequence(seed, spawn_key=<the name's SHA-256 as 32-bit words>)``:
    the same (seed, name) always gives the same value, different names give
    independent streams.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    h = hashlib.sha256(name.encode()).digest()
    words = tuple(int.from_bytes(h[i:i + 4], "little") for i in range(0, 16, 4))
    ss = np.random.SeedSequence(int(seed), spawn_key=words)
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def task_rng(seed: int, name: str) -> np.random.Generator:
    """``numpy.random.default_rng(derive_seed(seed, name))``."""
    return np.random.default_rng(derive_seed(seed, name))


def _execute(fn: Callable[..., Any], kwargs: dict) -> tuple[Any, float]:
    """Run one task; return its result and wall time (s). Runs in the worker."""
    t0 = time.perf_counter()
    result = fn(**kwargs)
    return result, time.perf_counter() - t0


class TaskError(RuntimeError):
    """A task raised: the message names its key; results finished before it are kept in the store."""

    def __init__(self, key: str, error: BaseException) -> None:
        super().__init__(f"task {key!r} failed: {type(error).__name__}: {error}")
        self.key = key
        self.error = error


# ---------------------------------------------------------------------------
# the store


class RunStore:
    """Finished task results under ``out_dir/runs/``, one JSON file per task (written atomically)."""

    def __init__(self, out_dir: str | os.PathLike) -> None:
        self.root = Path(out_dir)
        self.runs_dir = self.root / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)

    def path(self, key: str) -> Path:
        """The file of ``key`` (the key percent-encoded, so distinct keys never share a file)."""
        return self.runs_dir / (quote(key, safe="-_.") + ".json")

    def record(self, key: str) -> dict | None:
        """The stored record of ``key`` or None (missing or unreadable files count as not done)."""
        p = self.path(key)
        try:
            data = json.loads(p.read_text())
        except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
            return None
        if not isinstance(data, dict) or data.get("key") != key or "result" not in data:
            return None
        return data

    def done(self, key: str, digest: str | None = None) -> bool:
        """Whether ``key`` has a result (for the task with ``digest`` when given)."""
        rec = self.record(key)
        return rec is not None and (digest is None or rec.get("digest") == digest)

    def get(self, key: str) -> Any:
        rec = self.record(key)
        if rec is None:
            raise KeyError(f"no stored result for task {key!r} in {self.runs_dir}")
        return rec["result"]

    def put(self, key: str, result: Any, *, digest: str = "", wall_time: float | None = None,
            code: str | None = None) -> Path:
        """Write ``result`` for ``key`` atomically (temporary file, fsync, os.replace)."""
        rec = {"format": RECORD_FORMAT, "key": key, "digest": digest, "code": code, "result": result,
               "wall_time": None if wall_time is None else float(wall_time)}
        text = json.dumps(rec, allow_nan=True)
        json.loads(text)  # refuse values that would not read back
        final = atomic_write_text(self.path(key), text, prefix=".tmp-", suffix=".json")
        _fsync_dir(self.runs_dir)
        return final

    def keys(self) -> list[str]:
        """Keys of all complete records, sorted."""
        out = []
        for p in self.runs_dir.glob("*.json"):
            if p.name.startswith(".tmp-"):
                continue
            try:
                data = json.loads(p.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError, FileNotFoundError):
                continue
            if isinstance(data, dict) and isinstance(data.get("key"), str):
                out.append(data["key"])
        return sorted(out)

    def wall_times(self, keys: Iterable[str] | None = None) -> dict[str, float | None]:
        """Wall time (s) of each stored task (of ``keys`` when given)."""
        out = {}
        for k in (self.keys() if keys is None else keys):
            rec = self.record(k)
            if rec is not None:
                out[k] = rec.get("wall_time")
        return out


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


# ---------------------------------------------------------------------------
# executors


class Executor(abc.ABC):
    """Runs tasks and yields ``(task, result, wall_time)`` as each one completes."""

    name: str = "executor"

    @abc.abstractmethod
    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[Task, Any, float]]:
        """Yield every task's result as it completes (any order); raise :class:`TaskError` on failure."""

    def close(self) -> None:
        """Release workers or connections (a no-op by default)."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def describe(self) -> str:
        return self.name


class LocalExecutor(Executor):
    """Tasks in ``workers`` local processes (default: one per CPU); ``workers=1`` runs them inline."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                    or workers < 1):
            raise ValueError(f"workers must be a positive integer or None, got {workers!r}")
        self.workers = int(workers) if workers is not None else max(1, os.cpu_count() or 1)

    def describe(self) -> str:
        return f"local ({self.workers} worker{'s' if self.workers != 1 else ''}{', inline' if self.workers == 1 else ''})"

    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[Task, Any, float]]:
        tasks = list(tasks)
        if not tasks:
            return
        if self.workers == 1 or len(tasks) == 1:
            for t in tasks:
                try:
                    result, wall = _execute(t.fn, t.kwargs)
                except Exception as exc:  # noqa: BLE001 - re-raised with the task's key
                    raise TaskError(t.key, exc) from exc
                yield t, result, wall
            return
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        # forkserver, not fork: a parent that has run a compiled parallel kernel (numba on OpenMP) cannot be
        # forked safely; the server is a fresh interpreter that forks the workers
        import multiprocessing

        ctx = multiprocessing.get_context("forkserver" if "forkserver" in multiprocessing.get_all_start_methods()
                                          else "spawn")
        pool = ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)), mp_context=ctx, initializer=watch_parent,
                                   initargs=(os.getpid(),))
        try:
            futures = {pool.submit(_execute, t.fn, t.kwargs): t for t in tasks}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in sorted(finished, key=lambda f: futures[f].key):
                    t = futures[f]
                    exc = f.exception()
                    if exc is not None:
                        for p in pending:
                            p.cancel()
                        raise TaskError(t.key, exc) from exc
                    result, wall = f.result()
                    yield t, result, wall
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """Tasks on a ``dask.distributed`` cluster.

    address : a scheduler address (``"tcp://HOST:PORT"``), a cluster object
        (e.g. ``distributed.LocalCluster``) or a ``distributed.Client``
        (used as is and not closed by :meth:`close`).
    """

    name = "dask"

    def __init__(self, address: Any) -> None:
        try:
            import distributed  # noqa: PLC0415 - optional dependency
        except ModuleNotFoundError as exc:
            raise ModuleNotFoundError(
                "DaskExecutor needs dask.distributed, which is not installed: "
                "pip install \"trajopt_sat[dask]\" (or \"dask[distributed]\")") from exc
        self._distributed = distributed
        if isinstance(address, distributed.Client):
            self.client, self._own = address, False
        else:
            self.client, self._own = distributed.Client(address), True
        self.address = getattr(self.client, "scheduler", None) and self.client.scheduler.address

    def describe(self) -> str:
        return f"dask ({self.address})"

    def run(self, tasks: Sequence[Task]) -> Iterator[tuple[Task, Any, float]]:
        tasks = list(tasks)
        if not tasks:
            return
        futures = {}
        for t in tasks:
            f = self.client.submit(_execute, t.fn, t.kwargs, pure=False, key=f"{_dask_key(t.key)}-{os.urandom(4).hex()}")
            futures[f] = t
        try:
            for f in self._distributed.as_completed(list(futures)):
                t = futures[f]
                try:
                    result, wall = f.result()
                except Exception as exc:  # noqa: BLE001 - re-raised with the task's key
                    raise TaskError(t.key, exc) from exc
                yield t, result, wall
        finally:
            for f in futures:
                if not f.done():
                    f.cancel()

    def close(self) -> None:
        if self._own:
            self.client.close()


def _dask_key(key: str) -> str:
    return "task-" + quote(key, safe="-_.")


def make_executor(scheduler: str | None = None, workers: int | None = None) -> Executor:
    """:class:`DaskExecutor` when a scheduler address is given, else :class:`LocalExecutor`."""
    if scheduler:
        if workers is not None:
            raise ValueError("--workers applies to the local executor; with --scheduler the cluster sets its workers")
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)


# ---------------------------------------------------------------------------
# running


def watch_parent(parent_pid: int, interval: float = 1.0) -> None:
    """In a worker process: exit when the process ``parent_pid`` (the one that started the pool) is gone.

    The workers are forked by a fork server (:class:`LocalExecutor`), whose
    own life ends with the pool's owner: on Linux the kernel is asked to kill
    the worker with the process that forked it (``PR_SET_PDEATHSIG``);
    everywhere a daemon thread checks every ``interval`` s that
    ``parent_pid`` still runs.
    """
    import signal
    import sys
    import threading

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover - no libc: the thread below still works
            pass

    def alive() -> bool:
        try:
            os.kill(parent_pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:  # pragma: no cover - a process of another user took the pid
            return False
        return True

    if not alive():  # the owner died before the worker started
        os._exit(3)

    def _watch() -> None:
        while True:
            time.sleep(interval)
            if not alive():
                os._exit(3)

    threading.Thread(target=_watch, name="watch-parent", daemon=True).start()


def run_tasks(
    tasks: Sequence[Task],
    store: RunStore,
    executor: Executor | None = None,
    *,
    progress: Callable[[int, int, str, float], None] | None = None,
    on_code_change: str = "error",
) -> dict[str, Any]:
    """Run the tasks not yet in ``store`` and return every task's result (read from the store).

    Each result is written to the store as soon as its task completes.
    ``executor`` defaults to ``LocalExecutor()``. ``progress(done, total,
    key, wall_time)`` is called after each task completes here.
    ``on_code_change``: what to do with stored results of these tasks that
    other code computed (their ``code`` fingerprint differs from
    :func:`code_fingerprint` of the running code): ``"error"`` (the
    default) raises :class:`StaleResultsError` before running anything,
    ``"recompute"`` computes them again and replaces them.
    Raises :class:`TaskError` when a task fails (results already finished
    stay in the store, so a rerun resumes after fixing the cause).
    """
    if on_code_change not in ("error", "recompute"):
        raise ValueError(f"on_code_change must be 'error' or 'recompute', got {on_code_change!r}")
    tasks = list(tasks)
    keys = [t.key for t in tasks]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})
        raise ValueError(f"task keys must be unique; repeated: {dup}")
    digests = {t.key: t.digest() for t in tasks}
    codes = {t.key: code_fingerprint(t.fn.__module__.split(".")[0]) for t in tasks}
    records = {k: store.record(k) for k in keys}  # each stored record read once
    done = {k for k, r in records.items() if r is not None and r.get("digest") == digests[k]}
    stale = [k for k in keys if k in done and records[k].get("code") != codes[k]]
    if stale and on_code_change == "error":
        raise StaleResultsError(
            f"{len(stale)} of the {len(tasks)} results in {store.root} were computed by other code than the "
            f"running one (code fingerprint {codes[stale[0]]}, stored {records[stale[0]].get('code')!r}; "
            f"e.g. {stale[0]!r}): use a new folder, or recompute them (--recompute)")
    todo = [t for t in tasks if t.key not in done or t.key in stale]
    if todo:
        own = executor is None
        ex = LocalExecutor() if own else executor
        try:
            n_done = len(tasks) - len(todo)
            for task, result, wall in ex.run(todo):
                store.put(task.key, result, digest=digests[task.key], wall_time=wall, code=codes[task.key])
                n_done += 1
                if progress is not None:
                    progress(n_done, len(tasks), task.key, wall)
        finally:
            if own:
                ex.close()
    return {k: store.get(k) for k in keys}


def json_clean(value: Any) -> Any:
    """``value`` with numpy scalars/arrays and tuples turned into JSON types (NaN kept as float)."""
    if isinstance(value, dict):
        return {str(k): json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_clean(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value)
    return value


__all__ = [
    "Task", "TaskError", "RunStore", "Executor", "LocalExecutor", "DaskExecutor", "make_executor",
    "run_tasks", "derive_seed", "task_rng", "json_clean", "RECORD_FORMAT", "code_fingerprint", "StaleResultsError",
    "watch_parent",
]
