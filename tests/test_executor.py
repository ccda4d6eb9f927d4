"""The executor: atomic store, skip-done, seeds, local vs Dask, and SIGKILL-then-resume of a study."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from trajopt_sat import executor as executor_mod
from trajopt_sat.executor import (
    LocalExecutor,
    RunStore,
    StaleResultsError,
    Task,
    TaskError,
    code_fingerprint,
    derive_seed,
    make_executor,
    run_tasks,
)

REPO = Path(__file__).resolve().parents[1]


# module-level task functions (picklable by reference) --------------------------------------------


def draw_task(*, seed: int, n: int, log: str | None = None) -> dict:
    """A seeded computation; appends to ``log`` so tests can count executions."""
    if log:
        with open(log, "a") as fh:
            fh.write(f"{seed}\n")
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n)
    return {"mean": float(x.mean()), "head": x[:3].tolist()}


def score_task(*, seed: int, n_targets: int) -> dict:
    """Score a ladder on a short Chapter 3 scenario against seeded targets (real evaluator work)."""
    from solvers.patterns import ladder_plan
    from trajopt_sat import units
    from trajopt_sat.evaluation import evaluate
    from trajopt_sat.scenario import builtin_scenario

    sc = builtin_scenario("ch3", samples_per_hour=120).replace(duration=20 * units.MIN)
    plan = ladder_plan(sc, use_prior=True)
    targets = sc.sample_targets(n_targets, np.random.default_rng(seed))
    e = evaluate(plan, sc, targets, runs=2, seed=seed % 1000)
    return {"G1": e.per_run["G1"].tolist(), "detections": e.per_run["detections"].tolist()}


def failing_task(*, seed: int) -> dict:
    raise RuntimeError(f"boom {seed}")


def _tasks(n: int = 6, study_seed: int = 7, log: str | None = None) -> list[Task]:
    return [Task(f"draw/{i}", draw_task, {"seed": derive_seed(study_seed, f"draw/{i}"), "n": 50, "log": log})
            for i in range(n)]


# seeds and tasks ---------------------------------------------------------------------------------


def test_derive_seed_is_deterministic_and_distinct():
    a = derive_seed(3, "eval/x/c000")
    assert a == derive_seed(3, "eval/x/c000")
    assert a != derive_seed(3, "eval/x/c001")
    assert a != derive_seed(4, "eval/x/c000")
    assert 0 <= a < 2 ** 63
    with pytest.raises(ValueError):
        derive_seed(-1, "k")


def test_task_needs_module_level_function():
    with pytest.raises(ValueError, match="module-level"):
        Task("k", lambda: 1)
    with pytest.raises(ValueError, match="non-empty"):
        Task("", draw_task)
    t = Task("k", draw_task, {"seed": 1, "n": 2})
    assert t.digest() == Task("k", draw_task, {"n": 2, "seed": 1}).digest()
    assert t.digest() != Task("k", draw_task, {"seed": 2, "n": 2}).digest()


# the store ---------------------------------------------------------------------------------------


def test_store_put_is_atomic_and_never_leaves_partial_files(tmp_path, monkeypatch):
    store = RunStore(tmp_path)
    store.put("a/b", {"x": 1.5, "nan": float("nan")}, digest="d1", wall_time=0.25)
    assert store.get("a/b")["x"] == 1.5
    assert store.done("a/b", "d1") and not store.done("a/b", "other")
    assert store.wall_times() == {"a/b": 0.25}
    # a failure between writing and renaming leaves the old record intact and no temporary file
    import trajopt_sat.executor as ex

    def broken_replace(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(ex.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk gone"):
        store.put("a/b", {"x": 99.0}, digest="d2")
    monkeypatch.undo()
    assert store.get("a/b")["x"] == 1.5
    assert [p.name for p in store.runs_dir.iterdir()] == [store.path("a/b").name]
    # a truncated file (as a non-atomic writer would leave) counts as not done, and is skipped by keys()
    store.path("c").write_text('{"format": "trajopt_sat.run/1", "key": "c", "res')
    assert not store.done("c")
    assert store.keys() == ["a/b"]
    with pytest.raises(KeyError):
        store.get("c")
    # values that cannot be stored raise before anything is written
    with pytest.raises(TypeError):
        store.put("d", {"x": object()})
    assert not store.path("d").exists()


def test_store_keys_do_not_collide(tmp_path):
    store = RunStore(tmp_path)
    store.put("a/b", 1)
    store.put("a%2Fb", 2)
    store.put("a_b", 3)
    assert store.get("a/b") == 1 and store.get("a%2Fb") == 2 and store.get("a_b") == 3
    assert store.keys() == sorted(["a/b", "a%2Fb", "a_b"])


# running -----------------------------------------------------------------------------------------


def test_run_tasks_skips_done_and_reruns_changed(tmp_path):
    log = tmp_path / "log.txt"
    store = RunStore(tmp_path / "out")
    tasks = _tasks(5, log=str(log))
    first = run_tasks(tasks, store, LocalExecutor(workers=1))
    assert len(log.read_text().split()) == 5
    again = run_tasks(tasks, store, LocalExecutor(workers=1))
    assert again == first
    assert len(log.read_text().split()) == 5  # nothing recomputed
    changed = list(tasks)
    changed[2] = Task(tasks[2].key, draw_task, {**tasks[2].kwargs, "n": 51})
    third = run_tasks(changed, store, LocalExecutor(workers=1))
    assert len(log.read_text().split()) == 6  # only the changed task
    assert third["draw/2"] != first["draw/2"] and third["draw/0"] == first["draw/0"]


def test_run_tasks_rejects_duplicate_keys(tmp_path):
    t = _tasks(1)[0]
    with pytest.raises(ValueError, match="unique"):
        run_tasks([t, t], RunStore(tmp_path))


def test_failure_names_the_task_and_keeps_finished_results(tmp_path):
    store = RunStore(tmp_path)
    tasks = _tasks(2) + [Task("bad", failing_task, {"seed": 3})]
    with pytest.raises(TaskError, match="'bad'.*boom 3"):
        run_tasks(tasks, store, LocalExecutor(workers=1))
    assert store.done("draw/0") and store.done("draw/1") and not store.done("bad")


def test_results_do_not_depend_on_worker_count(tmp_path):
    tasks = [Task(f"score/{i}", score_task, {"seed": derive_seed(11, f"score/{i}"), "n_targets": 200})
             for i in range(4)]
    inline = run_tasks(tasks, RunStore(tmp_path / "w1"), LocalExecutor(workers=1))
    pooled = run_tasks(tasks, RunStore(tmp_path / "w2"), LocalExecutor(workers=2))
    assert inline == pooled
    assert len({json.dumps(v) for v in inline.values()}) == 4


def test_make_executor():
    assert isinstance(make_executor(None, 3), LocalExecutor)
    assert make_executor(None, 3).workers == 3
    with pytest.raises(ValueError):
        LocalExecutor(0)


def test_dask_local_cluster_matches_local_executor(tmp_path):
    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed (extra 'dask')")
    from trajopt_sat.executor import DaskExecutor

    tasks = [Task(f"score/{i}", score_task, {"seed": derive_seed(5, f"score/{i}"), "n_targets": 200})
             for i in range(3)] + _tasks(3, study_seed=5)
    local = run_tasks(tasks, RunStore(tmp_path / "local"), LocalExecutor(workers=1))
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        with DaskExecutor(cluster) as ex:
            on_dask = run_tasks(tasks, RunStore(tmp_path / "dask"), ex)
            assert ex.describe().startswith("dask")
    assert on_dask == local
    for key in local:  # the stored files hold the same results
        a = json.loads(RunStore(tmp_path / "local").path(key).read_text())
        b = json.loads(RunStore(tmp_path / "dask").path(key).read_text())
        assert a["result"] == b["result"] and a["digest"] == b["digest"]


# SIGKILL and resume ------------------------------------------------------------------------------


def _study_cmd(out: Path, workers: int) -> list[str]:
    return [sys.executable, "-m", "studies.ch3_table34", "--quick", "--no-figures", "--no-nlp", "--out", str(out),
            "--workers", str(workers)]


def _env() -> dict:
    env = dict(os.environ)
    env["MPLBACKEND"] = "Agg"
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _records(runs: Path) -> list[Path]:
    """The stored records in ``runs``: not the ``.tmp-*.json`` file a killed writer may leave half written."""
    return [p for p in runs.glob("*.json") if not p.name.startswith(".tmp-")] if runs.exists() else []


def test_study_killed_and_resumed_gives_identical_results(tmp_path):
    killed, clean = tmp_path / "killed", tmp_path / "clean"
    # the uninterrupted reference runs alongside the run that gets killed
    ref = subprocess.Popen(_study_cmd(clean, 1), cwd=REPO, env=_env(), stdout=subprocess.DEVNULL,
                           stderr=subprocess.PIPE, start_new_session=True)
    victim = subprocess.Popen(_study_cmd(killed, 2), cwd=REPO, env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    runs = killed / "runs"
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            done = _records(runs)
            if len(done) >= 3 or victim.poll() is not None:
                break
            time.sleep(0.05)
    finally:
        if victim.poll() is None:
            os.killpg(victim.pid, signal.SIGKILL)  # the study and its worker processes
        victim.wait()
    assert victim.returncode == -signal.SIGKILL, "the study finished before it could be killed"
    assert not (killed / "results.json").exists()
    n_before = len(_records(runs))
    assert n_before >= 3
    # every record left behind is complete JSON (writes are atomic)
    for p in _records(runs):
        json.loads(p.read_text())
    resumed = subprocess.run(_study_cmd(killed, 2), cwd=REPO, env=_env(), capture_output=True, text=True,
                             timeout=180)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    # the resumed run did not redo the finished tasks
    redone = [line for line in resumed.stderr.splitlines() if line.startswith("[")]
    n_total = len(_records(runs))
    assert len(redone) == n_total - n_before
    _, err = ref.communicate(timeout=180)
    assert ref.returncode == 0, err.decode()[-2000:]
    assert (killed / "results.json").read_bytes() == (clean / "results.json").read_bytes()


# code fingerprints and orphaned workers ----------------------------------------------------------


def test_code_fingerprint_is_stable_and_covers_the_task_package():
    a = code_fingerprint()
    assert a == code_fingerprint() and len(a) == 16
    assert code_fingerprint("studies") != a  # the study's own package is part of it


def test_results_of_other_code_are_refused_then_recomputed(tmp_path, monkeypatch):
    log = tmp_path / "log.txt"
    store = RunStore(tmp_path / "out")
    first = run_tasks(_tasks(4, log=str(log)), store, LocalExecutor(1))
    assert len(log.read_text().split()) == 4
    assert run_tasks(_tasks(4, log=str(log)), store, LocalExecutor(1)) == first  # same code: nothing redone
    assert len(log.read_text().split()) == 4
    monkeypatch.setattr(executor_mod, "code_fingerprint", lambda *p: "0123456789abcdef")
    with pytest.raises(StaleResultsError, match=r"4 of the 4 results in .* were computed by other code"):
        run_tasks(_tasks(4, log=str(log)), store, LocalExecutor(1))
    assert len(log.read_text().split()) == 4  # refused before running anything
    again = run_tasks(_tasks(4, log=str(log)), store, LocalExecutor(1), on_code_change="recompute")
    assert again == first and len(log.read_text().split()) == 8
    assert {store.record(k)["code"] for k in store.keys()} == {"0123456789abcdef"}
    with pytest.raises(ValueError, match="on_code_change"):
        run_tasks(_tasks(1), store, LocalExecutor(1), on_code_change="mix")


_SLEEPER = """
import os, time
def sleep_task(*, seconds, pidfile):
    with open(pidfile, "a") as fh:
        fh.write(f"{os.getpid()}\\n")
    time.sleep(seconds)
    return {}
"""

_PARENT = """
import sys
from trajopt_sat.executor import LocalExecutor, Task
from sleeper import sleep_task
tasks = [Task(f"s{i}", sleep_task, {"seconds": 120, "pidfile": sys.argv[1]}) for i in range(2)]
for _ in LocalExecutor(workers=2).run(tasks):
    pass
"""


def _dead(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return any(line.startswith("State:") and ("Z" in line or "X" in line) for line in status.splitlines())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_exit_when_their_parent_is_killed(tmp_path):
    (tmp_path / "sleeper.py").write_text(_SLEEPER)
    pidfile = tmp_path / "pids.txt"
    env = _env()
    env["PYTHONPATH"] = str(tmp_path) + os.pathsep + env["PYTHONPATH"]
    parent = subprocess.Popen([sys.executable, "-c", _PARENT, str(pidfile)], cwd=REPO, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not pidfile.exists() or len(pidfile.read_text().split()) < 2):
            time.sleep(0.05)
        pids = [int(x) for x in pidfile.read_text().split()]
        assert len(pids) == 2 and not any(_dead(p) for p in pids)
        parent.send_signal(signal.SIGKILL)  # the parent only, not its process group
        parent.wait()
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and not all(_dead(p) for p in pids):
            time.sleep(0.1)
        assert all(_dead(p) for p in pids), "worker processes outlived their parent"
    finally:
        if parent.poll() is None:
            os.killpg(parent.pid, signal.SIGKILL)
        try:
            os.killpg(parent.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
