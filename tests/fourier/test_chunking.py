"""Chunks of profiles: a long χ table makes the engine's chunks smaller, never its answers
different, and the work bounds follow the chunk the engine will use."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from tomoscope.fourier import (
    SystemConfig,
    blas,
    dispatch,
    engine,
    phase,
    refine,
    scratch,
    sizing,
    slots,
    tomographic_error,
)
from tomoscope.fourier.geometry import layer_geometry
from tomoscope.service import bounds
from tomoscope.service.limits import Limits

H = np.linspace(0.0, 20_000.0, 40)


def profiles(n: int, seed: int = 5) -> np.ndarray:
    return np.random.default_rng(seed).uniform(1e-15, 1e-13, (n, H.size))


def test_chunk_rows_keeps_the_tables_in_budget() -> None:
    for n_table in (100, 4_000, 8_310, 13_850, 10**6):
        rows = sizing.chunk_rows(n_table)
        assert 64 <= rows <= sizing.PROFILE_CHUNK
        assert rows in (sizing.PROFILE_CHUNK, 64) or rows % 128 == 0
        if rows > 64:
            assert rows * n_table * sizing.TABLE_PEAK_BYTES <= sizing.CHUNK_TABLE_BYTES
    assert sizing.chunk_rows(100) == sizing.PROFILE_CHUNK
    assert sizing.chunk_rows(10**6) == 64


@pytest.mark.parametrize("n_lgs", [6, 3])
def test_small_chunks_give_the_same_errors(monkeypatch: pytest.MonkeyPatch, n_lgs: int) -> None:
    system = SystemConfig(n_lgs=n_lgs)
    j = profiles(200)
    whole = tomographic_error(H, j, system, [1.0, 3.0])
    monkeypatch.setattr(sizing, "CHUNK_TABLE_BYTES", 1)  # every chunk the lane minimum, 64
    chunked = tomographic_error(H, j, system, [1.0, 3.0])
    np.testing.assert_allclose(chunked.total_nm, whole.total_nm, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(chunked.level, whole.level)


@pytest.mark.parametrize("pooled", [False, True])
def test_estimate_follows_the_smaller_chunk_and_bounds_its_peak(
        monkeypatch: pytest.MonkeyPatch, pooled: bool) -> None:
    system = SystemConfig(n_lgs=3)
    j = profiles(256, seed=8)
    tomographic_error(H, j[:70], system, [4.0])  # kernels and plans made before the measure
    full = bounds.estimate(H, system, np.array([4.0]), n_profiles=256)
    monkeypatch.setattr(sizing, "CHUNK_TABLE_BYTES", 1)
    if not pooled:  # the chunks' tables alone
        monkeypatch.setattr(sizing, "POOL_ROWS", 0)
        small = bounds.estimate(H, system, np.array([4.0]), n_profiles=256)
        assert small.bytes < full.bytes
    else:  # four chunks of 64: the refinement pool is counted beside them
        small = bounds.estimate(H, system, np.array([4.0]), n_profiles=256)
        monkeypatch.setattr(sizing, "POOL_ROWS", 0)
        unpooled = bounds.estimate(H, system, np.array([4.0]), n_profiles=256)
        monkeypatch.undo()
        monkeypatch.setattr(sizing, "CHUNK_TABLE_BYTES", 1)
        rows = min(sizing.pool_rows(small.table_samples), 256)
        assert small.bytes - unpooled.bytes == pytest.approx(rows * small.table_samples * 16,
                                                             rel=1e-3)
        assert rows > 0
    scratch.SCRATCH.clear()  # every buffer allocated in the call, where tracemalloc sees it
    tracemalloc.start()
    try:
        tomographic_error(H, j, system, [4.0])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak <= small.bytes, (peak, small.bytes)


def test_whole_database_what_ifs_fit_a_requests_memory() -> None:
    """The slider's widest asterism (6′) and the percentile track's twelve diameters over the
    shipped database, for 1-8 guide stars, LGS or NGS: one engine call (a chunk of 1024 profiles
    and the refinement pool) within the memory a request may take (a 1024-profile chunk at 6′
    was estimated at 560-870 MiB and refused)."""
    from tomoscope.api.routers.whatif import TRACK_DIAMETERS
    from tomoscope.database.store import default_database_path, load_database

    db = load_database(default_database_path())
    h = db.profiles.heights_m
    limit = Limits().max_request_bytes
    for k in range(1, 9):
        for lgs in (90e3, None):
            system = SystemConfig(n_lgs=k, lgs_altitude_m=lgs)
            for ast in ([6.0], list(TRACK_DIAMETERS)):
                # one call over the whole database: one chunk and the refinement pool
                est = bounds.estimate(h, system, np.array(ast), n_profiles=len(db))
                assert est.bytes <= limit, (k, lgs, len(ast), est.bytes / 2**20)


def test_refined_profiles_gathered_in_pieces_give_the_same_errors(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from tomoscope.database.store import default_database_path, load_database

    db = load_database(default_database_path())
    h, j = db.profiles.heights_m, db.profiles.cn2dh[:300]
    system = SystemConfig(n_lgs=7)  # at 4′ about a sixth of the default profiles refine
    whole = tomographic_error(h, j, system, [4.0])
    assert (whole.level > 2).sum() > 20  # the refinement (a subset of the chunk) is exercised
    monkeypatch.setattr(dispatch, "GATHER_ROWS", 16)  # pieces of 16, the last one maybe < 8
    pieces = tomographic_error(h, j, system, [4.0])
    np.testing.assert_allclose(pieces.total_nm, whole.total_nm, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(pieces.level, whole.level)


def test_buffers_kept_between_calls_leave_no_trace_in_the_answers() -> None:
    """The χ tables, the products' temporaries and the gathered copies come from memory kept
    between calls (scratch.SCRATCH), larger than needed and full of an earlier call's numbers:
    a call's answers are the same after a bigger call, a different system and a smaller one as
    on an empty pool, and the pool never keeps more than its bound."""
    j = profiles(300, seed=11)
    scratch.SCRATCH.clear()
    first = tomographic_error(H, j, SystemConfig(n_lgs=3), [0.5, 2.0])
    assert scratch.SCRATCH.idle, "the call gave its tables back"
    tomographic_error(H, profiles(1500, seed=12), SystemConfig(), [6.0])  # longer tables
    tomographic_error(H, j[:7], SystemConfig(n_lgs=5), [1.0])  # one lane per block
    again = tomographic_error(H, j, SystemConfig(n_lgs=3), [0.5, 2.0])
    assert np.array_equal(again.total_nm, first.total_nm)
    assert np.array_equal(again.level, first.level)
    kept = sum(b.nbytes for b in scratch.SCRATCH.idle)
    assert 0 < kept <= scratch.SCRATCH_KEEP_BYTES


def test_scratch_pool_lends_each_buffer_to_one_caller_at_a_time() -> None:
    pool = scratch.Scratch(12_000)  # bytes: 1500 float64
    a = pool.take((10, 100))
    pool.give(a)
    b = pool.take((5, 100))  # the idle buffer, big enough
    assert np.shares_memory(a, b)
    c = pool.take((5, 100))  # none idle: a new one
    assert not np.shares_memory(b, c)
    pool.give(b)
    pool.give(b)  # twice: kept once
    pool.give(c)
    assert len(pool.idle) == 2 and sum(x.nbytes for x in pool.idle) == 12_000
    d = np.empty(1000)
    pool.give(d)  # over the bound: the longest idle (a's memory) goes
    assert sum(x.nbytes for x in pool.idle) <= pool.keep
    assert not any(np.shares_memory(x, a) for x in pool.idle)
    assert any(x is d for x in pool.idle)
    pool.give(np.empty(2000))  # bigger than the bound: not kept
    assert sum(x.nbytes for x in pool.idle) <= pool.keep


def test_prime_leaves_a_whole_chunk_of_table_memory_and_the_phase_table() -> None:
    """engine.prime (run by the server after the kernels are compiled) leaves one chunk's χ
    tables at the widest asterism in the scratch pool, and the phase table in its cache."""
    scratch.SCRATCH.clear()
    phase.PHASES.clear()
    system = SystemConfig()
    engine.prime(H, system, 6.0)
    geo = layer_geometry(H, system)
    hs = geo.stretched_m[geo.sensed]
    du, n_table = sizing.table_spacing(float(hs.max()), 6.0, system.cutoff_frequency,
                                        slots.table_reach(system, 6.0, False))
    chunk = min(sizing.PROFILE_CHUNK, sizing.chunk_rows(n_table))
    biggest = sorted((b.nbytes for b in scratch.SCRATCH.idle), reverse=True)
    assert len(biggest) >= 2 and biggest[1] >= chunk * n_table * 8  # re and im of a chunk
    assert len(phase.PHASES) == 1


def test_blas_limit_of_overlapping_users_is_restored_by_the_last_one_out() -> None:
    """Engine calls in two threads overlap: BLAS stays on one thread until both are done, then
    gets its own count back (restoring per user, out of order, would leave it wrong)."""
    from threadpoolctl import threadpool_info

    def blas_threads() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    assert before, "numpy's BLAS is loaded"
    a, b = blas.SingleThreadedBlas(), blas.SingleThreadedBlas()
    a.__enter__()
    b.__enter__()
    assert blas_threads() == [1] * len(before)
    a.__exit__(None, None, None)  # the first one out: the other still runs
    assert blas_threads() == [1] * len(before)
    b.__exit__(None, None, None)
    assert blas_threads() == before


@pytest.mark.parametrize("pool", [48, 4])
def test_profiles_refined_in_the_pool_give_the_errors_of_their_chunk(
        monkeypatch: pytest.MonkeyPatch, pool: int) -> None:
    """The profiles refined past level 2 wait in the pool across chunks and are refined there
    together: the same levels and errors as refined in their own chunk. A pool of 48 fills and
    is refined in the middle of the call as well as at its end; one of 4 is too small for most
    chunks (10-46 profiles to refine each), which then refine their own."""
    from tomoscope.database.store import default_database_path, load_database

    db = load_database(default_database_path())
    h, j = db.profiles.heights_m, db.profiles.cn2dh[:640]
    system = SystemConfig(n_lgs=7)
    monkeypatch.setattr(sizing, "PROFILE_CHUNK", 128)
    monkeypatch.setattr(sizing, "POOL_ROWS", 0)  # no pool: each chunk refines its own
    alone = tomographic_error(h, j, system, [2.0, 4.0])
    assert (alone.level > 2).sum() > 60
    made: list[int] = []
    real = refine.Pool.__init__

    def spy(self, capacity, *args):  # type: ignore[no-untyped-def]
        made.append(capacity)
        real(self, capacity, *args)

    monkeypatch.setattr(sizing, "pool_rows", lambda n_table: pool)
    monkeypatch.setattr(refine.Pool, "__init__", spy)
    pooled = tomographic_error(h, j, system, [2.0, 4.0])
    assert made == [pool]
    np.testing.assert_array_equal(pooled.level, alone.level)
    np.testing.assert_allclose(pooled.total_nm, alone.total_nm, rtol=1e-12, atol=0)
    np.testing.assert_allclose(pooled.rel_error_estimate, alone.rel_error_estimate, rtol=1e-9,
                               atol=1e-15)


@pytest.mark.parametrize("general", [False, True])
@pytest.mark.parametrize("n_lgs", range(1, 11))
def test_table_reaches_every_node_and_no_further(n_lgs: int, general: bool) -> None:
    """The χ table is made as long as u = f·v gets at the nodes of every level (fc times the
    largest |vx| + |vy| of the slot vectors), not to the bound √2 fc Θ: 0.35-1 of it."""
    from tomoscope.fourier.quadrature import MAX_LEVEL, polar_rule
    from tomoscope.fourier.system import ARCMIN

    system = SystemConfig(n_lgs=n_lgs)
    theta = 6.0
    reach = slots.table_reach(system, theta, general)
    vecs = slots.slots(system, theta, general)["vecs"]
    fc = system.cutoff_frequency
    u_nodes = 0.0
    for level in range(1, MAX_LEVEL + 1):
        rule = polar_rule(fc, level, n_lgs)
        u = np.abs(np.outer(rule.fx, vecs[:, 0]) + np.outer(rule.fy, vecs[:, 1]))
        u_nodes = max(u_nodes, float(u.max()))
    assert u_nodes <= fc * reach * (1 + 1e-12)
    assert u_nodes >= 0.97 * fc * reach  # the corners of the square come close to it
    assert reach <= np.sqrt(2.0) * theta * ARCMIN * (1 + 1e-12)
