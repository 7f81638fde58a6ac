"""Scaling of tomographic error with asterism diameter (Farley et al. 2019, §4.1, Fig. 4).

The error variance of each profile is fitted with

    σ²(Θ) = α Θ^β + σ0²      (nm², Θ in arcmin)

where σ0² is the Θ = 0 value (the propagated-noise floor: with every guide star on axis the
tomography itself is exact) and α Θ^β the anisoplanatic growth (β = 5/3 for the angular
anisoplanatism of a single layer, Fried 1982, JOSA 72, 52). The fit is least squares in nm² with
``scipy.optimize.curve_fit`` under α, σ0² ≥ 0 and 0 ≤ β ≤ 6; a fit *fails* (``flag``) when its
largest fractional residual exceeds :data:`RESIDUAL_THRESHOLD`.

**The paper's way** (:func:`paper_scaling_fit`, Farley et al. 2019, §4.1): the same model with σ0²
*the value at Θ = 0* (not a free parameter: all guide stars on axis, only the propagated noise
is left) and α, β fitted by least squares in nm² over the asterism range of interest. The fit's
quality is the largest |σ²_data − σ²_model| over that range as a fraction of σ²_data at its
widest Θ: a small error variance near Θ = 0 does not blow up the figure as a pointwise fractional
residual does. The model *fails* where that figure exceeds :data:`FIT_TOLERANCE`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import OptimizeWarning, curve_fit

from tomoscope.analysis._engine import Evaluator, engine_evaluator
from tomoscope.fourier import SystemConfig
from tomoscope.serialize import to_json

DEFAULT_DIAMETERS_ARCMIN = np.linspace(0.0, 4.0, 17)
RESIDUAL_THRESHOLD = 0.05
"""Largest |fractional residual| of σ² (5 %) for which the power-law model is said to fit."""
BETA_BOUNDS = (0.0, 6.0)
FIT_TOLERANCE = 0.05
"""Largest |σ²_data − σ²_model| over the fitted range, as a fraction of σ²_data at its widest Θ,
for which α Θ^β + σ0² is said to describe a profile."""


def variance_nm2(diameters_arcmin: ArrayLike, alpha: ArrayLike, beta: ArrayLike,
                 sigma0_nm2: ArrayLike) -> NDArray[np.float64]:
    """The scaling model σ²(Θ) = α Θ^β + σ0² in nm², Θ in arcmin.

    Scalar parameters give one curve, shape (n,); parameters per profile, shape (P,), give
    (P, n). Both fits use it, and their models' curves.
    """
    t = np.asarray(diameters_arcmin, dtype=float)
    a, b, s = (np.asarray(x, dtype=float) for x in (alpha, beta, sigma0_nm2))
    if a.ndim:
        a, b, s = a[:, None], b[:, None], s[:, None]
    return np.asarray(a * t ** b + s)


@dataclass
class ScalingFit:
    """Fits for P profiles: ``alpha`` (nm² arcmin^-β), ``beta``, ``sigma0_nm`` (√σ0²), each (P,);
    ``residual`` (P, n_Θ) = (σ²_data − σ²_model) / σ²_data; ``max_abs_residual`` (P,); ``flag``
    (P,) True where the model does not fit (or the optimiser failed)."""

    diameters_arcmin: NDArray[np.float64]
    errors_nm: NDArray[np.float64]
    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    sigma0_nm: NDArray[np.float64]
    residual: NDArray[np.float64]
    max_abs_residual: NDArray[np.float64]
    flag: NDArray[np.bool_]
    threshold: float

    def model_nm(self, diameters_arcmin: ArrayLike) -> NDArray[np.float64]:
        """Fitted error √(α Θ^β + σ0²) in nm, shape (P, n)."""
        return np.sqrt(variance_nm2(diameters_arcmin, self.alpha, self.beta, self.sigma0_nm ** 2))

    def to_dict(self) -> dict[str, Any]:
        return to_json({k: getattr(self, k) for k in (
            "diameters_arcmin", "errors_nm", "alpha", "beta", "sigma0_nm", "residual",
            "max_abs_residual", "flag", "threshold")})


def fit_scaling(
    diameters_arcmin: ArrayLike,
    errors_nm: ArrayLike,
    threshold: float = RESIDUAL_THRESHOLD,
) -> ScalingFit:
    """Fit σ² = α Θ^β + σ0² to errors (nm) at several diameters, profile by profile.

    Parameters
    ----------
    diameters_arcmin : (n,) asterism diameters Θ ≥ 0, at least 3 distinct.
    errors_nm : (n,) or (P, n) errors in nm at those diameters.
    threshold : largest |fractional residual| of σ² for which the fit counts as good.
    """
    t = np.asarray(diameters_arcmin, dtype=float).ravel()
    e = np.atleast_2d(np.asarray(errors_nm, dtype=float))
    if e.shape[1] != t.size:
        raise ValueError(f"errors_nm: {e.shape[1]} columns for {t.size} diameters")
    if np.unique(t).size < 3:
        raise ValueError("diameters_arcmin: need at least 3 distinct diameters for 3 parameters")
    if np.any(t < 0) or not np.all(np.isfinite(t)):
        raise ValueError("diameters_arcmin: must be finite and >= 0")
    if not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise ValueError("errors_nm: must be finite and > 0")
    var = e**2
    p = e.shape[0]
    alpha, beta, s0 = np.full(p, np.nan), np.full(p, np.nan), np.full(p, np.nan)
    ok = np.ones(p, dtype=bool)
    tmax = t.max()
    for i in range(p):
        v = var[i]
        floor0 = float(v[np.argmin(t)])
        a0 = max((float(v.max()) - floor0) / tmax ** (5.0 / 3.0), 1e-12 * float(v.max()))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OptimizeWarning)
                popt, _ = curve_fit(
                    variance_nm2, t, v, p0=(a0, 5.0 / 3.0, min(floor0, float(v.min()))),
                    bounds=([0.0, BETA_BOUNDS[0], 0.0], [np.inf, BETA_BOUNDS[1], np.inf]),
                    x_scale=(a0, 1.0, max(float(v.min()), 1e-12)), maxfev=10_000,
                )
        except (RuntimeError, ValueError):
            ok[i] = False
            continue
        alpha[i], beta[i], s0[i] = popt
    model = variance_nm2(t, alpha, beta, s0)
    resid = (var - model) / var
    max_res = np.max(np.abs(resid), axis=1)
    flag = ~ok | ~(max_res <= threshold)
    return ScalingFit(t, e, alpha, beta, np.sqrt(s0), resid, max_res, flag, float(threshold))


def asterism_scaling(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    system: SystemConfig | None = None,
    diameters_arcmin: ArrayLike = DEFAULT_DIAMETERS_ARCMIN,
    evaluate: Evaluator | None = None,
    threshold: float = RESIDUAL_THRESHOLD,
) -> ScalingFit:
    """Errors of the chosen profiles at finely sampled diameters (one engine call) and their fit.

    ``cn2dh`` (P, L) on the shared grid ``heights_m`` (L,); ``evaluate`` defaults to the Fourier
    engine for ``system`` (total error).
    """
    h = np.asarray(heights_m, dtype=float)
    j = np.atleast_2d(np.asarray(cn2dh, dtype=float))
    t = np.asarray(diameters_arcmin, dtype=float).ravel()
    ev = evaluate or engine_evaluator(system)
    return fit_scaling(t, ev(h, j, t), threshold)


@dataclass
class PaperScalingFit:
    """σ²(Θ) = α Θ^β + σ0² with σ0² = σ²(0), α and β fitted in nm² over ``fit_range_arcmin``.

    Arrays are (P,) per profile; ``misfit`` is the largest |σ²_data − σ²_model| over the range as
    a fraction of σ²_data at its widest Θ; ``fails`` where it exceeds ``tolerance``.
    """

    diameters_arcmin: NDArray[np.float64]
    errors_nm: NDArray[np.float64]
    fit_range_arcmin: tuple[float, float]
    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    sigma0_nm2: NDArray[np.float64]
    misfit: NDArray[np.float64]
    fails: NDArray[np.bool_]
    tolerance: float

    def model_nm(self, diameters_arcmin: ArrayLike) -> NDArray[np.float64]:
        return np.sqrt(variance_nm2(diameters_arcmin, self.alpha, self.beta, self.sigma0_nm2))

    def to_dict(self) -> dict[str, Any]:
        return to_json({
            "diameters_arcmin": self.diameters_arcmin, "fit_range_arcmin": self.fit_range_arcmin,
            "alpha": self.alpha, "beta": self.beta, "sigma0_nm2": self.sigma0_nm2,
            "misfit": self.misfit, "fails": self.fails, "tolerance": self.tolerance,
            "model_nm": self.model_nm(self.diameters_arcmin),
        })


def paper_scaling_fit(
    diameters_arcmin: ArrayLike,
    errors_nm: ArrayLike,
    fit_range_arcmin: tuple[float, float] = (0.0, 4.0),
    tolerance: float = FIT_TOLERANCE,
) -> PaperScalingFit:
    """Fit each row of ``errors_nm`` (P, n) at ``diameters_arcmin`` (n,), which must hold Θ = 0."""
    t = np.asarray(diameters_arcmin, dtype=float).ravel()
    e = np.atleast_2d(np.asarray(errors_nm, dtype=float))
    if e.shape[1] != t.size:
        raise ValueError(f"errors_nm: {e.shape[1]} columns for {t.size} diameters")
    zero = np.flatnonzero(t == 0)
    if zero.size == 0:
        raise ValueError("diameters_arcmin: must include Θ = 0 (σ0² is the value there)")
    lo, hi = float(fit_range_arcmin[0]), float(fit_range_arcmin[1])
    sel = (t > 0) & (t >= lo) & (t <= hi)
    if np.count_nonzero(sel) < 2:
        raise ValueError("fit_range_arcmin: needs at least two diameters > 0 inside it")
    var = e**2
    p = e.shape[0]
    s0 = var[:, zero[0]].copy()
    alpha, beta = np.full(p, np.nan), np.full(p, np.nan)
    ts = t[sel]
    for i in range(p):
        y = var[i, sel] - s0[i]
        if not np.all(np.isfinite(y)):
            continue
        top = max(float(np.max(np.abs(y))), 1e-30)
        a0 = max(float(y[-1]), 1e-6 * top) / ts[-1] ** (5.0 / 3.0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OptimizeWarning)
                popt, _ = curve_fit(lambda x, a, b: variance_nm2(x, a, b, 0.0), ts, y,
                                    p0=(a0, 5.0 / 3.0), bounds=([0.0, 0.0], [np.inf, 6.0]),
                                    x_scale=(a0, 1.0), maxfev=10_000)
        except (RuntimeError, ValueError):
            continue
        alpha[i], beta[i] = popt
    model = variance_nm2(ts, alpha, beta, s0)
    scale = var[:, sel][:, -1]
    misfit = np.max(np.abs(var[:, sel] - model), axis=1) / scale
    fails = ~(misfit <= tolerance)
    return PaperScalingFit(t, e, (lo, hi), alpha, beta, s0, misfit, fails, float(tolerance))
