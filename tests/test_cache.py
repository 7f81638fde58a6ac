"""tomoscope.cache: sizes, the memory bound, least-recently-used order, one computation per key,
and many threads evicting at once (the engine's plan cache among them)."""

from __future__ import annotations

import dataclasses
import sys
import threading
import time

import numpy as np
import pytest
from pydantic import BaseModel

from tomoscope.cache import MemoryCache, nbytes


def test_sizes_follow_what_a_value_holds():
    a = np.zeros(1000)
    assert a.nbytes <= nbytes(a) < a.nbytes + 200
    assert nbytes(b"x" * 10_000) >= 10_000
    assert 2 * a.nbytes <= nbytes((a, np.ones(1000))) < 2 * a.nbytes + 500
    # an object reached twice counts once
    assert nbytes([a, a, a]) < 1.2 * a.nbytes

    @dataclasses.dataclass
    class Plan:
        idx: np.ndarray
        w: np.ndarray

    assert nbytes(Plan(np.zeros(500, np.int64), np.zeros((500, 6)))) >= 7 * 500 * 8

    class Answer(BaseModel):
        values: list[float]
        name: str

    m = Answer(values=[float(i) for i in range(10_000)], name="x")
    exact = sys.getsizeof(m.values) + sum(sys.getsizeof(v) for v in m.values)
    # a long list is estimated from a sample of its elements
    assert 0.8 * exact < nbytes(m) < 1.3 * exact + 2000


def test_least_recently_used_out_first_within_the_bound():
    c = MemoryCache(10_000, sizeof=lambda v: 1 if v is None else len(v))
    for k in "abcd":
        c.put(k, b"x" * 3000)
    assert "a" not in c and len(c) == 3 and c.current_bytes == 9000
    assert c.get("b") is not None  # b is now the most recently used
    c.put("e", b"x" * 3000)
    assert "c" not in c and "b" in c and "d" in c
    c.put("huge", b"x" * 20_000)  # larger than the whole bound: returned, not kept
    assert "huge" not in c and c.current_bytes <= 10_000
    assert c.get_or_compute("huge", lambda: b"y") == b"y"
    c.put("none", None)
    assert "none" in c and c.get("none", "missing") is None


def test_views_share_one_bound_and_clear_their_own_keys():
    c = MemoryCache(10_000, sizeof=lambda v: len(v))
    a, b = c.view("db1"), c.view("db2")
    a.put("table", b"x" * 4000)
    b.put("table", b"y" * 4000)
    assert a.get("table") == b"x" * 4000 and b.get("table") == b"y" * 4000
    b.put("more", b"z" * 4000)  # 12 000 > 10 000: db1's table, least recently used, goes
    assert "table" not in a and set(b.keys()) == {"table", "more"}
    b.clear()
    assert len(c) == 0


def test_a_missing_value_is_computed_once_for_concurrent_callers():
    c = MemoryCache(1 << 20)
    calls = []
    start = threading.Barrier(16)

    def make() -> np.ndarray:
        calls.append(1)
        time.sleep(0.2)
        return np.arange(10.0)

    results = []

    def worker() -> None:
        start.wait()
        results.append(c.get_or_compute("k", make))

    threads = [threading.Thread(target=worker) for _ in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and len(results) == 16
    assert all(r is results[0] for r in results)


def test_a_failed_computation_is_not_kept_and_is_tried_again():
    c = MemoryCache(1 << 20)

    def fail() -> int:
        raise ValueError("no")

    with pytest.raises(ValueError):
        c.get_or_compute("k", fail)
    assert "k" not in c
    assert c.get_or_compute("k", lambda: 3) == 3


def test_many_threads_evicting_at_once():
    """32 threads store, read and compute values of random sizes in a cache that holds a few
    of them: nothing raises, and the bound holds at every moment a watcher looks."""
    bound = 2_000_000
    c = MemoryCache(bound)
    errors: list[BaseException] = []
    over: list[int] = []
    stop = threading.Event()
    start = threading.Barrier(33)

    def worker(seed: int) -> None:
        rng = np.random.default_rng(seed)
        try:
            start.wait()
            for i in range(300):
                key = int(rng.integers(0, 64))
                n = int(rng.integers(1_000, 60_000))
                if i % 3 == 0:
                    c.put(key, np.zeros(n))
                elif i % 3 == 1:
                    c.get_or_compute(("made", key), lambda n=n: np.ones(n))
                else:
                    c.get(key)
                    c.pop(int(rng.integers(0, 64)))
        except BaseException as exc:  # noqa: BLE001 - every failure is reported below
            errors.append(exc)

    def watcher() -> None:
        start.wait()
        while not stop.is_set():
            used = c.current_bytes
            if used > bound:
                over.append(used)

    threads = [threading.Thread(target=worker, args=(s,)) for s in range(32)]
    w = threading.Thread(target=watcher)
    w.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    w.join()
    assert errors == []
    assert over == []
    assert 0 < c.current_bytes <= bound
    assert sum(nbytes(c.get(k)) for k in c.keys()) <= bound


def test_engine_threads_evicting_plans_at_once(monkeypatch):
    """The engine's plan cache, made small so that every call evicts: concurrent evaluations
    at different asterisms raise nothing (the dict it replaced raised KeyError here) and give
    the answers of one thread alone."""
    from tomoscope.fourier import SystemConfig, levels, tomographic_error

    monkeypatch.setattr(levels, "PLANS", MemoryCache(600_000))
    h = np.array([0.0, 5000.0, 12000.0])
    j = np.array([2e-13, 6e-14, 4e-14])
    system = SystemConfig()
    thetas = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    alone = {t: float(tomographic_error(h, j, system, [t]).total_nm[0]) for t in thetas}
    errors: list[BaseException] = []
    got: dict[float, list[float]] = {t: [] for t in thetas}

    def worker(k: int) -> None:
        try:
            for i in range(6):
                t = thetas[(k + i) % len(thetas)]
                got[t].append(float(tomographic_error(h, j, system, [t]).total_nm[0]))
        except BaseException as exc:  # noqa: BLE001
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert levels.PLANS.current_bytes <= 600_000
    for t in thetas:
        assert got[t] and all(v == pytest.approx(alone[t], rel=1e-12) for v in got[t])
