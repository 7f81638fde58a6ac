"""Tomographic error against integrated parameters (Farley et al. 2019, §4.3, Figs. 6-8).

The 2-D density of error against r0 (or θ0, h̄, ground-layer fraction), its highest-density
contours, medians, and Pearson and Spearman coefficients of the error with each parameter.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage, stats

from tomoscope.serialize import to_json

PARAMETERS = ("r0_m", "theta0_arcsec", "heff_m", "gl_fraction")
"""Parameters correlated with the error by default (columns of ``ProfileSet.parameters()``)."""

CONTOUR_FRACTIONS = (0.25, 0.5, 0.75)


@dataclass
class Density2D:
    """Smoothed 2-D histogram of (x, error) and its highest-density levels.

    ``density`` (n_x, n_y) is in points per unit x per nm (integrates to the fraction of points
    inside the grid). ``levels[f]`` is the density above which lie the fraction f of the points
    (each point valued at the density of its cell), so the region {density ≥ level} is the
    highest-density region holding f of them. ``x_bin_median_nm`` (n_x,) is the median error of
    the points in each x column (NaN where empty).
    """

    x_name: str
    x_edges: NDArray[np.float64]
    y_edges_nm: NDArray[np.float64]
    density: NDArray[np.float64]
    levels: dict[float, float]
    enclosed: dict[float, float]
    x_median: float
    y_median_nm: float
    x_bin_median_nm: NDArray[np.float64]
    log_x: bool

    def to_dict(self) -> dict[str, Any]:
        return to_json({
            "x_name": self.x_name, "x_edges": self.x_edges, "y_edges_nm": self.y_edges_nm,
            "density": self.density,
            "levels": {f"{k:g}": v for k, v in self.levels.items()},
            "enclosed": {f"{k:g}": v for k, v in self.enclosed.items()},
            "x_median": self.x_median, "y_median_nm": self.y_median_nm,
            "x_bin_median_nm": self.x_bin_median_nm, "log_x": self.log_x,
        })


@dataclass
class Correlation:
    """Pearson r and Spearman ρ (with two-sided p-values) of the error with one parameter."""

    parameter: str
    pearson_r: float
    pearson_p: float
    spearman_rho: float
    spearman_p: float
    n: int

    def to_dict(self) -> dict[str, Any]:
        return to_json(self.__dict__)


def _column(x: ArrayLike, name: str, n: int | None = None) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float).ravel()
    if n is not None and a.size != n:
        raise ValueError(f"{name}: has {a.size} values for {n} errors")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return a


def density_2d(
    x: ArrayLike,
    errors_nm: ArrayLike,
    x_name: str = "r0_m",
    bins: int | tuple[int, int] = 60,
    smooth_bins: float = 1.0,
    log_x: bool = False,
    fractions: Sequence[float] = CONTOUR_FRACTIONS,
) -> Density2D:
    """2-D density of error (y, nm) against a parameter (x) with highest-density levels.

    Parameters
    ----------
    x : (P,) parameter values (e.g. r0 in m).
    errors_nm : (P,) errors in nm.
    bins : number of bins per axis (or (n_x, n_y)); the grid spans the data range.
    smooth_bins : width (in bins) of the Gaussian smoothing of the histogram; 0 for none.
    log_x : bin x in equal steps of log10(x) (edges are returned in x units).
    fractions : fractions of points the returned levels enclose.
    """
    y = _column(errors_nm, "errors_nm")
    xv = _column(x, x_name, y.size)
    if y.size < 2:
        raise ValueError("errors_nm: needs at least two values")
    if log_x and np.any(xv <= 0):
        raise ValueError(f"{x_name}: log_x needs strictly positive values")
    nx, ny = (bins, bins) if isinstance(bins, (int, np.integer)) else bins
    xt = np.log10(xv) if log_x else xv
    counts, xe, ye = np.histogram2d(xt, y, bins=(int(nx), int(ny)))
    if smooth_bins > 0:
        counts = ndimage.gaussian_filter(counts, smooth_bins, mode="constant")
    x_edges = 10**xe if log_x else xe
    area = np.diff(x_edges)[:, None] * np.diff(ye)[None, :]
    dens = counts / (y.size * area)
    ix = np.clip(np.searchsorted(xe, xt, side="right") - 1, 0, nx - 1)
    iy = np.clip(np.searchsorted(ye, y, side="right") - 1, 0, ny - 1)
    at_points = dens[ix, iy]
    levels, enclosed = {}, {}
    for f in fractions:
        if not 0 < f < 1:
            raise ValueError(f"fractions: each must be within (0, 1), got {f}")
        lev = float(np.quantile(at_points, 1.0 - f))
        levels[float(f)] = lev
        enclosed[float(f)] = float(np.mean(at_points >= lev))
    col_median = np.full(int(nx), np.nan)
    order = np.argsort(ix, kind="stable")
    splits = np.searchsorted(ix[order], np.arange(int(nx) + 1))
    for c in range(int(nx)):
        seg = y[order[splits[c]:splits[c + 1]]]
        if seg.size:
            col_median[c] = np.median(seg)
    return Density2D(x_name, x_edges, ye, dens, levels, enclosed, float(np.median(xv)),
                     float(np.median(y)), col_median, bool(log_x))


def _pearson(x: NDArray[np.float64], y: NDArray[np.float64]) -> tuple[float, float]:
    """Pearson r and its two-sided p-value from Student's t with n − 2 degrees of freedom
    (what ``scipy.stats.pearsonr`` returns, at a fraction of its overhead)."""
    n = x.size
    if n < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan"), float("nan")
    r = float(np.clip(np.corrcoef(x, y)[0, 1], -1.0, 1.0))
    if abs(r) == 1.0:
        return r, 0.0
    t = r * np.sqrt((n - 2) / (1.0 - r * r))
    return r, float(2.0 * stats.t.sf(abs(t), n - 2))


def correlations(
    errors_nm: ArrayLike,
    params: Mapping[str, ArrayLike] | Any,
    names: Sequence[str] = PARAMETERS,
) -> list[Correlation]:
    """Pearson and Spearman coefficients of the error with each parameter.

    ``params`` is a mapping (or DataFrame) with a column per name in ``names``.
    """
    y = _column(errors_nm, "errors_nm")
    y_ranks = stats.rankdata(y)
    out = []
    for name in names:
        if name not in params:
            raise ValueError(f"params: missing column {name!r}")
        x = _column(params[name], name, y.size)
        pr, pp = _pearson(x, y)
        # Spearman's rho is Pearson's r of the ranks, with the same t-based p-value
        sr, sp = _pearson(stats.rankdata(x), y_ranks)
        out.append(Correlation(name, pr, pp, sr, sp, int(y.size)))
    return out


@dataclass
class ErrorVsParameters:
    """Densities of error against each parameter and the correlation coefficients."""

    asterism_arcmin: float | None
    densities: list[Density2D]
    correlations: list[Correlation]

    def to_dict(self) -> dict[str, Any]:
        return {"asterism_arcmin": to_json(self.asterism_arcmin),
                "densities": [d.to_dict() for d in self.densities],
                "correlations": [c.to_dict() for c in self.correlations]}


def error_vs_parameters(
    errors_nm: ArrayLike,
    params: Mapping[str, ArrayLike] | Any,
    names: Sequence[str] = PARAMETERS,
    asterism_arcmin: float | None = None,
    **density_options: Any,
) -> ErrorVsParameters:
    """:func:`density_2d` for every parameter in ``names`` and :func:`correlations`."""
    dens = [density_2d(params[n], errors_nm, n, **density_options) for n in names
            if n in params]
    return ErrorVsParameters(asterism_arcmin, dens, correlations(errors_nm, params, names))
