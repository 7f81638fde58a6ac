"""Distribution of tomographic error over a database: histogram, quartiles, log-normal fit.

Farley et al. (2019, MNRAS 488, 213, section 4.1) find the tomographic error over the Paranal
Stereo-SCIDAR database roughly log-normal, its median and spread growing with the asterism
diameter. This module summarises errors of shape (P,) or (P, A) (P profiles, A asterisms) in nm.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from tomoscope.serialize import to_json

QUARTILES = (25.0, 50.0, 75.0)


@dataclass
class Histogram:
    """Counts of errors per bin: ``edges`` (n_bins + 1,) in nm, ``counts`` (n_bins,).

    ``density`` (n_bins,) is counts / (n_values · bin width) in nm⁻¹, with n_values counting also
    the values outside the bins, so that it compares directly with ``lognormal_density``, the
    fitted log-normal pdf at the bin centres, for an overlay.
    """

    edges: NDArray[np.float64]
    counts: NDArray[np.int64]
    density: NDArray[np.float64]
    lognormal_density: NDArray[np.float64]

    def to_dict(self) -> dict[str, Any]:
        return to_json({"edges": self.edges, "counts": self.counts, "density": self.density,
                        "lognormal_density": self.lognormal_density})


@dataclass
class LognormalFit:
    """Maximum-likelihood log-normal fit with the location fixed at zero.

    ln(error / nm) ~ Normal(``mu``, ``sigma``); ``median_nm`` = exp(mu) is scipy's ``scale``.
    ``ks_statistic`` and ``ks_pvalue`` come from a Kolmogorov-Smirnov test of the data against the
    fitted law; the parameters are estimated from the same data, so the p-value is optimistic
    (Lilliefors): read the statistic (the largest gap between the two CDFs) as the
    goodness-of-fit figure.
    """

    mu: float
    sigma: float
    median_nm: float
    mean_nm: float
    ks_statistic: float
    ks_pvalue: float
    n: int

    def pdf(self, x_nm: ArrayLike) -> NDArray[np.float64]:
        """Fitted probability density (nm⁻¹) at ``x_nm``."""
        return np.asarray(stats.lognorm.pdf(np.asarray(x_nm, float), self.sigma, 0.0,
                                            self.median_nm))

    def to_dict(self) -> dict[str, Any]:
        return to_json({"mu": self.mu, "sigma": self.sigma, "median_nm": self.median_nm,
                        "mean_nm": self.mean_nm, "ks_statistic": self.ks_statistic,
                        "ks_pvalue": self.ks_pvalue, "n": self.n})


@dataclass
class DistributionSummary:
    """Statistics of the errors at one asterism diameter (nm).

    ``quartiles`` (3,) are the 25/50/75 % percentiles; ``quartile_ci`` (3, 2) their bootstrap
    confidence intervals at ``ci_level`` from ``n_boot`` resamples.
    """

    asterism_arcmin: float | None
    n: int
    mean_nm: float
    std_nm: float
    min_nm: float
    max_nm: float
    quartiles_nm: NDArray[np.float64]
    quartile_ci_nm: NDArray[np.float64]
    ci_level: float
    n_boot: int
    lognormal: LognormalFit
    histogram: Histogram

    def to_dict(self) -> dict[str, Any]:
        return {
            "asterism_arcmin": to_json(self.asterism_arcmin),
            "n": self.n,
            "mean_nm": to_json(self.mean_nm),
            "std_nm": to_json(self.std_nm),
            "min_nm": to_json(self.min_nm),
            "max_nm": to_json(self.max_nm),
            "quartiles_nm": to_json(self.quartiles_nm),
            "quartile_ci_nm": to_json(self.quartile_ci_nm),
            "ci_level": self.ci_level,
            "n_boot": self.n_boot,
            "lognormal": self.lognormal.to_dict(),
            "histogram": self.histogram.to_dict(),
        }


def _clean(errors_nm: ArrayLike, name: str = "errors_nm") -> NDArray[np.float64]:
    x = np.asarray(errors_nm, dtype=float).ravel()
    if x.size == 0:
        raise ValueError(f"{name}: no values")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return x


def percentile_of(sorted_values: ArrayLike, values: ArrayLike) -> NDArray[np.float64]:
    """Mid-rank percentile (0-100) of each of ``values`` among ``sorted_values`` (ascending,
    finite): 100 (L + R) / (2 n) with L of them below the value and R at or below it, i.e.
    ``scipy.stats.percentileofscore(kind="mean")``. Ties count half, so the median of n values
    sits at 50 and the extremes at 50/n and 100 - 50/n. A NaN value (or an empty
    ``sorted_values``) gives NaN. The one definition of a percentile in tomoscope: every route
    computes it here, and the dashboard's ``percentileRanks`` (frontend/js/stats.js) is tested
    against it."""
    col = np.asarray(sorted_values, dtype=float)
    v = np.asarray(values, dtype=float)
    if col.size == 0:
        return np.full(v.shape, np.nan)
    left = np.searchsorted(col, v, side="left")
    right = np.searchsorted(col, v, side="right")
    return np.where(np.isnan(v), np.nan, 50.0 * (left + right) / col.size)


def midrank_scores(values: ArrayLike, v: float) -> NDArray[np.float64]:
    """Per value, 0 if it is above ``v``, ½ if equal, 1 if below: their mean is 1/100 of
    :func:`percentile_of` of ``v`` among ``values``. A sample's standard error of that
    percentile is the standard error of the mean of these scores."""
    x = np.asarray(values, dtype=float)
    return 0.5 * ((x < v).astype(float) + (x <= v).astype(float))


def percentile_ranks(values: ArrayLike, axis: int = 0) -> NDArray[np.float64]:
    """Percentile (0-100) of every value within its own column, as :func:`percentile_of`:
    100 (rank − ½) / P with average ranks for ties."""
    x = np.asarray(values, dtype=float)
    if x.shape[axis] == 0:
        raise ValueError("values: no values")
    ranks = stats.rankdata(x, method="average", axis=axis)
    return np.asarray(100.0 * (ranks - 0.5) / x.shape[axis])


def quartiles(errors_nm: ArrayLike, axis: int = 0) -> NDArray[np.float64]:
    """25/50/75 % percentiles (numpy's linear interpolation) along ``axis``; shape (3, ...)."""
    return np.asarray(np.percentile(np.asarray(errors_nm, float), QUARTILES, axis=axis))


def histogram(
    errors_nm: ArrayLike,
    bins: int | str | ArrayLike = "auto",
    range_nm: tuple[float, float] | None = None,
    fit: LognormalFit | None = None,
) -> Histogram:
    """Histogram of errors with numpy's ``bins`` options (a count, a rule name such as ``"auto"``,
    ``"fd"``, ``"sturges"``, or explicit edges) over ``range_nm`` (default: the data range)."""
    x = _clean(errors_nm)
    counts, edges = np.histogram(x, bins=bins, range=range_nm)  # type: ignore[arg-type]
    widths = np.diff(edges)
    density = counts / (x.size * widths)
    fit = fit if fit is not None else lognormal_fit(x)
    centres = 0.5 * (edges[1:] + edges[:-1])
    return Histogram(edges, counts.astype(np.int64), density, fit.pdf(centres))


def lognormal_fit(errors_nm: ArrayLike) -> LognormalFit:
    """Log-normal fit (``scipy.stats.lognorm.fit`` with ``floc=0``) and its KS goodness of fit.

    With the location fixed at zero the maximum-likelihood estimates are μ = mean(ln x) and
    σ = std(ln x) (population form).
    """
    x = _clean(errors_nm)
    if np.any(x <= 0):
        raise ValueError("errors_nm: a log-normal fit needs strictly positive errors")
    if x.size < 2:
        raise ValueError("errors_nm: a log-normal fit needs at least two values")
    sigma, _, scale = stats.lognorm.fit(x, floc=0.0)
    ks = stats.kstest(x, "lognorm", args=(sigma, 0.0, scale))
    return LognormalFit(
        mu=float(np.log(scale)),
        sigma=float(sigma),
        median_nm=float(scale),
        mean_nm=float(scale * np.exp(0.5 * sigma**2)),
        ks_statistic=float(ks.statistic),
        ks_pvalue=float(ks.pvalue),
        n=int(x.size),
    )


def bootstrap_percentile_ci(
    values: ArrayLike,
    percentiles: ArrayLike = QUARTILES,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int | None = 0,
) -> NDArray[np.float64]:
    """Percentile-bootstrap confidence intervals of sample percentiles; shape (n_percentiles, 2).

    Drawing P values with replacement from the sorted sample x₍₁₎ ≤ … ≤ x₍P₎ is drawing indices
    ⌈P Uᵢ⌉ with Uᵢ uniform, and ordering is monotone, so the r-th order statistic of a resample is
    x₍⌈P U₍ᵣ₎⌉₎ with U₍ᵣ₎ ~ Beta(r, P − r + 1), and the next one follows from
    U₍ᵣ₊₁₎ = U₍ᵣ₎ + (1 − U₍ᵣ₎) Beta(1, P − r). Sampling those two order statistics reproduces the
    ordinary bootstrap exactly in O(n_boot) work instead of O(n_boot · P) (numpy's linear
    interpolation between neighbouring order statistics needs both).
    """
    x = np.sort(_clean(values, "values"))
    p = x.size
    q = np.atleast_1d(np.asarray(percentiles, dtype=float))
    if np.any((q < 0) | (q > 100)):
        raise ValueError("percentiles: must be within [0, 100]")
    if not 0 < level < 1:
        raise ValueError(f"level: must be within (0, 1), got {level}")
    if n_boot < 10:
        raise ValueError(f"n_boot: needs at least 10 resamples, got {n_boot}")
    rng = np.random.default_rng(seed)
    pos = q / 100.0 * (p - 1)  # 0-based position, numpy "linear" method
    lo = np.floor(pos).astype(int)
    frac = pos - lo
    r = lo + 1  # 1-based rank of the lower order statistic
    u_r = rng.beta(r[:, None], (p - r + 1)[:, None], size=(q.size, n_boot))
    nxt = np.maximum(p - r, 1)[:, None]  # r = P only when frac = 0, where the upper is unused
    u_next = u_r + (1.0 - u_r) * rng.beta(1.0, nxt, size=(q.size, n_boot))
    i_lo = np.clip(np.ceil(p * u_r).astype(int) - 1, 0, p - 1)
    i_hi = np.clip(np.ceil(p * u_next).astype(int) - 1, 0, p - 1)
    boot = x[i_lo] + frac[:, None] * (x[i_hi] - x[i_lo])
    alpha = 0.5 * (1.0 - level)
    return np.asarray(np.quantile(boot, [alpha, 1.0 - alpha], axis=1).T)


def summarize(
    errors_nm: ArrayLike,
    asterism_arcmin: float | None = None,
    bins: int | str | ArrayLike = "auto",
    range_nm: tuple[float, float] | None = None,
    n_boot: int = 2000,
    ci_level: float = 0.95,
    seed: int | None = 0,
) -> DistributionSummary:
    """All distribution statistics of one column of errors (nm)."""
    x = _clean(errors_nm)
    fit = lognormal_fit(x)
    return DistributionSummary(
        asterism_arcmin=None if asterism_arcmin is None else float(asterism_arcmin),
        n=int(x.size),
        mean_nm=float(x.mean()),
        std_nm=float(x.std(ddof=1)) if x.size > 1 else 0.0,
        min_nm=float(x.min()),
        max_nm=float(x.max()),
        quartiles_nm=quartiles(x),
        quartile_ci_nm=bootstrap_percentile_ci(x, QUARTILES, n_boot, ci_level, seed),
        ci_level=float(ci_level),
        n_boot=int(n_boot),
        lognormal=fit,
        histogram=histogram(x, bins, range_nm, fit),
    )


def error_distribution(
    errors_nm: ArrayLike,
    asterisms_arcmin: ArrayLike | None = None,
    **options: Any,
) -> list[DistributionSummary]:
    """:func:`summarize` for each asterism column of ``errors_nm`` (P,) or (P, A).

    ``options`` go to :func:`summarize` (``bins``, ``range_nm``, ``n_boot``, ``ci_level``,
    ``seed``).
    """
    e = np.asarray(errors_nm, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    if e.ndim != 2:
        raise ValueError(f"errors_nm: must have shape (P,) or (P, A), got {e.shape}")
    if asterisms_arcmin is None:
        ast: list[float | None] = [None] * e.shape[1]
    else:
        a = np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float))
        if a.shape != (e.shape[1],):
            raise ValueError(
                f"asterisms_arcmin: {a.size} values for {e.shape[1]} error columns")
        ast = [float(v) for v in a]
    return [summarize(e[:, i], ast[i], **options) for i in range(e.shape[1])]
