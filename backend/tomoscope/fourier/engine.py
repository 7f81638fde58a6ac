"""Public entry point of the Fourier engine (implementation in progress)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.fourier.system import SystemConfig

ENGINE_VERSION = "0.1.0"


@dataclass
class EngineResult:
    """Errors in nm at the science wavelength, shape ``cn2dh.shape[:-1] + (n_asterisms,)``."""

    asterisms_arcmin: NDArray[np.float64]
    total_nm: NDArray[np.float64]
    tomography_nm: NDArray[np.float64]
    noise_nm: NDArray[np.float64]
    rel_error_estimate: NDArray[np.float64]


def tomographic_error(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    system: SystemConfig | None = None,
    asterisms_arcmin: ArrayLike | None = None,
    *,
    rtol: float = 2e-3,
) -> EngineResult:
    """On-axis MMSE tomographic error of one or many profiles on a shared altitude grid."""
    raise NotImplementedError
