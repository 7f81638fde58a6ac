"""The kernel choice: which numba kernel integrates which profiles of a chunk at one level."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier import kernels, unrolled
from tomoscope.fourier.chi import SERIAL_BELOW, Tables
from tomoscope.fourier.levels import Level
from tomoscope.fourier.scratch import SCRATCH

GATHER_ROWS = 256
"""Refined profiles whose tables are gathered into lane blocks at a time (four blocks, so that
two threads share them evenly)."""
GATHER_PEAK_BYTES = 24
"""Bytes per table sample and gathered profile at the gather's peak: the gathered re and im
(16), and half as much again of margin (the gather, ``kernels.gather_lanes``, makes no
temporary; numpy's fancy indexing, before it, made one of 8)."""


def evaluate(tables: Tables, todo: NDArray[np.int64], jt: NDArray[np.float64], lv: Level,
              kernel: str) -> NDArray[np.float64]:
    """(∑ w T, ∑ w N) of the chunk's profiles ``todo`` at one level: the kernel dispatch.

    - many profiles: lanes of profiles (``integrate_*_lanes``, threaded over blocks);
    - a few: each profile alone, lanes of its nodes (``integrate_*_nodes``, this thread);
    - ``kernel="scalar"``: one profile and one node at a time, the reference of the others.

    The algebra is the real symmetric one for a centrosymmetric asterism, the complex Hermitian
    one otherwise (or always, with ``kernel="general"``).
    """
    if kernel == "scalar":
        out = np.empty((todo.size, 2))
        fn: Any = (kernels.integrate_centrosymmetric if lv.centrosymmetric
                   else kernels.integrate_general)
        fn(tables.complex(), todo, lv.idx, lv.w, lv.cj, *lv.slots, *lv.spectra(), jt,
           lv.nd.rule.weights, out)
        return out
    if todo.size >= SERIAL_BELOW and todo.size == tables.n_rows and tables.lanes > 1:
        return evaluate_lanes(tables, todo, jt, lv)  # the chunk's own tables, no copy
    if todo.size < SERIAL_BELOW:
        return evaluate_nodes(tables, todo, jt, lv)
    # the refined profiles' tables are gathered GATHER_ROWS at a time: the copies stay small
    out = np.empty((todo.size, 2))
    for k0 in range(0, todo.size, GATHER_ROWS):
        piece = todo[k0 : k0 + GATHER_ROWS]
        run = evaluate_lanes if piece.size >= SERIAL_BELOW else evaluate_nodes
        out[k0 : k0 + piece.size] = run(tables, piece, jt, lv)
    return out


def lanes_kernel(lv: Level) -> Any:
    """The lane kernel of a level: the one written out for its number of stars (unrolled.py),
    the generic one above MAX_UNROLLED stars, or with the complex solve at even K."""
    k = lv.slots[0].shape[0]
    if lv.centrosymmetric:
        return unrolled.CENTROSYMMETRIC_LANES.get(2 * k, kernels.integrate_centrosymmetric_lanes)
    return unrolled.GENERAL_LANES.get(k, kernels.integrate_general_lanes)


def evaluate_lanes(tables: Tables, todo: NDArray[np.int64], jt: NDArray[np.float64],
                    lv: Level) -> NDArray[np.float64]:
    lanes_fn = lanes_kernel(lv)
    tre, tim, cols, lanes = tables.blocks(todo)
    o = np.empty((cols.size, 2))
    lanes_fn(
        tre,
        tim,
        np.ascontiguousarray(tre[:, kernels.TABLE_GUARD, :].reshape(-1)),
        np.ascontiguousarray(jt[cols]),
        lv.idx,
        lv.w,
        lv.cj,
        *lv.slots,
        *lv.spectra(),
        lv.nd.rule.weights,
        o,
        lanes,
    )
    if tre is not tables.re:  # gathered copies
        SCRATCH.give(tre)
        SCRATCH.give(tim)
    return o[: todo.size]


def evaluate_nodes(tables: Tables, todo: NDArray[np.int64], jt: NDArray[np.float64],
                    lv: Level) -> NDArray[np.float64]:
    nodes_fn: Any = (kernels.integrate_centrosymmetric_nodes if lv.centrosymmetric
                     else kernels.integrate_general_nodes)
    out = np.empty((todo.size, 2))
    for q, row in enumerate(todo):
        t_re, t_im = tables.row(int(row))
        nodes_fn(t_re, t_im, float(t_re[kernels.TABLE_GUARD]), float(jt[row]), lv.idx, lv.w,
                 lv.cj, *lv.slots, *lv.spectra(), lv.nd.rule.weights, out[q],
                 kernels.NODE_LANES)
    return out
