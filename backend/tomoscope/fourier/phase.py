"""The phase table cos, sin(2π h'_l u_i) of an altitude grid, kept between calls."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tomoscope.cache import MemoryCache
from tomoscope.fourier import kernels

PHASE_CACHE_BYTES = 128 * 1024 * 1024
PHASE_ROUND = 1024
"""Table samples the phase table is made in multiples of (about 0.75′ on the default grid)."""
PHASES = MemoryCache(PHASE_CACHE_BYTES)


def phase_table(
    hs: NDArray[np.float64], du: float, n_table: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """cos and sin of 2π h'_l u_i, (layers × table): χ = J @ cos + i J @ sin for any profile.

    It depends only on the altitude grid, so it is kept for the next call (one profile at a
    time through the API costs mostly this otherwise). It is made PHASE_ROUND samples at a time
    and a call gets the first n_table columns: the samples are the same whatever the length, so
    nearby asterism diameters (a slider's successive positions) share one table.
    """
    n_made = PHASE_ROUND * -(-n_table // PHASE_ROUND)

    def make() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        u_tab = (np.arange(n_made) - float(kernels.TABLE_GUARD)) * du
        phase = 2.0 * np.pi * np.outer(hs, u_tab)
        return np.cos(phase), np.sin(phase)

    key = (np.ascontiguousarray(hs).tobytes(), du, n_made)
    cos_t, sin_t = PHASES.get_or_compute(key, make)
    return cos_t[:, :n_table], sin_t[:, :n_table]
