"""The memory ceiling of a server process: work starts only while it fits under it.

Every piece of work a server runs that allocates by the size of its request (tomography, jobs,
the what-ifs, studies, analyses, uploads and their builds, and the databases it loads) reserves
its estimated peak (the engine's plan, :mod:`tomoscope.service.bounds`) before it starts. It is
admitted when the process' resident memory plus the reservations of the work already running
plus its own estimate stay under the ceiling. Otherwise the gate first frees what can be read
again (the least recently used loaded databases, never the default one: its ``evictors``),
then waits for running work to finish, up to ``wait_s``, then refuses as :class:`Overloaded`
(a 503 with Retry-After: the request itself is fine, the server is full).
"""

from __future__ import annotations

import gc
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager


def resident_bytes() -> int:
    """Resident memory this process holds: its resident set less the file pages it maps
    (Linux ``/proc``; 0 where it cannot be read). A memory-mapped database's pages belong to
    the system's page cache, which takes them back when it needs them: they are not counted."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            fields = fh.read().split()
            return (int(fields[1]) - int(fields[2])) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


class Overloaded(Exception):
    """The work does not fit under the memory ceiling now; retry after ``retry_after`` s."""

    def __init__(self, message: str, retry_after: int = 2) -> None:
        super().__init__(message)
        self.retry_after = retry_after


class MemoryGate:
    def __init__(self, ceiling_bytes: int, wait_s: float = 10.0,
                 resident: Callable[[], int] = resident_bytes) -> None:
        self.ceiling = ceiling_bytes
        self.wait_s = wait_s
        self.resident = resident
        """What the process holds now (its resident set; a test may count its own arrays)."""
        self.reserved = 0
        self.evictors: list[Callable[[], bool]] = []
        """Each frees something that can be made again (True) or has nothing left (False)."""
        self._cond = threading.Condition()

    def _fits(self, nbytes: int) -> bool:
        return self.resident() + self.reserved + nbytes <= self.ceiling

    def _evict_one(self) -> bool:
        for evict in self.evictors:
            if evict():
                gc.collect()  # the arrays of an entry may sit in reference cycles
                return True
        return False

    def make_room(self, nbytes: int) -> None:
        """Evict until ``nbytes`` more fit (or nothing is left to evict); reserves nothing."""
        with self._cond:
            while not self._fits(nbytes) and self._evict_one():
                pass

    @contextmanager
    def reserve(self, nbytes: int) -> Iterator[None]:
        nbytes = max(int(nbytes), 0)
        deadline = time.monotonic() + self.wait_s
        with self._cond:
            while not self._fits(nbytes):
                if self._evict_one():
                    continue
                left = deadline - time.monotonic()
                if self.reserved == 0 or left <= 0:
                    raise Overloaded(
                        f"the server is at its memory ceiling ({self.ceiling / 2**30:.3g} GiB): "
                        f"{nbytes / 2**20:.4g} MiB more do not fit beside the "
                        f"{self.resident() / 2**20:.4g} MiB in use; retry shortly")
                self._cond.wait(timeout=min(left, 0.5))
            self.reserved += nbytes
        try:
            yield
        finally:
            with self._cond:
                self.reserved -= nbytes
                self._cond.notify_all()
