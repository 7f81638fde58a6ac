"""Sizes the engine works in: the χ table's spacing and length, and the profiles per chunk and
in the refinement pool. Every size the engine allocates by, and that its plan
(:mod:`tomoscope.fourier.plan`) estimates from, is set here.
"""

from __future__ import annotations

import numpy as np

from tomoscope.fourier import kernels
from tomoscope.fourier.system import ARCMIN

POINTS_PER_PERIOD = 96
"""Table samples per period of the fastest term of χ(u) (the highest stretched altitude)."""
PROFILE_CHUNK = 1024
"""Most profiles in one chunk: the χ tables, and the refinement, are made chunk by chunk."""
CHUNK_TABLE_BYTES = 168 * 1024 * 1024
"""Budget of one chunk's χ tables: a chunk holds PROFILE_CHUNK profiles, fewer when the table is
long (wide asterisms, high layers: up to 7.7′ on the default database's altitudes 1024, 768 at
10′)."""
TABLE_PEAK_BYTES = 16
"""Bytes per table sample and profile of a chunk's tables: re and im."""
POOL_ROWS = 512
POOL_BYTES = 48 * 1024 * 1024
"""Profiles refined past level START_LEVEL + 1, at most, whose tables wait (copied out of their
chunk, one row each, within POOL_BYTES) to be refined together with those of the next chunks:
a chunk refines a few of its profiles at each asterism (7-8 of 1024 on the percentile track),
which in blocks of eight lanes, each with its own gather, cost 4-7 × as much per node as a full
block of 64."""


def chunk_rows(n_table: int) -> int:
    """Profiles per chunk for a χ table of ``n_table`` samples: its tables stay within
    CHUNK_TABLE_BYTES. An even number of lane blocks (two threads share them evenly: an odd
    count left one idle for a block, 8 % of the time at 11 blocks), one block at the least."""
    rows = CHUNK_TABLE_BYTES // (TABLE_PEAK_BYTES * max(int(n_table), 1))
    pair = 2 * kernels.PROFILE_LANES
    if rows >= PROFILE_CHUNK:
        return PROFILE_CHUNK
    return int(max(kernels.PROFILE_LANES, rows // pair * pair))


def table_spacing(h_stretched_max: float, asterism_max_arcmin: float, cutoff: float,
                   reach: float | None = None) -> tuple[float, int]:
    """Spacing and length of the χ table.

    The spacing resolves the fastest term of χ, exp(2iπ h'_max u), with POINTS_PER_PERIOD
    samples; h'_max is rounded up to a multiple of 5 km so that databases on similar grids share
    cached interpolation plans. u = f·v reaches at most fc ``reach`` (:func:`table_reach`),
    and in any case √2 fc |α_k ± α_k'| ≤ √2 fc Θ.
    """
    hq = 5000.0 * np.ceil(max(h_stretched_max, 1.0) / 5000.0)
    du = 1.0 / (hq * POINTS_PER_PERIOD)
    u_max = (np.sqrt(2.0) * cutoff * asterism_max_arcmin * ARCMIN if reach is None
             else cutoff * reach)
    n_table = int(np.ceil(u_max / du)) + 2 * kernels.TABLE_GUARD + 2
    return du, n_table


def pool_rows(n_table: int) -> int:
    """Profiles the refinement pool holds for a χ table of ``n_table`` samples: POOL_ROWS
    within POOL_BYTES, or none when fewer than two full lane blocks would fit (each chunk then
    refines its own profiles)."""
    rows = min(POOL_ROWS, POOL_BYTES // (TABLE_PEAK_BYTES * max(int(n_table), 1)))
    return int(rows) if rows >= 2 * kernels.PROFILE_LANES else 0
