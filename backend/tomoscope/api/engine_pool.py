"""The engine pool: threads for engine work started by requests, with a bounded waiting line,
and the way a request runs its work there (memory reserved, cancelled when its client goes)."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from fastapi import HTTPException, Request

from tomoscope.fourier.engine import Cancelled
from tomoscope.service.admission import MemoryGate, Overloaded

T = TypeVar("T")

DISCONNECT_POLL_S = 0.25
"""How often a request running engine work looks whether its client is still there."""


class Busy(Exception):
    """The queue is full: the client should retry after ``retry_after`` seconds."""

    def __init__(self, message: str, retry_after: int, status_code: int = 429) -> None:
        super().__init__(message)
        self.retry_after = retry_after
        self.status_code = status_code


class EnginePool:
    """Threads for engine work started by requests, with a bounded waiting line.

    The numba kernels release the GIL, so threads run in parallel; the bound keeps a burst of
    expensive requests from piling up (they get 503 + Retry-After) while the read endpoints, which
    run on the server's own thread pool, are never queued behind them. ``gate`` is the server's
    memory gate, which :func:`run_engine` reserves a request's memory in.
    """

    def __init__(self, size: int, queue_length: int, gate: MemoryGate) -> None:
        self._executor = ThreadPoolExecutor(size, thread_name_prefix="tomoscope-engine")
        self._limit = size + queue_length
        self._inflight = 0
        self._lock = threading.Lock()
        self.gate = gate

    async def run(self, work: Callable[[], T]) -> T:
        """``work()`` on a pool thread (503 + Retry-After when the pool and its line are full)."""
        with self._lock:
            if self._inflight >= self._limit:
                raise Busy("the engine is busy; retry shortly", retry_after=1, status_code=503)
            self._inflight += 1
        try:
            return await asyncio.wrap_future(self._executor.submit(work))
        finally:
            with self._lock:
                self._inflight -= 1

    def shutdown(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)


def client_gone() -> HTTPException:
    """The answer to a request whose client went away (it reads none): its engine work was
    cancelled at its next chunk (499, the code proxies log for it)."""
    return HTTPException(499, "the client closed the request: its work was cancelled")


def busy(exc: Overloaded) -> Busy:
    """The 503 of a request whose memory does not fit under the server's ceiling."""
    return Busy(str(exc), retry_after=exc.retry_after, status_code=503)


async def run_engine(request: Request, pool: EnginePool, nbytes: int,
                     work: Callable[[Callable[[], bool]], T]) -> T:
    """``work(cancelled)`` on the engine pool, with ``nbytes`` reserved in the memory gate (503
    when it does not fit), cancelled at the engine's next chunk when the client goes away
    (``cancelled()``, the engine's callable, then answers true)."""
    gate = pool.gate
    gone = threading.Event()

    def reserved() -> T:
        with gate.reserve(nbytes):
            if gone.is_set():
                raise Cancelled()
            return work(gone.is_set)

    task = asyncio.ensure_future(pool.run(reserved))
    try:
        while True:
            done, _ = await asyncio.wait({task}, timeout=DISCONNECT_POLL_S)
            if done:
                return task.result()
            if not gone.is_set() and await request.is_disconnected():
                gone.set()
    except Overloaded as exc:
        raise busy(exc) from None
    except Cancelled:
        raise client_gone() from None
    finally:
        if not task.done():
            gone.set()
