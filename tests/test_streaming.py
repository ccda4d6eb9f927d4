"""Counter-based sampling and streaming evaluation: the same targets and sums whatever the chunks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trajopt_sat import sampling as S
from trajopt_sat.evaluation import evaluate
from trajopt_sat.scenario import builtin_scenario
from trajopt_sat.streaming import BLOCK, chunk_blocks, evaluate_stream, stream_targets, target_bytes
from trajopt_sat.targets import TargetSet


def _reference(scenario, ids, K, seed, max_retries=8):
    """The sampling law written plainly: one target at a time, the region and terrain tested at every step."""
    w = scenario.world
    u = lambda b, c: S._uniform.py_func(b, np.uint64(c))  # noqa: E731
    mix = S._mix.py_func
    key = S.stream_key(seed)
    shares = scenario.prior.effective_shares(w)
    classes = list(shares)
    cum = np.cumsum([shares[c] for c in classes])
    masks = scenario.prior.class_masks(w)
    L = w.road_lengths
    terr = w.terrain
    dt = scenario.dt
    out = np.zeros((K, len(ids), 2))

    def in_home(x, y, home):
        if not (0 <= x < w.width and 0 <= y < w.height):
            return False
        return terr[min(int(y / w.cell_size), terr.shape[0] - 1), min(int(x / w.cell_size), terr.shape[1] - 1)] == home

    for col, i in enumerate(ids):
        b = mix(np.uint64(key) ^ mix(np.uint64(i) + np.uint64(0x9E3779B97F4A7C15)))
        c = classes[int(np.searchsorted(cum, u(b, 0), side="right").clip(max=len(classes) - 1))]
        speed = scenario.motion.speed(c) * dt
        h = 2 * math.pi * u(b, 4)
        hx, hy = math.cos(h), math.sin(h)
        ctr = 5
        if c == "road":
            r = int(np.searchsorted(np.cumsum(L / L.sum()), u(b, 1), side="right").clip(max=len(L) - 1))
            s = u(b, 2) * L[r]
            d = -1.0 if u(b, 3) < 0.5 else 1.0
            S_ = w.road_arclength(r)
            line = w.roads[r]
            for k in range(K):
                if k:
                    s += d * speed
                    if s > L[r]:
                        s, d = 2 * L[r] - s, -d
                    elif s < 0:
                        s, d = -s, -d
                out[k, col] = np.interp(s, S_, line[:, 0]), np.interp(s, S_, line[:, 1])
        else:
            cells = np.flatnonzero(masks[c].ravel())
            cell = cells[min(int(u(b, 1) * cells.size), cells.size - 1)]
            ci, cj = divmod(int(cell), terr.shape[1])
            x, y = (cj + u(b, 2)) * w.cell_size, (ci + u(b, 3)) * w.cell_size
            home = terr[ci, cj]
            for k in range(K):
                if k and speed > 0:
                    nx, ny = x + speed * hx, y + speed * hy
                    tries = 0
                    ok = in_home(nx, ny, home)
                    while not ok and tries < max_retries:
                        h = 2 * math.pi * u(b, ctr)
                        ctr += 1
                        tries += 1
                        hx, hy = math.cos(h), math.sin(h)
                        nx, ny = x + speed * hx, y + speed * hy
                        ok = in_home(nx, ny, home)
                    if ok:
                        x, y = nx, ny
                out[k, col] = x, y
    return out.astype(np.float32)


@pytest.mark.parametrize("name", ["ch3", "park"])
def test_kernel_matches_the_plain_law(name):
    """The compiled kernel (which skips the terrain test inside a cell) equals the plain per-step rule exactly."""
    sc = builtin_scenario(name)
    ids = np.arange(1000, 1400)
    K = 240
    ts = S.sample_targets_counter(sc.world, ids, sc.times[:K], 3, prior=sc.prior, motion=sc.motion)
    with np.errstate(over="ignore"):  # the plain law's uint64 arithmetic wraps, as the kernel's does
        ref = _reference(sc, ids, K, 3)
    np.testing.assert_array_equal(ts.positions, ref)
    assert ts.ids.tolist() == ids.tolist()


def test_a_target_does_not_depend_on_the_others():
    sc = builtin_scenario("ch3")
    whole = stream_targets(sc, np.arange(0, 3000), 11)
    part = stream_targets(sc, np.arange(2000, 2500), 11)
    shuffled = stream_targets(sc, np.array([2499, 7, 2000]), 11)
    np.testing.assert_array_equal(part.positions, whole.positions[:, 2000:2500])
    np.testing.assert_array_equal(part.terrain, whole.terrain[:, 2000:2500])
    np.testing.assert_array_equal(shuffled.positions, whole.positions[:, [2499, 7, 2000]])
    other = stream_targets(sc, np.arange(2000, 2500), 12)
    assert not np.array_equal(other.positions[0], part.positions[0])


def test_same_law_as_the_sequential_sampler():
    """Class shares, start and end positions: within 5 standard errors of the sequential sampler's draws."""
    sc = builtin_scenario("ch3")
    n = 20000
    a = stream_targets(sc, np.arange(n), 5)
    b = sc.sample_targets(n, np.random.default_rng(5))
    assert a.classes == b.classes
    pa = np.bincount(a.class_index, minlength=len(a.classes)) / n
    pb = np.bincount(b.class_index, minlength=len(b.classes)) / n
    se = np.sqrt(pa * (1 - pa) / n + pb * (1 - pb) / n) + 1e-12
    assert np.all(np.abs(pa - pb) < 5 * se), (pa, pb)
    for k in (0, sc.n_steps - 1):
        ma, mb = a.positions[k].mean(0), b.positions[k].mean(0)
        se = np.sqrt(a.positions[k].var(0) / n + b.positions[k].var(0) / n)
        assert np.all(np.abs(ma - mb) < 5 * se), (k, ma, mb, se)
    # every off-road target stays on its terrain, inside the region
    off = ~a.on_road
    assert np.all(a.terrain[:, off] == a.terrain[0, off])
    assert np.all(sc.world.terrain_at(a.positions[-1, off].astype(float)) == a.terrain[0, off])
    assert np.all((a.positions >= 0) & (a.positions[..., 0] <= sc.world.width)[..., None])


def test_bad_ids_and_seed():
    sc = builtin_scenario("ch3")
    with pytest.raises(ValueError, match="ids must lie"):
        stream_targets(sc, np.array([-1, 2]), 0)
    with pytest.raises(ValueError, match="seed must be"):
        stream_targets(sc, np.array([1, 2]), -3)


@pytest.fixture(scope="module")
def ladder():
    from trajopt_sat.planning import PlanningProblem, get_planner

    sc = builtin_scenario("ch3")
    plan = get_planner("ladder").plan(PlanningProblem.sample(sc, n_targets=10, n_guide=0, n_score=1)).plan
    return sc, plan


def test_stream_identical_for_any_chunking(ladder):
    sc, plan = ladder
    n = 3 * BLOCK + 1234
    one = target_bytes(sc) * BLOCK
    rows = []
    for memory in (one, 2 * one, 10 * one):
        e = evaluate_stream(plan, sc, n, runs=7, seed=4, memory=memory)
        rows.append(e)
    assert chunk_blocks(sc, one) == 1 and chunk_blocks(sc, 10 * one) == 10
    for e in rows[1:]:
        assert e.row() == rows[0].row()
        for k in e.per_run:
            np.testing.assert_array_equal(e.per_run[k], rows[0].per_run[k])
    e = rows[0]
    assert e.runs == 7 and e.per_run["n"].sum() == n
    # the same targets in memory, scored by the in-memory evaluator: equal up to the order of the additions
    ts = stream_targets(sc, np.arange(n), 4)
    m = evaluate(plan, sc, ts, runs=7, seed=4)
    for k in ("G1", "G2", "detections", "observations", "cdp", "obs_per_target"):
        assert getattr(e, k) == pytest.approx(getattr(m, k), rel=1e-12), k
    np.testing.assert_array_equal(e.per_run["detections"], m.per_run["detections"])
    assert e.detections > 0


def test_stream_resumes_from_its_store(ladder, tmp_path):
    sc, plan = ladder
    one = target_bytes(sc) * BLOCK
    info = []
    a = evaluate_stream(plan, sc, 2 * BLOCK + 10, runs=3, seed=1, memory=one, store=tmp_path / "s", info=info)
    assert info[-1].chunks == 3 and info[-1].computed == 3
    # lose one chunk's record: only that chunk is computed again, the result is the same
    runs = sorted((tmp_path / "s" / "runs").glob("*.json"))
    assert len(runs) == 3
    runs[1].unlink()
    b = evaluate_stream(plan, sc, 2 * BLOCK + 10, runs=3, seed=1, memory=one, store=tmp_path / "s", info=info)
    assert info[-1].computed == 1 and info[-1].stored == 2
    assert a.row() == b.row()


def test_stream_bad_input(ladder):
    sc, plan = ladder
    with pytest.raises(ValueError, match="memory = .* less than one block"):
        evaluate_stream(plan, sc, 100, memory=1000)
    with pytest.raises(ValueError, match="runs = 200 is more than the 100 targets"):
        evaluate_stream(plan, sc, 100, runs=200)
    with pytest.raises(ValueError, match="n_targets must be an integer >= 1, got 0"):
        evaluate_stream(plan, sc, 0)
    with pytest.raises(ValueError, match="memory must be a positive number of bytes"):
        evaluate_stream(plan, sc, 100, memory=float("nan"))


def test_targetset_still_refuses_non_finite():
    pos = np.zeros((2, 3, 2), np.float32)
    pos[1, 2, 0] = np.nan
    with pytest.raises(ValueError, match=r"non-finite value .*nan.* at index \(1, 2, 0\)"):
        TargetSet(times=np.array([0.0, 1.0]), positions=pos, terrain=np.zeros((2, 3), np.int8),
                  on_road=np.zeros(3, bool), ids=np.arange(3), speeds=np.zeros(3))


# a real multi-process Dask cluster: a scheduler and two workers, each its own process ------------------------


def _start_cluster(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(repo) + os.pathsep + env.get("PYTHONPATH", "")
    sfile = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(sfile)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _scheduler_address(sfile, procs[0])
    except AssertionError:
        procs[0].kill()
        procs[0].wait()
        raise
    for _ in range(2):
        procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                                       str(sfile), "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                                       "--memory-limit", "2GiB"],
                                      env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    return procs, sfile


def _scheduler_address(sfile, scheduler, timeout=120.0):
    """The address in the scheduler's file once it is complete (the scheduler writes it in place, not atomically:
    the file exists, empty or half written, before it can be read)."""
    import json
    import time as _time

    deadline = _time.monotonic() + timeout
    while True:
        try:
            return json.loads(sfile.read_text())["address"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            if scheduler.poll() is not None or _time.monotonic() > deadline:
                raise AssertionError(f"the Dask scheduler wrote no address to {sfile} (exit code {scheduler.poll()})")
            _time.sleep(0.2)


def test_dask_cluster_equals_local_bit_for_bit(tmp_path, capsys):
    import json

    distributed = pytest.importorskip("distributed", reason="dask.distributed is not installed (extra 'dask')")
    from trajopt_sat.cli import main
    from trajopt_sat.planfile import save_plan
    from trajopt_sat.planning import PlanningProblem, get_planner

    sc = builtin_scenario("ch3")
    plan = get_planner("ladder").plan(PlanningProblem.sample(sc, n_targets=10, n_guide=0, n_score=1)).plan
    f = save_plan(plan, tmp_path / "ladder.json")
    argv = ["evaluate", str(f), "--targets", "6000", "--runs", "3", "--memory", "60"]  # 5 blocks, 5 chunks
    assert main(argv + ["--json", str(tmp_path / "local.json")]) == 0
    procs, sfile = _start_cluster(tmp_path)
    try:
        address = _scheduler_address(sfile, procs[0])
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            assert len(client.scheduler_info()["workers"]) == 2
        assert main(argv + ["--scheduler", address, "--json", str(tmp_path / "dask.json")]) == 0
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    out = capsys.readouterr().out
    assert "5 chunks" in out
    local = json.loads((tmp_path / "local.json").read_text())
    dask = json.loads((tmp_path / "dask.json").read_text())
    assert dask == local  # every figure, to the last bit (JSON keeps a float's every bit)
    assert local["detections"] > 0


def test_fleets_up_to_the_look_keys_limit():
    """16 UAVs and an 8-hour mission are scored; a 17th UAV would share look keys and is refused."""
    from studies.scaling.run import fleet_scenario
    from trajopt_sat.evaluation import score_batch

    sc = fleet_scenario(16, 8.0, samples_per_hour=120.0)
    assert len(sc.vehicles) == 16 and sc.n_steps == 961
    starts = np.array([v.start for v in sc.vehicles])
    assert len({tuple(p) for p in starts}) == 16 and np.all((starts[:, 0] > 0) & (starts[:, 0] < sc.world.width))
    ts = stream_targets(sc, np.arange(500), 0)
    # every UAV flies straight north from its start: looks by all of them, each keyed apart
    pos = np.repeat(starts[:, None, :], sc.n_steps, axis=1).astype(float)
    pos[..., 1] = np.minimum(starts[:, None, 1] + sc.vehicles[0].speed * sc.times[None, :], sc.world.height - 1)
    s = score_batch(pos[None], sc, ts, seed=0)
    assert s.detections.sum() > 0
    big = fleet_scenario(17, 1.0)
    pos17 = np.zeros((1, 17, big.n_steps, 2)) + 1000.0
    with pytest.raises(ValueError, match="a team of 17 UAVs: the evaluator's common random numbers tell at most 16"):
        score_batch(pos17, big, stream_targets(big, np.arange(10), 0), seed=0)


def test_compiled_information_recursion_is_the_numpy_one_to_the_bit():
    """score_batch without phi runs the compiled recursion: G, G1 and G2 equal the NumPy recursion's exactly."""
    from solvers.patterns import ladder_plan
    from trajopt_sat.evaluation import G2_OBJECTIVE, score_batch

    sc = builtin_scenario("ch3")
    plan = ladder_plan(sc, use_prior=True)
    ts = stream_targets(sc, np.arange(6000), 2)
    groups = np.arange(6000) % 5
    for obj in (None, G2_OBJECTIVE):
        kw = {} if obj is None else {"objective": obj}
        a = score_batch(plan.positions[None], sc, ts, seed=3, groups=groups, n_groups=5, want_phi=True, **kw)
        b = score_batch(plan.positions[None], sc, ts, seed=3, groups=groups, n_groups=5, want_phi=False, **kw)
        for k in ("g", "g1", "g2", "detections", "observations"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
        assert a.g1.sum() > 0


def test_trail_routes_of_a_large_fleet_stay_inside():
    """A route near the region's edge, flown with a 1.5 km step and turn radius: the look-ahead turns too late
    for some of 8 UAVs, and the guarded re-flight keeps every arc inside (it crashed the trail planner)."""
    from studies.scaling.run import fleet_scenario
    from trajopt_sat.evaluation import G1_OBJECTIVE
    from trajopt_sat.paths import check_plan
    from trajopt_sat.planning import PlanningProblem, get_planner
    from trajopt_sat.steering import follow_route

    sc = fleet_scenario(8, 2.0, samples_per_hour=120.0)
    r = get_planner("trail").plan(PlanningProblem.sample(sc, n_targets=100, objective=G1_OBJECTIVE, seed=0), rng=0)
    assert check_plan(r.plan, sc.vehicles, sc.bounds).ok
    # the unguarded flight of some route leaves the region; the default flight of the same route does not
    from solvers.trail import trail_graph, trail_routes
    from trajopt_sat.paths import check_path

    routes = trail_routes(sc, trail_graph(sc), sweep_fraction=0.5, jump_power=2.0)  # uav4 crossed the edge
    unguarded = [check_path(follow_route(v, rt, sc.n_steps, sc.dt, sc.bounds, guard=False), v, sc.bounds).ok
                 for v, rt in zip(sc.vehicles, routes)]
    assert not all(unguarded)
    for v, rt in zip(sc.vehicles, routes):
        assert check_path(follow_route(v, rt, sc.n_steps, sc.dt, sc.bounds), v, sc.bounds).ok
    # a route flown flyably without the guard is unchanged by it
    sc2 = builtin_scenario("park")
    v = sc2.vehicles[0]
    rt = trail_routes(sc2, trail_graph(sc2))[0]
    a = follow_route(v, rt, sc2.n_steps, sc2.dt, sc2.bounds)
    b = follow_route(v, rt, sc2.n_steps, sc2.dt, sc2.bounds, guard=False)
    np.testing.assert_array_equal(a.positions, b.positions)


def test_cli_stream_errors_are_named(ladder, tmp_path, capsys):
    """A 17-UAV plan, a scheduler that does not answer, --workers with --scheduler: one line, exit 2."""
    from trajopt_sat.cli import main
    from trajopt_sat.planfile import save_plan

    sc, plan = ladder
    f = save_plan(plan, tmp_path / "ladder.json")
    assert main(["evaluate", str(f), "--targets", "10", "--runs", "1", "--workers", "2", "--scheduler",
                 "tcp://127.0.0.1:9"]) == 2
    assert "--workers applies to the local executor" in capsys.readouterr().err
    # a store written by other code: named, and --recompute recomputes it
    store = tmp_path / "store"
    assert main(["evaluate", str(f), "--targets", "100", "--runs", "1", "--store", str(store)]) == 0
    rec = next((store / "runs").glob("*.json"))
    import json

    d = json.loads(rec.read_text())
    d["code"] = "0000000000000000"
    rec.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(["evaluate", str(f), "--targets", "100", "--runs", "1", "--store", str(store)]) == 2
    assert "computed by other code" in capsys.readouterr().err
    assert main(["evaluate", str(f), "--targets", "100", "--runs", "1", "--store", str(store), "--recompute"]) == 0


def test_local_worker_processes_after_sampling_here(ladder):
    """Worker processes start from a fork server: the compiled parallel kernels already ran in this process."""
    from trajopt_sat.executor import LocalExecutor

    sc, plan = ladder
    stream_targets(sc, np.arange(100), 0)  # the OpenMP runtime is up in this process
    one = target_bytes(sc) * BLOCK
    a = evaluate_stream(plan, sc, 2 * BLOCK, runs=2, seed=2, memory=one, executor=LocalExecutor(workers=2))
    b = evaluate_stream(plan, sc, 2 * BLOCK, runs=2, seed=2, memory=one)
    assert a.row() == b.row()


def test_scenario_digest_sees_the_map():
    """A task's digest hashes a scenario by content: one terrain cell changed in the middle changes it."""
    from trajopt_sat.executor import Task
    from trajopt_sat.world import World

    sc = builtin_scenario("ch3")
    w = sc.world
    t = np.array(w.terrain)
    t[81, 81] = (t[81, 81] + 1) % 3
    w2 = World(terrain=t, altitude=w.altitude, roads=w.roads, cell_size=w.cell_size, name=w.name)
    sc2 = sc.replace(world=w2)
    d1 = Task("k", stream_targets, {"scenario": sc}).digest()
    assert d1 == Task("k", stream_targets, {"scenario": sc.replace()}).digest()
    assert d1 != Task("k", stream_targets, {"scenario": sc2}).digest()
