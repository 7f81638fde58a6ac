"""The memory ceiling: work starts only while the process plus the work in flight fit under it."""

from __future__ import annotations

import threading
import time

import pytest

from tomoscope.service.admission import MemoryGate, Overloaded, resident_bytes

MB = 1024**2
IDLE = 100 * MB  # a process' resident set held still, so that only the gate's policy is tested


def test_resident_memory_is_read() -> None:
    assert resident_bytes() > 10 * MB


def test_work_waits_for_room_then_is_refused() -> None:
    gate = MemoryGate(IDLE + 300 * MB, wait_s=0.3, resident=lambda: IDLE)
    with gate.reserve(200 * MB):
        t0 = time.monotonic()
        with pytest.raises(Overloaded, match="memory ceiling"):
            with gate.reserve(200 * MB):
                pass
        assert time.monotonic() - t0 >= 0.3  # it waited for the first to finish
        with gate.reserve(50 * MB):  # what fits beside it starts at once
            assert gate.reserved == 250 * MB
    assert gate.reserved == 0


def test_waiting_work_starts_when_room_is_freed() -> None:
    gate = MemoryGate(IDLE + 300 * MB, wait_s=30, resident=lambda: IDLE)
    started = threading.Event()
    release = threading.Event()

    def first() -> None:
        with gate.reserve(200 * MB):
            started.set()
            release.wait(30)

    t = threading.Thread(target=first)
    t.start()
    started.wait(30)
    threading.Timer(0.2, release.set).start()
    with gate.reserve(200 * MB):
        assert not t.is_alive() or release.is_set()
    t.join(30)


def test_work_larger_than_the_room_left_with_nothing_running_is_refused() -> None:
    # no wait: nothing is running that could free room
    gate = MemoryGate(IDLE + 10 * MB, wait_s=3600, resident=lambda: IDLE)
    with pytest.raises(Overloaded):
        with gate.reserve(100 * MB):
            pass
    assert gate.reserved == 0
