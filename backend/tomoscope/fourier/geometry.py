"""Line-of-sight geometry: zenith scaling and the LGS cone by stretched altitudes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier.system import SystemConfig


@dataclass(frozen=True)
class LayerGeometry:
    """Layers as seen along the line of sight of a system.

    ``stretched_m`` are the altitudes h' = h / (1 − h/H) of the sensed layers (h and H along the
    line of sight): a layer at h seen from a source at range H is the footprint of a cone, which
    in the Fourier domain scales its frequencies like a layer at h'. This is TipTop/P3's model
    (Neichel et al. 2009; Tiptop, Neichel et al. 2020). Layers at h ≥ H are not sensed: they
    contribute their whole PSD to the residual. For natural guide stars (H = ∞) h' = h.
    """

    airmass: float
    heights_los_m: NDArray[np.float64]  # (L,) h sec γ
    sensed: NDArray[np.bool_]  # (L,)
    stretched_m: NDArray[np.float64]  # (L,) h' for sensed layers, 0 for the others


def layer_geometry(heights_m: NDArray[np.float64], system: SystemConfig) -> LayerGeometry:
    x = system.airmass
    h = np.asarray(heights_m, dtype=float) * x
    H = system.lgs_range_m
    if H is None:
        sensed = np.ones(h.shape, dtype=bool)
        stretched = h.copy()
    else:
        sensed = h < H
        stretched = np.where(sensed, h / (1.0 - np.where(sensed, h, 0.0) / H), 0.0)
    return LayerGeometry(airmass=x, heights_los_m=h, sensed=sensed, stretched_m=stretched)
