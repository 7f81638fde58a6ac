"""A change notification for threads and asyncio tasks alike: what a job's progress stream
waits on."""

from __future__ import annotations

import asyncio
import threading
from typing import Any


class Changed:
    """A job's change notification, for threads and for asyncio tasks alike.

    ``with changed:`` holds its lock; :meth:`notify` (called with or without it) bumps
    :attr:`version` and wakes every waiter: threads blocked in :meth:`wait_sync` and coroutines
    awaiting :meth:`wait` on any event loop (woken through ``call_soon_threadsafe``).
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.version = 0
        self._waiters: list[tuple[asyncio.AbstractEventLoop, asyncio.Future[None]]] = []

    def __enter__(self) -> Changed:
        self._cond.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._cond.__exit__(*exc)

    def notify(self) -> None:
        with self._cond:
            self.version += 1
            waiters, self._waiters = self._waiters, []
            self._cond.notify_all()
        for loop, fut in waiters:
            try:
                loop.call_soon_threadsafe(_resolve, fut)
            except RuntimeError:  # that loop is closed: nobody waits there any more
                pass

    def wait_sync(self, seen: int, timeout: float | None = None) -> int:
        """Block until :attr:`version` differs from ``seen`` (or the timeout); the version."""
        with self._cond:
            self._cond.wait_for(lambda: self.version != seen, timeout)
            return self.version

    async def wait(self, seen: int, timeout: float | None = None) -> int:
        """Until :attr:`version` differs from ``seen`` (or the timeout); returns the version."""
        loop = asyncio.get_running_loop()
        with self._cond:
            if self.version != seen:
                return self.version
            fut: asyncio.Future[None] = loop.create_future()
            self._waiters.append((loop, fut))
        try:
            await asyncio.wait_for(fut, timeout)
        except TimeoutError:
            with self._cond:
                if (loop, fut) in self._waiters:
                    self._waiters.remove((loop, fut))
        return self.version


def update(job: Any, **changes: Any) -> None:
    """Set ``changes`` on ``job`` (anything with a ``changed: Changed``) under its lock, then
    wake whoever waits for its next change."""
    with job.changed:
        for k, v in changes.items():
            setattr(job, k, v)
        job.changed.notify()


def _resolve(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
