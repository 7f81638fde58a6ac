"""How analyses that need new tomographic errors obtain them.

An *evaluator* maps ``(heights_m (L,), cn2dh (..., L), asterisms_arcmin (A,))`` to errors in nm
of shape ``cn2dh.shape[:-1] + (A,)``. The default one calls the Fourier engine for a system;
callers may pass any other (a cached table, another model).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier import SystemConfig, tomographic_error

Evaluator = Callable[[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
                     NDArray[np.float64]]

ERROR_KINDS = ("total", "tomography", "noise")


def engine_evaluator(system: SystemConfig | None = None, kind: str = "total",
                     rtol: float | None = None) -> Evaluator:
    """Evaluator calling :func:`tomoscope.fourier.tomographic_error` for ``system``.

    ``kind`` chooses the total error, its tomography part or its propagated-noise part;
    ``rtol`` is the engine's accuracy target (``None``: the engine's default).
    """
    if kind not in ERROR_KINDS:
        raise ValueError(f"kind: must be one of {', '.join(ERROR_KINDS)}, got {kind!r}")

    def evaluate(heights_m: NDArray[np.float64], cn2dh: NDArray[np.float64],
                 asterisms_arcmin: NDArray[np.float64]) -> NDArray[np.float64]:
        if rtol is None:
            res = tomographic_error(heights_m, cn2dh, system, asterisms_arcmin)
        else:
            res = tomographic_error(heights_m, cn2dh, system, asterisms_arcmin, rtol=rtol)
        return np.asarray(getattr(res, f"{kind}_nm"), dtype=float)

    return evaluate
