"""The same build on a process pool and on a real Dask cluster gives the same numbers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from tomoscope.database.build import DaskExecutor, FuturesExecutor, build_database, make_executor

AST = (1.0, 4.0)
N = 24
CHUNK = 5


@pytest.fixture(scope="module")
def profiles(make_small_profiles):
    return make_small_profiles(N, 2, seed=5)


@pytest.fixture(scope="module")
def in_process(profiles):
    return build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False)


def assert_same_numbers(a, b) -> None:
    for k in ("total_nm", "tomography_nm", "noise_nm", "rel_error_estimate"):
        np.testing.assert_array_equal(getattr(a.errors, k), getattr(b.errors, k), err_msg=k)


def test_process_pool_gives_the_same_numbers(profiles, in_process) -> None:
    ex = FuturesExecutor(2)
    try:
        db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False, executor=ex)
    finally:
        ex.close()
    assert db.info["build"]["executor"] == "process-pool(2)"
    assert_same_numbers(db, in_process)


def test_any_futures_executor_can_be_given(profiles, in_process) -> None:
    with ThreadPoolExecutor(2) as pool:
        db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False,
                            executor=pool)
    assert db.info["build"]["executor"] == "ThreadPoolExecutor"
    assert_same_numbers(db, in_process)


def test_make_executor_choices() -> None:
    assert make_executor().name == "in-process"
    assert make_executor(1).name == "in-process"
    with pytest.raises(ValueError, match="workers"):
        make_executor(0)
    with pytest.raises(ValueError, match="either"):
        make_executor(2, "tcp://127.0.0.1:1")


def _bin(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def _stop(proc: subprocess.Popen) -> None:
    """Stop a process this test started (and its own process group: the nanny's workers)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@pytest.fixture(scope="module")
def dask_scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real Dask scheduler and two single-threaded worker processes on loopback TCP."""
    pytest.importorskip("distributed")
    tmp = tmp_path_factory.mktemp("dask")
    sched_file = tmp / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    sched = subprocess.Popen(
        [_bin("dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
         "--scheduler-file", str(sched_file)],
        stdout=subprocess.DEVNULL, stderr=open(tmp / "scheduler.log", "wb"), env=env,
        start_new_session=True, cwd=tmp)
    procs = [sched]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            if sched.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("dask scheduler did not start: "
                                   + (tmp / "scheduler.log").read_text()[-2000:])
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        worker = subprocess.Popen(
            [_bin("dask"), "worker", address, "--nworkers", "2", "--nthreads", "1",
             "--host", "127.0.0.1", "--no-dashboard", "--memory-limit", "2GiB"],
            stdout=subprocess.DEVNULL, stderr=open(tmp / "worker.log", "wb"), env=env,
            start_new_session=True, cwd=tmp)
        procs.append(worker)
        import distributed

        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for p in reversed(procs):
            _stop(p)


def test_dask_cluster_gives_the_same_numbers(dask_scheduler: str, profiles, in_process) -> None:
    ex = DaskExecutor(dask_scheduler)
    try:
        db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False, executor=ex)
        assert len(ex.client.scheduler_info()["workers"]) == 2
    finally:
        ex.close()
    assert db.info["build"]["executor"] == f"dask({dask_scheduler})"
    assert_same_numbers(db, in_process)


def test_dask_client_can_be_given(dask_scheduler: str, profiles, in_process) -> None:
    import distributed

    with distributed.Client(dask_scheduler, timeout=30) as client:
        db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False,
                            executor=client)
        pids = set(client.run(os.getpid).values())
    assert len(pids) == 2 and os.getpid() not in pids
    assert_same_numbers(db, in_process)


def test_unreachable_scheduler_is_a_clear_error() -> None:
    pytest.importorskip("distributed")
    with pytest.raises(ConnectionError, match="scheduler: cannot connect to tcp://127.0.0.1:9"):
        DaskExecutor("tcp://127.0.0.1:9", timeout_s=2)
