"""Integrated parameters of Cn²(h) profiles.

Every function takes arrays with the layers on the last axis, so a whole database of profiles
(shape ``(n_profiles, n_layers)``) is one call. SI units: altitudes in metres above the telescope,
integrated strengths ``cn2dh`` (J = Cn² dh) in m^(1/3), wavelengths in metres, angles in radians
unless a name says otherwise. Formulas from Roddier (1981, Prog. Optics 19, 281) as used by
Farley et al. (2019, MNRAS 488, 213); see docs/design.md#units.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

ARCSEC = np.pi / (180.0 * 3600.0)
"""One arcsecond in radians."""
ARCMIN = np.pi / (180.0 * 60.0)
"""One arcminute in radians."""
WAVELENGTH_REF_M = 500e-9
"""Reference wavelength of the integrated parameters (500 nm)."""

_R0_COEF = 0.423
_THETA0_COEF = 2.91


def _airmass(zenith_deg: float) -> float:
    if not 0.0 <= zenith_deg < 90.0:
        raise ValueError(f"zenith_deg must be in [0, 90), got {zenith_deg}")
    return 1.0 / np.cos(np.deg2rad(zenith_deg))


def r0_from_cn2dh(
    cn2dh: ArrayLike, wavelength_m: float = WAVELENGTH_REF_M, zenith_deg: float = 0.0
) -> NDArray[np.float64]:
    """Fried parameter r0 = (0.423 k² sec γ Σ J)^(-3/5) in metres.

    Parameters
    ----------
    cn2dh : array (..., n_layers)
        Integrated strengths J in m^(1/3).
    wavelength_m : float
        Wavelength of r0 (default 500 nm).
    zenith_deg : float
        Zenith angle γ in degrees.
    """
    j = np.asarray(cn2dh, dtype=float)
    k = 2.0 * np.pi / wavelength_m
    with np.errstate(divide="ignore"):
        return np.asarray((_R0_COEF * k**2 * _airmass(zenith_deg) * j.sum(axis=-1)) ** (-3.0 / 5.0))


def cn2dh_total_from_r0(
    r0_m: ArrayLike, wavelength_m: float = WAVELENGTH_REF_M, zenith_deg: float = 0.0
) -> NDArray[np.float64]:
    """Inverse of :func:`r0_from_cn2dh`: Σ J in m^(1/3) for a Fried parameter r0 (metres)."""
    r0 = np.asarray(r0_m, dtype=float)
    k = 2.0 * np.pi / wavelength_m
    return np.asarray(r0 ** (-5.0 / 3.0) / (_R0_COEF * k**2 * _airmass(zenith_deg)))


def cn2dh_from_fractions(
    fractions: ArrayLike, r0_m: ArrayLike, wavelength_m: float = WAVELENGTH_REF_M
) -> NDArray[np.float64]:
    """Layer strengths J (m^(1/3)) from relative weights (any positive scale) and r0 at zenith."""
    w = np.asarray(fractions, dtype=float)
    total = w.sum(axis=-1, keepdims=True)
    jtot = cn2dh_total_from_r0(r0_m, wavelength_m)
    return np.asarray(w / total * np.asarray(jtot)[..., None])


def seeing_arcsec(r0_m: ArrayLike, wavelength_m: float = WAVELENGTH_REF_M) -> NDArray[np.float64]:
    """Seeing FWHM 0.98 λ / r0 in arcsec (r0 at the same wavelength)."""
    return np.asarray(0.98 * wavelength_m / np.asarray(r0_m, dtype=float) / ARCSEC)


def r0_from_seeing(
    seeing: ArrayLike, wavelength_m: float = WAVELENGTH_REF_M
) -> NDArray[np.float64]:
    """Fried parameter (m) of a seeing FWHM in arcsec: inverse of :func:`seeing_arcsec`."""
    return np.asarray(0.98 * wavelength_m / (np.asarray(seeing, dtype=float) * ARCSEC))


def _five_thirds_mean(cn2dh: ArrayLike, x: ArrayLike) -> NDArray[np.float64]:
    """(Σ J x^(5/3) / Σ J)^(3/5) over the last axis: the turbulence-weighted mean of x that the
    integrated parameters use (altitudes for h̄, wind speeds for v̄)."""
    j = np.asarray(cn2dh, dtype=float)
    v = np.asarray(x, dtype=float)
    return np.asarray(((j * v ** (5.0 / 3.0)).sum(axis=-1) / j.sum(axis=-1)) ** (3.0 / 5.0))


def mean_height_m(cn2dh: ArrayLike, heights_m: ArrayLike) -> NDArray[np.float64]:
    """Mean effective turbulence height h̄ = (Σ J h^(5/3) / Σ J)^(3/5) in metres."""
    return _five_thirds_mean(cn2dh, heights_m)


def theta0_rad(
    cn2dh: ArrayLike,
    heights_m: ArrayLike,
    wavelength_m: float = WAVELENGTH_REF_M,
    zenith_deg: float = 0.0,
) -> NDArray[np.float64]:
    """Isoplanatic angle θ0 = (2.91 k² sec^(8/3) γ Σ J h^(5/3))^(-3/5) in radians.

    At zenith this equals 0.314 r0 / h̄ (Fried 1982, JOSA 72, 52).
    """
    j = np.asarray(cn2dh, dtype=float)
    h = np.asarray(heights_m, dtype=float)
    k = 2.0 * np.pi / wavelength_m
    moment = (j * h ** (5.0 / 3.0)).sum(axis=-1)
    with np.errstate(divide="ignore"):
        return np.asarray(
            (_THETA0_COEF * k**2 * _airmass(zenith_deg) ** (8.0 / 3.0) * moment) ** (-3.0 / 5.0)
        )


def theta0_arcsec(
    cn2dh: ArrayLike,
    heights_m: ArrayLike,
    wavelength_m: float = WAVELENGTH_REF_M,
    zenith_deg: float = 0.0,
) -> NDArray[np.float64]:
    """Isoplanatic angle in arcsec (see :func:`theta0_rad`)."""
    return theta0_rad(cn2dh, heights_m, wavelength_m, zenith_deg) / ARCSEC


def ground_fraction(
    cn2dh: ArrayLike, heights_m: ArrayLike, below_m: float = 1000.0
) -> NDArray[np.float64]:
    """Share of Σ J in layers strictly below ``below_m`` metres (default 1 km)."""
    j = np.asarray(cn2dh, dtype=float)
    h = np.asarray(heights_m, dtype=float)
    return np.asarray((j * (h < below_m)).sum(axis=-1) / j.sum(axis=-1))


def mean_wind_m_s(cn2dh: ArrayLike, wind_speed_m_s: ArrayLike) -> NDArray[np.float64]:
    """Turbulence-weighted wind speed v̄ = (Σ J v^(5/3) / Σ J)^(3/5) in m/s (Roddier 1981)."""
    return _five_thirds_mean(cn2dh, wind_speed_m_s)


def tau0_s(
    cn2dh: ArrayLike, wind_speed_m_s: ArrayLike, wavelength_m: float = WAVELENGTH_REF_M
) -> NDArray[np.float64]:
    """Coherence time τ0 = 0.314 r0 / v̄ in seconds."""
    return np.asarray(
        0.314 * r0_from_cn2dh(cn2dh, wavelength_m) / mean_wind_m_s(cn2dh, wind_speed_m_s)
    )


def at_zenith_angle(
    heights_m: ArrayLike, cn2dh: ArrayLike, zenith_deg: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Profile seen along a line of sight at zenith angle γ.

    Distances along the line of sight are h sec γ and the integrated strengths J sec γ
    (the path through each slab lengthens by sec γ).
    """
    x = _airmass(zenith_deg)
    return np.asarray(heights_m, dtype=float) * x, np.asarray(cn2dh, dtype=float) * x


@dataclass(frozen=True)
class Profile:
    """One or many Cn²(h) profiles on a shared altitude grid.

    Attributes
    ----------
    heights_m : (n_layers,) altitudes above the telescope, strictly increasing, >= 0.
    cn2dh : (..., n_layers) integrated strengths J in m^(1/3), >= 0, positive sum.
    wind_speed_m_s : optional, same shape as ``cn2dh``.
    """

    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    wind_speed_m_s: NDArray[np.float64] | None = field(default=None)

    def __post_init__(self) -> None:
        h = np.asarray(self.heights_m, dtype=float)
        j = np.asarray(self.cn2dh, dtype=float)
        validate_layers(h, j)
        object.__setattr__(self, "heights_m", h)
        object.__setattr__(self, "cn2dh", j)
        if self.wind_speed_m_s is not None:
            v = np.asarray(self.wind_speed_m_s, dtype=float)
            if v.shape[-1] != h.shape[-1]:
                raise ValueError("wind_speed_m_s: needs one value per layer")
            object.__setattr__(self, "wind_speed_m_s", v)

    @classmethod
    def from_fractions(
        cls, heights_m: ArrayLike, fractions: ArrayLike, r0_m: ArrayLike, **kw: object
    ) -> Profile:
        return cls(np.asarray(heights_m, float), cn2dh_from_fractions(fractions, r0_m), **kw)  # type: ignore[arg-type]

    @property
    def r0_m(self) -> NDArray[np.float64]:
        return r0_from_cn2dh(self.cn2dh)

    @property
    def theta0_arcsec(self) -> NDArray[np.float64]:
        return theta0_arcsec(self.cn2dh, self.heights_m)

    @property
    def heff_m(self) -> NDArray[np.float64]:
        return mean_height_m(self.cn2dh, self.heights_m)

    @property
    def gl_fraction(self) -> NDArray[np.float64]:
        return ground_fraction(self.cn2dh, self.heights_m)


def validate_layers(heights_m: NDArray[np.float64], cn2dh: NDArray[np.float64]) -> None:
    """Raise ``ValueError`` naming the field when a profile is not physical.

    Altitudes: 1-D, finite, >= 0, strictly increasing (no duplicates). Strengths: finite, >= 0,
    one per altitude, positive total in every profile.
    """
    if heights_m.ndim != 1 or heights_m.size == 0:
        raise ValueError("heights_m: must be a non-empty list of altitudes")
    if not np.all(np.isfinite(heights_m)):
        raise ValueError("heights_m: contains NaN or infinite values")
    if np.any(heights_m < 0):
        raise ValueError("heights_m: altitudes must be >= 0 m")
    if np.any(np.diff(heights_m) <= 0):
        raise ValueError("heights_m: altitudes must be strictly increasing (unsorted or duplicate)")
    if cn2dh.ndim == 0 or cn2dh.shape[-1] != heights_m.shape[0]:
        raise ValueError(
            f"cn2dh: has {cn2dh.shape[-1] if cn2dh.ndim else 0} layers, heights_m has "
            f"{heights_m.shape[0]}"
        )
    if not np.all(np.isfinite(cn2dh)):
        raise ValueError("cn2dh: contains NaN or infinite values")
    if np.any(cn2dh < 0):
        raise ValueError("cn2dh: Cn2 dh must be >= 0")
    if np.any(cn2dh.sum(axis=-1) <= 0):
        raise ValueError("cn2dh: total turbulence is zero")
