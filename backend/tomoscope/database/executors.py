"""Where the chunks of a build run: in process, a process pool, or a Dask cluster.

Each chunk is one call of :func:`evaluate_chunk`, a module-level function of plain arguments so
that it pickles to pool processes and Dask workers.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier import tomographic_error
from tomoscope.fourier.system import SystemConfig

RESULT_KINDS = ("total_nm", "tomography_nm", "noise_nm", "rel_error_estimate")
_RESULT_KINDS = RESULT_KINDS


# ---------------------------------------------------------------------------------------------
# the unit of work
# ---------------------------------------------------------------------------------------------
def evaluate_chunk(
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    system: dict[str, Any],
    asterisms_arcmin: NDArray[np.float64],
    rtol: float | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Engine errors of one chunk of profiles: arrays (n, A) keyed by :data:`_RESULT_KINDS`.

    A module-level function of plain arguments (the system as its dict) so it pickles to pool
    processes and Dask workers.
    """
    sysc = SystemConfig.from_dict(system)
    res = (tomographic_error(heights_m, cn2dh, sysc, asterisms_arcmin) if rtol is None
           else tomographic_error(heights_m, cn2dh, sysc, asterisms_arcmin, rtol=rtol))
    return {k: np.asarray(getattr(res, k), dtype=np.float64) for k in _RESULT_KINDS}


@dataclass(frozen=True)
class Task:
    index: int
    start: int
    stop: int


# ---------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------
class ChunkExecutor(Protocol):
    """Runs chunk tasks and yields ``(task index, result)`` in completion order."""

    name: str

    def run(self, fn: Callable[..., Any],
            tasks: Iterable[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]: ...

    def close(self) -> None: ...


class InProcessExecutor:
    """Evaluates chunks one after the other in the calling process (the engine may thread)."""

    name = "in-process"

    def run(self, fn: Callable[..., Any],
            tasks: Iterable[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]:
        for index, args in tasks:
            yield index, fn(*args)

    def close(self) -> None:
        pass


class FuturesExecutor:
    """Chunks on a :class:`concurrent.futures.Executor` (by default a process pool of ``workers``).

    Processes are started with ``spawn`` unless ``mp_context`` says otherwise: forking a process
    that holds threads (a web server, numba's thread pool) can deadlock the child.
    """

    def __init__(self, workers: int | None = None, *, executor: Executor | None = None,
                 mp_context: str = "spawn") -> None:
        if executor is None:
            import multiprocessing

            if workers is not None and workers < 1:
                raise ValueError(f"workers: must be >= 1, got {workers}")
            executor = ProcessPoolExecutor(max_workers=workers,
                                           mp_context=multiprocessing.get_context(mp_context))
            self._owned = True
            self.name = f"process-pool({workers or os.cpu_count()})"
        else:
            self._owned = False
            self.name = type(executor).__name__
        self.executor = executor

    def run(self, fn: Callable[..., Any],
            tasks: Iterable[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]:
        futures: dict[Future[Any], int] = {self.executor.submit(fn, *args): index
                                           for index, args in tasks}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        if self._owned:
            self.executor.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """Chunks on a Dask distributed cluster, given its scheduler address or a ``Client``.

    Workers must have tomoscope installed (they import :func:`evaluate_chunk`). Each task's
    profiles travel with it, so workers need no access to the input files. At most
    ``in_flight`` tasks (default: two per worker thread, at least four) are on the cluster at
    a time: the next chunk is sent when one comes back, so the cluster never holds more than
    a few chunks of profiles and results, whatever the size of the build.
    """

    def __init__(self, scheduler: str | None = None, *, client: Any = None,
                 timeout_s: float = 30.0, in_flight: int | None = None) -> None:
        if in_flight is not None and in_flight < 1:
            raise ValueError(f"in_flight: must be >= 1, got {in_flight}")
        self.in_flight = in_flight
        import distributed

        self._distributed = distributed
        if client is None:
            if not scheduler:
                raise ValueError("scheduler: give a scheduler address such as tcp://host:8786")
            try:
                client = distributed.Client(scheduler, timeout=timeout_s)
            except OSError as exc:
                raise ConnectionError(f"scheduler: cannot connect to {scheduler}: {exc}") from exc
            self._owned = True
        else:
            self._owned = False
        self.client = client
        self.name = f"dask({client.scheduler.address})"

    def _window(self) -> int:
        if self.in_flight is not None:
            return self.in_flight
        try:
            threads = sum(self.client.nthreads().values())
        except Exception:  # a scheduler that does not say: a small fixed window
            threads = 2
        return max(4, 2 * int(threads))

    def run(self, fn: Callable[..., Any],
            tasks: Iterable[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]:
        pending = iter(tasks)
        running: dict[str, tuple[int, Any]] = {}
        queue = self._distributed.as_completed()

        def submit_next() -> bool:
            nxt = next(pending, None)
            if nxt is None:
                return False
            index, args = nxt
            # pure=False: a chunk must really be computed, never served from another build's key
            fut = self.client.submit(fn, *args, pure=False, key=f"tomoscope-chunk-{index}-"
                                     f"{os.getpid()}-{time.monotonic_ns()}")
            running[fut.key] = (index, fut)
            queue.add(fut)
            return True

        try:
            for _ in range(self._window()):
                if not submit_next():
                    break
            while running:
                fut = next(queue)
                index, _ = running.pop(fut.key)
                result = fut.result()
                fut.release()
                submit_next()  # one in, one out: the window stays full until the end
                yield index, result
        finally:
            for _, fut in running.values():
                fut.cancel()

    def close(self) -> None:
        if self._owned:
            self.client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None) -> ChunkExecutor:
    """The executor for CLI-style options: Dask if ``scheduler``, a pool if ``workers`` > 1."""
    if scheduler:
        if workers is not None:
            raise ValueError("workers: give either a number of workers or a scheduler, not both")
        return DaskExecutor(scheduler)
    if workers is not None and workers > 1:
        return FuturesExecutor(workers)
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    return InProcessExecutor()


def as_chunk_executor(executor: Any) -> tuple[ChunkExecutor, bool]:
    """Wrap what the caller gave; returns (executor, whether we must close it)."""
    if executor is None:
        return InProcessExecutor(), True
    if isinstance(executor, (InProcessExecutor, FuturesExecutor, DaskExecutor)):
        return executor, False
    if isinstance(executor, Executor):
        return FuturesExecutor(executor=executor), False
    if type(executor).__module__.startswith("distributed") and hasattr(executor, "submit"):
        return DaskExecutor(client=executor), False
    if hasattr(executor, "run") and hasattr(executor, "close"):
        return executor, False
    raise TypeError(f"executor: unsupported {type(executor).__name__}; give a ChunkExecutor, a "
                    "concurrent.futures.Executor or a distributed.Client")


# ---------------------------------------------------------------------------------------------
# resume directory
# ---------------------------------------------------------------------------------------------
