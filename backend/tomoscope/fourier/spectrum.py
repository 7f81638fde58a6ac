"""Spectral building blocks of the Fourier model: turbulence PSD, piston filter, SH response.

References: von Kármán spectrum with the constant of Conan (2000, PhD thesis) /
Rigaut et al. (1998, SPIE 3353); piston filter of an unobstructed circular aperture
(Sasiela 1994); Shack-Hartmann response as in Neichel, Fusco & Conan (2009, JOSA A 26, 219).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import gamma, j1

VK_CONSTANT = float(
    (24.0 * gamma(6.0 / 5.0) / 5.0) ** (5.0 / 6.0)
    * gamma(11.0 / 6.0) ** 2
    / (2.0 * np.pi ** (11.0 / 3.0))
)
"""0.022896...: Φ(f) = VK_CONSTANT r0^(-5/3) (f² + 1/L0²)^(-11/6), docs/design.md's '0.023'."""
R0_COEF = 0.423
"""r0^(-5/3) = 0.423 k² Σ J (Fried parameter of a set of layers)."""


def von_karman_unit_psd(
    f2: ArrayLike, wavelength_m: float, outer_scale_m: float
) -> NDArray[np.float64]:
    """Phase PSD (rad² m²) per unit of integrated strength J (m^(1/3)) at wavelength λ.

    Φ_l(f) = J_l · von_karman_unit_psd(|f|²): 0.0229 · 0.423 k² J (|f|² + 1/L0²)^(-11/6).
    """
    k = 2.0 * np.pi / wavelength_m
    f2 = np.asarray(f2, dtype=float)
    return np.asarray(VK_CONSTANT * R0_COEF * k**2 * (f2 + 1.0 / outer_scale_m**2) ** (-11.0 / 6.0))


def piston_filter(f: ArrayLike, diameter_m: float) -> NDArray[np.float64]:
    """1 − [2 J1(π D f)/(π D f)]²: removes the aperture-averaged piston (0 at f = 0)."""
    x = np.pi * diameter_m * np.asarray(f, dtype=float)
    out = np.zeros_like(x)
    small = np.abs(x) < 1e-3
    xs = x[small]
    # series of 1 - (2 J1(x)/x)^2 = x²/4 - 5x⁴/192 + ...: avoids cancellation near 0
    out[small] = xs**2 / 4.0 - 5.0 * xs**4 / 192.0
    xl = x[~small]
    out[~small] = 1.0 - (2.0 * j1(xl) / xl) ** 2
    return out


def sh_response2(fx: ArrayLike, fy: ArrayLike, subaperture_m: float) -> NDArray[np.float64]:
    """|m(f)|² of the Shack-Hartmann operator m = 2iπ|f| sinc(d fx) sinc(d fy)."""
    fx = np.asarray(fx, dtype=float)
    fy = np.asarray(fy, dtype=float)
    return np.asarray(
        4.0
        * np.pi**2
        * (fx**2 + fy**2)
        * np.sinc(subaperture_m * fx) ** 2
        * np.sinc(subaperture_m * fy) ** 2
    )
