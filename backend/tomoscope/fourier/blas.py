"""Threads of the table products: BLAS held to one thread, groups of blocks on numba's count."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

_BLAS: dict[str, Any] = {"controller": None, "limit": None, "users": 0}
_BLAS_LOCK = threading.Lock()


class SingleThreadedBlas:
    """A context in which BLAS runs on the calling thread only (threadpoolctl). BLAS's thread
    count is one setting for the whole process: the first of concurrent users sets it, the last
    one out restores it (one ``limit`` each would restore it out of order)."""

    def __enter__(self) -> None:
        with _BLAS_LOCK:
            if _BLAS["users"] == 0:
                if _BLAS["controller"] is None:
                    from threadpoolctl import ThreadpoolController

                    _BLAS["controller"] = ThreadpoolController()
                _BLAS["limit"] = _BLAS["controller"].limit(limits=1, user_api="blas")
            _BLAS["users"] += 1

    def __exit__(self, *exc: Any) -> None:
        with _BLAS_LOCK:
            _BLAS["users"] -= 1
            if _BLAS["users"] == 0:
                _BLAS["limit"].restore_original_limits()
                _BLAS["limit"] = None


def table_threads() -> int:
    """Threads the table products run on: as many as numba's kernels use on this thread."""
    import numba

    return max(1, int(numba.get_num_threads()))


def blocks_in_threads(fn: Any, n_blocks: int) -> None:
    """``fn(b)`` for b < n_blocks, on as many threads as the kernels use (numba's count for this
    thread), each product on one BLAS thread.

    The products of a chunk's tables (samples × layers by layers × 64 or 512) are too small for
    BLAS's own threads to pay: they reached about 24 GFLOP/s on two cores, and after each call
    they spin for a while, which slowed the kernel run right after the products by a fifth. A
    group of blocks per thread, BLAS single-threaded, reaches ~34 GFLOP/s, and the kernels then
    have the cores to themselves.
    """
    n_threads = min(table_threads(), n_blocks)
    with SingleThreadedBlas():
        if n_threads <= 1:
            for b in range(n_blocks):
                fn(b)
            return
        with ThreadPoolExecutor(n_threads, thread_name_prefix="tomoscope-tables") as ex:
            for _ in ex.map(fn, range(n_blocks)):
                pass
