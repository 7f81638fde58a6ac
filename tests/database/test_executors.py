"""The same build on a process pool and on a real Dask cluster gives the same numbers."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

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
    with pytest.raises(ConnectionError, match="scheduler: cannot connect to tcp://127.0.0.1:9"):
        DaskExecutor("tcp://127.0.0.1:9", timeout_s=2)


def test_dask_build_keeps_only_a_window_of_chunks_on_the_cluster(dask_scheduler: str, profiles,
                                                                  in_process) -> None:
    """Chunks are sent as others come back: the scheduler never holds the whole build."""
    ex = DaskExecutor(dask_scheduler, in_flight=2)
    seen: list[int] = []

    def count(dask_scheduler) -> int:  # noqa: ANN001 - runs on the scheduler
        return sum(1 for k in dask_scheduler.tasks if str(k).startswith("tomoscope-chunk"))

    def progress(done: int, total: int) -> None:
        seen.append(ex.client.run_on_scheduler(count))

    try:
        db = build_database(profiles, None, AST, chunk_size=CHUNK, comparisons=False,
                            executor=ex, progress=progress)
    finally:
        ex.close()
    assert_same_numbers(db, in_process)
    n_chunks = -(-N // CHUNK)
    assert len(seen) == n_chunks + 1
    # two in flight, plus at most the one just come back that the scheduler has not yet let go
    assert max(seen) <= 3 < n_chunks
    with pytest.raises(ValueError, match="in_flight"):
        DaskExecutor(client=object(), in_flight=0)
