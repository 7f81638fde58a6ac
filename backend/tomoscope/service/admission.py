"""The memory ceiling of a server process: work starts only while it fits under it.

Every piece of engine work a server runs reserves its estimated peak (see
:mod:`tomoscope.service.bounds`) before it starts. It is admitted when the process' resident
memory plus the reservations of the work already running plus its own estimate stay under the
ceiling; otherwise it waits for running work to finish, up to ``wait_s``, then is refused as
:class:`Overloaded` (a 503 with Retry-After: the request itself is fine, the server is full).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager


def resident_bytes() -> int:
    """Resident set size of this process (Linux ``/proc``; 0 where it cannot be read)."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


class Overloaded(Exception):
    """The work does not fit under the memory ceiling now; retry after ``retry_after`` s."""

    def __init__(self, message: str, retry_after: int = 2) -> None:
        super().__init__(message)
        self.retry_after = retry_after


class MemoryGate:
    def __init__(self, ceiling_bytes: int, wait_s: float = 10.0) -> None:
        self.ceiling = ceiling_bytes
        self.wait_s = wait_s
        self.reserved = 0
        self._cond = threading.Condition()

    def _fits(self, nbytes: int) -> bool:
        return resident_bytes() + self.reserved + nbytes <= self.ceiling

    @contextmanager
    def reserve(self, nbytes: int) -> Iterator[None]:
        deadline = time.monotonic() + self.wait_s
        with self._cond:
            while not self._fits(nbytes):
                left = deadline - time.monotonic()
                if self.reserved == 0 or left <= 0:
                    raise Overloaded(
                        f"the server is at its memory ceiling ({self.ceiling / 2**30:.3g} GiB): "
                        "retry shortly")
                self._cond.wait(timeout=min(left, 0.5))
            self.reserved += nbytes
        try:
            yield
        finally:
            with self._cond:
                self.reserved -= nbytes
                self._cond.notify_all()
