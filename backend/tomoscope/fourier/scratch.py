"""Float64 buffers kept between calls, so that the χ tables' memory is mapped once."""

from __future__ import annotations

import threading

import numpy as np
from numpy.typing import NDArray

SCRATCH_KEEP_BYTES = 256 * 1024 * 1024
"""Idle table buffers kept for the next call, at most: one chunk's tables (CHUNK_TABLE_BYTES),
the products' temporaries and a gather's copies."""


class Scratch:
    """Idle float64 buffers kept between calls. A fresh array pays its page faults at its first
    touch, which for the χ tables costs about what the products that fill it do; a kept one
    pays nothing. Each buffer is lent whole to one caller at a time (``take``), and ``give``
    returns it."""

    def __init__(self, keep: int) -> None:
        self.keep = keep
        self.idle: list[NDArray[np.float64]] = []
        self.lock = threading.Lock()

    def take(self, shape: tuple[int, ...]) -> NDArray[np.float64]:
        n = int(np.prod(shape))
        with self.lock:
            fits = [i for i, b in enumerate(self.idle) if b.size >= n]
            if fits:
                b = self.idle.pop(min(fits, key=lambda i: self.idle[i].size))
                return b[:n].reshape(shape)
        return np.empty(n).reshape(shape)

    def give(self, a: NDArray[np.float64] | None) -> None:
        if a is None:
            return
        root = a
        while isinstance(root.base, np.ndarray):
            root = root.base
        if root.dtype != np.float64 or root.ndim != 1 or root.nbytes > self.keep:
            return
        with self.lock:
            if any(b is root for b in self.idle):
                return
            self.idle.append(root)
            while sum(b.nbytes for b in self.idle) > self.keep:
                self.idle.pop(0)  # the longest idle

    def clear(self) -> None:
        with self.lock:
            self.idle.clear()


SCRATCH = Scratch(SCRATCH_KEEP_BYTES)
