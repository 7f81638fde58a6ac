"""The χ tables of a chunk of profiles, in blocks of lanes, made by matrix products."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier import kernels
from tomoscope.fourier.blas import blocks_in_threads, table_threads
from tomoscope.fourier.scratch import SCRATCH

TABLE_GROUP_BLOCKS = 8
"""Blocks of a chunk's tables made by one matrix product (on one thread, into a temporary of
TABLE_TILE_ROWS × TABLE_GROUP_BLOCKS · lanes samples, 1 MB)."""
TABLE_TILE_ROWS = 256
"""Table samples of a group's product at a time (its temporary stays in the core's cache)."""


SERIAL_BELOW = 2
"""Fewer profiles than this (one) run on one thread, lanes of nodes; two or more run in lanes of
profiles (a set of 2-7 in one block of 8 lanes: faster than the node kernel from two on)."""


def lane_count(n_profiles: int) -> int:
    """Lanes of the profile kernel for n profiles: PROFILE_LANES, or fewer (a multiple of 8) so
    that a small set is padded little and still makes two blocks for the threads."""
    if n_profiles >= 2 * kernels.PROFILE_LANES:
        return kernels.PROFILE_LANES
    return max(8, 8 * -(-n_profiles // 16))


def padded(cols: NDArray[np.int64], lanes: int) -> NDArray[np.int64]:
    # columns padded to a multiple of the lane count with copies of the last one
    pad = (-cols.size) % lanes
    return np.concatenate([cols, np.full(pad, cols[-1])]) if pad else cols


class Tables:
    """The χ tables of a chunk of profiles, in blocks of lanes: ``re[b, i, l] + 1j im[b, i, l]``
    = χ_p(u_i) for profile p = b·lanes + l of the chunk.

    The lane kernel reads, at each node, a few samples of every lane of one block: with each
    block contiguous (n_table × lanes, a few MB) they stay in the core's cache, where one table
    of the whole chunk (samples × profiles) would be read 512 bytes per 8 kB row. Columns past
    the chunk's profiles repeat its last one. A few profiles get one lane per block, so that each
    profile's table is one contiguous row.
    """

    re: NDArray[np.float64]
    im: NDArray[np.float64]

    def __init__(self, js: NDArray[np.float64], cos_t: NDArray[np.float64],
                 sin_t: NDArray[np.float64]) -> None:
        n_rows = js.shape[0]
        self.n_rows = n_rows
        self.lanes = lane_count(n_rows) if n_rows >= SERIAL_BELOW else 1
        cols = padded(np.arange(n_rows), self.lanes)
        n_blocks = cols.size // self.lanes
        n_table = cos_t.shape[1]
        shape = (n_blocks, n_table, self.lanes)
        # memory already mapped: the previous chunk's or an earlier call's (~100 MB per chunk)
        self.re, self.im = SCRATCH.take(shape), SCRATCH.take(shape)
        cos_tt, sin_tt = cos_t.T, sin_t.T
        lanes = self.lanes

        # up to TABLE_GROUP_BLOCKS blocks in one product (samples × layers by layers × 512),
        # TABLE_TILE_ROWS samples at a time, each tile's columns copied out to the blocks while
        # the tile is in the core's cache: a third faster than one product per block, and a
        # fifth faster than the whole group's product copied out from memory; fewer blocks when
        # a small chunk would otherwise leave a thread idle
        per = max(1, min(TABLE_GROUP_BLOCKS, -(-n_blocks // table_threads())))

        def group(g: int) -> None:
            b0 = g * per
            b1 = min(b0 + per, n_blocks)
            jb = js[cols[b0 * lanes : b1 * lanes]].T
            if b1 - b0 == 1:
                np.matmul(cos_tt, jb, out=self.re[b0])
                np.matmul(sin_tt, jb, out=self.im[b0])
                return
            rows = min(TABLE_TILE_ROWS, n_table)
            tmp = SCRATCH.take((rows, (b1 - b0) * lanes))
            try:
                for i0 in range(0, n_table, rows):
                    i1 = min(i0 + rows, n_table)
                    t = tmp[: i1 - i0]
                    for src, dst in ((cos_tt, self.re), (sin_tt, self.im)):
                        np.matmul(src[i0:i1], jb, out=t)
                        dst[b0:b1, i0:i1] = t.reshape(i1 - i0, b1 - b0, lanes).transpose(1, 0, 2)
            finally:
                SCRATCH.give(tmp)

        blocks_in_threads(group, -(-n_blocks // per))

    @classmethod
    def holding(cls, n_rows: int, n_table: int) -> Tables:
        """Room for the tables of n_rows profiles, one lane per block, filled by the caller."""
        t = cls.__new__(cls)
        t.n_rows, t.lanes = n_rows, 1
        t.re, t.im = SCRATCH.take((n_rows, n_table, 1)), SCRATCH.take((n_rows, n_table, 1))
        return t

    def release(self) -> None:
        """Return the tables' memory to the scratch pool (the tables are not used after)."""
        SCRATCH.give(self.re)
        SCRATCH.give(self.im)

    def row(self, q: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One profile's table (re, im), contiguous."""
        b, lane = divmod(q, self.lanes)
        return (np.ascontiguousarray(self.re[b, :, lane]),
                np.ascontiguousarray(self.im[b, :, lane]))

    def complex(self) -> NDArray[np.complex128]:
        """(profiles × samples) complex, for the complex and scalar kernels."""
        t = (self.re + 1j * self.im).transpose(0, 2, 1).reshape(-1, self.re.shape[1])
        return np.ascontiguousarray(t[: self.n_rows])

    def blocks(self, todo: NDArray[np.int64]) -> tuple[Any, Any, NDArray[np.int64], int]:
        """Tables of the profiles ``todo`` in blocks for the lane kernel: the chunk's own when
        it is all of them, else gathered; with the chunk rows of the columns and the lanes."""
        if todo.size == self.n_rows and self.lanes > 1:
            cols = padded(np.arange(self.n_rows), self.lanes)
            return self.re, self.im, cols, self.lanes
        lanes = lane_count(todo.size)
        cols = padded(todo, lanes)
        b, lane = np.divmod(cols, self.lanes)
        shape = (cols.size // lanes, self.re.shape[1], lanes)
        re, im = SCRATCH.take(shape), SCRATCH.take(shape)
        kernels.gather_lanes(self.re, self.im, b, lane, re, im)
        return re, im, cols, lanes
