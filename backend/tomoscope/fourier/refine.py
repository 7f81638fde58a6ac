"""The adaptive refinement of a chunk's profiles, and the pool where refined profiles of
successive chunks wait to be refined together in full lane blocks."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier import kernels
from tomoscope.fourier.chi import Tables
from tomoscope.fourier.quadrature import MAX_LEVEL

START_LEVEL = 1
"""Quadrature level every profile is evaluated at, with the next one to estimate its error."""


@dataclass
class Refinement:
    """Where the adaptive refinement of some rows stands: their sums at the last level
    evaluated, its error estimates and level, the rows still to refine (``todo``) and the level
    they go on at."""

    var_t: NDArray[np.float64]
    var_n: NDArray[np.float64]
    est: NDArray[np.float64]
    lev: NDArray[np.int64]
    previous: NDArray[np.float64]
    previous_diff: NDArray[np.float64]
    todo: NDArray[np.int64]
    level: int

    @classmethod
    def start(cls, n_rows: int) -> Refinement:
        z = np.zeros(n_rows)
        return cls(z, z.copy(), z.copy(), np.zeros(n_rows, dtype=np.int64), z.copy(), z.copy(),
                   np.arange(n_rows), START_LEVEL)

    def take(self, todo: NDArray[np.int64]) -> Refinement:
        """The rows ``todo`` alone (renumbered from 0), to go on elsewhere."""
        return Refinement(self.var_t[todo], self.var_n[todo], self.est[todo], self.lev[todo],
                           self.previous[todo], self.previous_diff[todo],
                           np.arange(todo.size), self.level)


def refine(evaluate: Any, state: Refinement, rtol: float, until: int = MAX_LEVEL) -> Refinement:
    """Adaptive refinement of one chunk at one asterism: ``evaluate(level, todo)`` gives
    (∑ w T, ∑ w N) of the rows ``todo``; updates ``state`` (the variances, error estimates and
    levels) level by level, through level ``until`` at the most, and returns it.

    Every row is evaluated at START_LEVEL and the next; it is accepted at the first level
    where half the relative difference from the level below is ≤ rtol, and past that first
    chance only when the last two differences both are (docs/engine.md, "The quadrature").
    A refinement stopped at ``until`` goes on from its state (its ``todo`` at its ``level``)
    with the same decisions as in one run.
    """
    st = state
    var_t, var_n, est, lev = st.var_t, st.var_n, st.est, st.lev
    previous, previous_diff = st.previous, st.previous_diff
    todo, level = st.todo, st.level
    while todo.size and level <= until:
        out = evaluate(level, todo)
        i0 = out[:, 0] + out[:, 1]
        var_t[todo] = out[:, 0]
        var_n[todo] = out[:, 1]
        lev[todo] = level
        if level > START_LEVEL:
            scale = np.where(i0 > 0, i0, 1.0)
            # relative errors in nm are half those of the variance
            e1 = 0.5 * np.abs(i0 - previous[todo]) / scale
            est[todo] = e1
            keep = e1 > rtol
            if level > START_LEVEL + 1:
                # Past the first accepted level, R(f) has features the coarse rules miss (few
                # discrete layers): two successive orders can then agree by chance, so two
                # successive differences must both be small.
                keep |= previous_diff[todo] > rtol
            previous_diff[todo] = e1
        else:
            keep = np.ones(todo.size, dtype=bool)
        if level >= MAX_LEVEL:
            todo = todo[:0]
            break
        previous[todo] = i0
        todo = todo[keep]
        level += 1
    st.todo, st.level = todo, level
    return st


class Pool:
    """The profiles of the chunks done that are still refined past level START_LEVEL + 1: their
    tables (copied out of their chunk, one slot each) and, per asterism, where their refinement
    stands. ``flush`` refines them all together, asterism by asterism, in full lane blocks."""

    def __init__(self, capacity: int, n_table: int, n_asterisms: int, evaluate: Any,
                 store: Any, rtol: float) -> None:
        self.capacity = capacity
        self.tables = Tables.holding(capacity, n_table)
        self.jt = np.empty(capacity)
        self.used = 0
        self.evaluate = evaluate  # (asterism index, level, tables, slots, jt) -> sums
        self.store = store  # (asterism index, rows of the call, refinement)
        self.rtol = rtol
        self.waiting: list[list[tuple[NDArray[np.int64], NDArray[np.int64], Refinement]]] = [
            [] for _ in range(n_asterisms)]

    def add(self, tables: Tables, jt: NDArray[np.float64], rows: NDArray[np.int64],
            states: list[Refinement]) -> bool:
        """Take a chunk's profiles still to refine (``states[ia].todo``, chunk rows; ``rows``
        the call's rows of the chunk); False when they are more than the pool holds."""
        pending = np.unique(np.concatenate([st.todo for st in states]))
        if pending.size > self.capacity:
            return False
        if self.used + pending.size > self.capacity:
            self.flush()
        s0, s1 = self.used, self.used + pending.size
        b, lane = np.divmod(pending, tables.lanes)
        kernels.gather_lanes(tables.re, tables.im, b, lane,
                             self.tables.re[s0:s1], self.tables.im[s0:s1])
        self.jt[s0:s1] = jt[pending]
        slot = np.empty(rows.size, dtype=np.int64)
        slot[pending] = np.arange(s0, s1)
        for ia, st in enumerate(states):
            if st.todo.size:
                self.waiting[ia].append((rows[st.todo], slot[st.todo], st.take(st.todo)))
        self.used = s1
        return True

    def flush(self) -> None:
        for ia, parts in enumerate(self.waiting):
            if not parts:
                continue
            rows = np.concatenate([r for r, _, _ in parts])
            slots = np.concatenate([q for _, q, _ in parts])
            sts = [st for _, _, st in parts]
            st = Refinement(
                np.concatenate([x.var_t for x in sts]), np.concatenate([x.var_n for x in sts]),
                np.concatenate([x.est for x in sts]), np.concatenate([x.lev for x in sts]),
                np.concatenate([x.previous for x in sts]),
                np.concatenate([x.previous_diff for x in sts]),
                np.arange(rows.size), sts[0].level)

            def evaluate(level: int, todo: NDArray[np.int64], ia: int = ia,
                         slots: NDArray[np.int64] = slots) -> NDArray[np.float64]:
                return self.evaluate(ia, level, self.tables, slots[todo], self.jt)

            self.store(ia, rows, refine(evaluate, st, self.rtol))
        self.waiting = [[] for _ in self.waiting]
        self.used = 0

    def release(self) -> None:
        self.tables.release()
