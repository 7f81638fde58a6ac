"""Which altitudes cost a profile its tomographic error, and the paper's scaling fit.

**Layer groups.** The error of one profile is evaluated with each altitude group removed and with
that group alone. The *cost* of a group is σ²(full) − σ²(without the group), in nm²: the error
variance that group's turbulence adds, given the rest (the reconstructor's prior follows the
profile, so it is the error the system would have if that turbulence were not there). Costs do
not add up to σ²(full) in general: tomography couples the layers (two layers each reconstructed
perfectly alone are not reconstructed perfectly together).

Limits exact without noise (docs/design.md#exact-limits): a single layer has no tomographic
error, so a group holding all the turbulence but one layer leaves zero error when removed, and a
profile with nothing left has zero error (it is not evaluated).

**Scaling fit, the paper's way** (Farley et al. 2019, §4.1): σ²(Θ) = α Θ^β + σ0² in nm², with σ0²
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

from tomoscope.analysis._engine import Evaluator
from tomoscope.analysis._serialize import to_json
from tomoscope.analysis.scaling import variance_nm2

DEFAULT_GROUPS_M: tuple[tuple[float, float], ...] = (
    (0.0, 1000.0), (1000.0, 4000.0), (4000.0, 8000.0), (8000.0, 14000.0), (14000.0, np.inf),
)
"""Altitude groups [lo, hi) in m: the ground layer (< 1 km, the ground fraction's limit), then
the free atmosphere in four bands after the generator's layer windows (docs/generator.md)."""

FIT_TOLERANCE = 0.05
"""Largest |σ²_data − σ²_model| over the fitted range, as a fraction of σ²_data at its widest Θ,
for which α Θ^β + σ0² is said to describe a profile."""


def _label(lo: float, hi: float) -> str:
    if not np.isfinite(hi):
        return f"≥ {lo / 1000:g} km"
    return f"{lo / 1000:g}–{hi / 1000:g} km"


@dataclass
class LayerGroupCosts:
    """Errors of one profile with each altitude group removed and alone (nm, per asterism)."""

    asterisms_arcmin: NDArray[np.float64]
    groups_m: list[tuple[float, float]]
    labels: list[str]
    cn2_share: NDArray[np.float64]
    full_nm: NDArray[np.float64]
    without_nm: NDArray[np.float64]
    alone_nm: NDArray[np.float64]

    @property
    def cost_nm2(self) -> NDArray[np.float64]:
        """σ²(full) − σ²(without group), (G, A) in nm²."""
        return np.asarray(self.full_nm[None, :] ** 2 - self.without_nm**2)

    def to_dict(self) -> dict[str, Any]:
        return to_json({
            "asterisms_arcmin": self.asterisms_arcmin,
            "full_nm": self.full_nm,
            "groups": [
                {"label": self.labels[g], "lo_m": self.groups_m[g][0],
                 "hi_m": self.groups_m[g][1] if np.isfinite(self.groups_m[g][1]) else None,
                 "cn2_share": self.cn2_share[g], "without_nm": self.without_nm[g],
                 "alone_nm": self.alone_nm[g], "cost_nm2": self.cost_nm2[g]}
                for g in range(len(self.labels))
            ],
        })


def layer_group_costs(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    asterisms_arcmin: ArrayLike,
    evaluate: Evaluator,
    groups_m: tuple[tuple[float, float], ...] = DEFAULT_GROUPS_M,
) -> LayerGroupCosts:
    """The full profile, each group removed and each group alone, in one engine call.

    Variants with no turbulence left have zero error and are not evaluated; groups holding no
    turbulence are left out of the answer.
    """
    h = np.asarray(heights_m, dtype=float).ravel()
    j = np.asarray(cn2dh, dtype=float).ravel()
    t = np.asarray(asterisms_arcmin, dtype=float).ravel()
    if h.size != j.size:
        raise ValueError(f"cn2dh: {j.size} values for {h.size} heights")
    if not np.all(np.isfinite(j)) or np.any(j < 0) or not np.any(j > 0):
        raise ValueError("cn2dh: must be finite, >= 0 and not all zero")
    total = float(j.sum())
    kept: list[tuple[float, float]] = []
    masks = []
    for lo, hi in groups_m:
        m = (h >= lo) & (h < hi)
        if np.any(j[m] > 0):
            kept.append((float(lo), float(hi)))
            masks.append(m)
    variants = [j]
    for m in masks:
        variants.append(np.where(m, 0.0, j))
        variants.append(np.where(m, j, 0.0))
    stack = np.stack(variants)
    live = stack.sum(axis=1) > 0
    out = np.zeros((stack.shape[0], t.size))
    if np.any(live):
        out[live] = np.asarray(evaluate(h, stack[live], t), dtype=float).reshape(-1, t.size)
    g = len(masks)
    return LayerGroupCosts(
        asterisms_arcmin=t,
        groups_m=kept,
        labels=[_label(lo, hi) for lo, hi in kept],
        cn2_share=np.array([float(j[m].sum()) / total for m in masks]),
        full_nm=out[0],
        without_nm=out[1::2][:g],
        alone_nm=out[2::2][:g],
    )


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
