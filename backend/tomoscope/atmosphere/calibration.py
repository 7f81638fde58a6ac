"""Calibration of a profile database against the joint structure of Paranal's turbulence.

Two checks, both measured from the profiles themselves (and, for the second, their errors):

* :func:`seeing_quartiles`: the database binned by seeing quartile, each bin's mean profile
  compressed to the ESO 35 altitudes, beside ESO-258292's Q1-Q4 profiles (the same binning of
  real Paranal data; Sarazin et al. 2013): shares below 600 m, 1 km and 2 km, the free-atmosphere
  J, J above 10 km, r0 and θ0.
* :func:`error_structure`: what decides the tomographic error. Quartiles of the error per
  asterism, rank correlations of the error with r0, θ0, h̄ and the ground fraction, and the spread
  of the error among profiles whose r0 and θ0 both lie within ±2 % of the database medians.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.compression import equivalent_layers
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile

QUARTILES = ("Q1", "Q2", "Q3", "Q4")
SHARE_ALTITUDES_M = (600.0, 1000.0, 2000.0)
HIGH_ALTITUDE_M = 10000.0
GROUND_BOUNDARY_M = 1000.0


@dataclass(frozen=True)
class QuartileRow:
    """One quantity for the four seeing quartiles: ESO-258292's and the database's values."""

    quantity: str
    eso: tuple[float, float, float, float]
    generated: tuple[float, float, float, float]

    @property
    def eso_ratio(self) -> float:
        """Q4 / Q1 of ESO's values."""
        return self.eso[3] / self.eso[0]

    @property
    def generated_ratio(self) -> float:
        """Q4 / Q1 of the database's values."""
        return self.generated[3] / self.generated[0]


def _eso35_edges() -> NDArray[np.float64]:
    """Slab edges around the ESO 35 altitudes: midpoints, from 0 to beyond the highest layer."""
    h = reference_profile("eso35-median").heights_m
    mid = 0.5 * (h[1:] + h[:-1])
    return np.concatenate([[0.0], mid, [h[-1] + (h[-1] - mid[-1])]])


def _quartile_values(heights_m: NDArray[np.float64], cn2dh: NDArray[np.float64],
                     nominal_m: NDArray[np.float64]) -> list[float]:
    """The quantities of one profile on the ESO 35 altitudes.

    ``heights_m`` are its layers' altitudes, ``nominal_m`` the ESO altitude each layer stands
    for (the shares are read on those, so that every profile is binned alike).
    """
    total = float(cn2dh.sum())
    out = [float(cn2dh[nominal_m < a].sum() / total) if a != 600.0 else
           float(cn2dh[nominal_m <= a].sum() / total) for a in SHARE_ALTITUDES_M]
    out += [float(cn2dh[nominal_m >= GROUND_BOUNDARY_M].sum()) * 1e13,
            float(cn2dh[nominal_m >= HIGH_ALTITUDE_M].sum()) * 1e13,
            float(prof.r0_from_cn2dh(cn2dh)),
            float(prof.theta0_arcsec(cn2dh, heights_m))]
    return out


_QUANTITIES = ("share below 600 m", "share below 1 km", "share below 2 km",
               "free-atmosphere J [1e-13 m^1/3]", "J above 10 km [1e-13 m^1/3]", "r0 [m]",
               "theta0 [arcsec]")


def seeing_quartile_bins(profiles: ProfileSet) -> NDArray[np.int64]:
    """Seeing quartile (0-3) of every profile (quartile edges at the 25/50/75th percentiles)."""
    seeing = profiles.parameters()["seeing_arcsec"].to_numpy()
    edges = np.percentile(seeing, [25.0, 50.0, 75.0])
    return np.asarray(np.searchsorted(edges, seeing, side="left"), dtype=np.int64)


def seeing_quartiles(profiles: ProfileSet) -> list[QuartileRow]:
    """The database's seeing-quartile structure beside ESO-258292's Q1-Q4.

    Each quartile bin's mean profile is compressed to the 35 ESO altitudes (equivalent layers of
    the slabs between the midpoints of consecutive ESO altitudes, so Σ J and Σ J h^(5/3), hence
    r0 and θ0, are kept; the 750 m bin goes to the 600 m layer and the 1 km bin to 1130 m, so the
    share below 1 km is kept too). Shares are of the bin's Σ J; "below 600 m" counts the layers at
    600 m and below (on ESO's altitudes the same as below 1 km). J in 1e-13 m^(1/3).
    """
    h, j = profiles.heights_m, profiles.cn2dh
    if len(profiles) < 4:
        raise ValueError("profiles: need at least 4 profiles to form seeing quartiles")
    edges = _eso35_edges()
    if h[-1] > edges[-1]:
        edges = np.append(edges[:-1], h[-1])
    edges[0] = min(edges[0], h[0])
    bins = seeing_quartile_bins(profiles)
    nominal = reference_profile("eso35-median").heights_m
    means = np.stack([j[bins == k].mean(axis=0) for k in range(4)])
    comp = equivalent_layers(h, means, 0, edges_m=edges)
    gen_cols = []
    for k in range(4):
        keep = comp.cn2dh[k] > 0
        gen_cols.append(_quartile_values(comp.heights_m[k][keep], comp.cn2dh[k][keep],
                                         nominal[keep]))
    eso_cols = []
    for name in ESO35_NAMES[1:]:
        ref = reference_profile(name)
        eso_cols.append(_quartile_values(ref.heights_m, ref.cn2dh, ref.heights_m))
    def four(cols: list[list[float]], i: int) -> tuple[float, float, float, float]:
        return (cols[0][i], cols[1][i], cols[2][i], cols[3][i])

    return [QuartileRow(q, four(eso_cols, i), four(gen_cols, i)) for i, q in enumerate(_QUANTITIES)]


def format_seeing_quartiles(rows: Sequence[QuartileRow]) -> str:
    """Aligned text table: per quantity, ESO's Q1-Q4 and Q4/Q1, then the database's."""
    width = max(len(r.quantity) for r in rows)
    head = (f"{'seeing quartile':<{width}}  {'source':<9}" +
            "".join(f"  {q:>7}" for q in QUARTILES) + f"  {'Q4/Q1':>6}")
    lines = [head, "-" * len(head)]
    for r in rows:
        for label, vals, ratio in (("ESO", r.eso, r.eso_ratio),
                                   ("generated", r.generated, r.generated_ratio)):
            name = r.quantity if label == "ESO" else ""
            lines.append(f"{name:<{width}}  {label:<9}" + "".join(f"  {v:>7.3f}" for v in vals)
                         + f"  {ratio:>6.2f}")
    return "\n".join(lines)


@dataclass(frozen=True)
class ErrorStructure:
    """What the tomographic error depends on, over a database.

    ``quartiles_nm`` (3, A): 25th/50th/75th percentiles per asterism; ``spearman``: rank
    correlation of the error at ``asterism_arcmin`` with each parameter; ``near_median_*``: the
    errors of the profiles whose r0 and θ0 both lie within ``tolerance`` (relative) of the
    database medians; ``eso35_percentiles`` (5, A): percentile of the ESO 35-layer profiles'
    errors (median, Q1-Q4) in the database's distribution, if given; ``log_fit``: least-squares
    fit ln(error) = c + a ln θ0 + b ln r0 at ``asterism_arcmin`` (keys ``a_theta0``, ``b_r0``,
    their standard errors ``se_theta0``, ``se_r0``, and ``r2``).
    """

    asterisms_arcmin: tuple[float, ...]
    quartiles_nm: NDArray[np.float64]
    asterism_arcmin: float
    spearman: dict[str, float]
    tolerance: float
    near_median_errors_nm: NDArray[np.float64]
    eso35_percentiles: NDArray[np.float64] | None
    log_fit: dict[str, float]

    @property
    def near_median_spread(self) -> dict[str, float]:
        """n, min, median, max, (max - min) / median and σ / mean of the near-median errors."""
        e = self.near_median_errors_nm
        if e.size == 0:
            return {"n": 0.0}
        return {"n": float(e.size), "min_nm": float(e.min()), "median_nm": float(np.median(e)),
                "max_nm": float(e.max()),
                "range_over_median": float((e.max() - e.min()) / np.median(e)),
                "cv": float(e.std() / e.mean()) if e.size > 1 else 0.0}


PARAMETER_LABELS = {"r0_m": "r0", "theta0_arcsec": "theta0", "heff_m": "mean height h",
                    "gl_fraction": "ground fraction (< 1 km)"}


def error_structure(
    profiles: ProfileSet, errors_nm: ArrayLike, asterisms_arcmin: ArrayLike,
    asterism_arcmin: float = 2.0, tolerance: float = 0.02,
    eso35_errors_nm: ArrayLike | None = None,
) -> ErrorStructure:
    """Quartiles, rank correlations and the near-median spread of the tomographic error.

    Parameters
    ----------
    profiles : the database.
    errors_nm : (P, A) total tomographic error in nm at each asterism.
    asterisms_arcmin : (A,) asterism diameters.
    asterism_arcmin : the asterism of the correlations and the near-median spread (default 2′).
    tolerance : relative half-width of the near-median window in r0 and θ0 (default ±2 %).
    eso35_errors_nm : optional (5, A) errors of the ESO 35-layer median and Q1-Q4.
    """
    e = np.asarray(errors_nm, dtype=float)
    ast = np.asarray(asterisms_arcmin, dtype=float).ravel()
    if e.ndim != 2 or e.shape != (len(profiles), ast.size):
        raise ValueError(f"errors_nm: expected shape ({len(profiles)}, {ast.size}), "
                         f"got {e.shape}")
    hit = np.flatnonzero(np.isclose(ast, asterism_arcmin))
    if hit.size == 0:
        raise ValueError(f"asterism_arcmin: {asterism_arcmin} is not among {ast.tolist()}")
    if not 0 < tolerance < 1:
        raise ValueError(f"tolerance: must be in (0, 1), got {tolerance}")
    e2 = e[:, hit[0]]
    par = profiles.parameters()
    par["gl_fraction"] = prof.ground_fraction(profiles.cn2dh, profiles.heights_m,
                                              GROUND_BOUNDARY_M)
    rho = {name: float(stats.spearmanr(par[name].to_numpy(), e2)[0])
           for name in PARAMETER_LABELS}
    r0 = par["r0_m"].to_numpy()
    th = par["theta0_arcsec"].to_numpy()
    near = ((np.abs(r0 / np.median(r0) - 1.0) <= tolerance)
            & (np.abs(th / np.median(th) - 1.0) <= tolerance))
    eso_pct = None
    if eso35_errors_nm is not None:
        eso = np.asarray(eso35_errors_nm, dtype=float)
        eso_pct = np.stack([100.0 * (e[:, a][None, :] < eso[:, a][:, None]).mean(axis=1)
                            for a in range(ast.size)], axis=1)
    return ErrorStructure(tuple(float(a) for a in ast), np.percentile(e, [25, 50, 75], axis=0),
                          float(asterism_arcmin), rho, float(tolerance), e2[near], eso_pct,
                          log_error_fit(e2, th, r0))


def log_error_fit(errors_nm: ArrayLike, theta0_arcsec: ArrayLike, r0_m: ArrayLike
                  ) -> dict[str, float]:
    """Least-squares fit ln(error) = c + a ln θ0 + b ln r0, with standard errors and R².

    For profiles of one shape scaled in strength, θ0 and r0 both go as (Σ J)^(-3/5) and the
    error as (Σ J)^(1/2), so a + b = -5/6; at fixed θ0, b < 0 says that a smaller r0 (more
    turbulence at the same θ0, hence more of it low down) brings more tomographic error.
    """
    y = np.log(np.asarray(errors_nm, dtype=float))
    x = np.column_stack([np.ones_like(y), np.log(np.asarray(theta0_arcsec, dtype=float)),
                         np.log(np.asarray(r0_m, dtype=float))])
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    res = y - x @ coef
    dof = max(y.size - 3, 1)
    cov = np.linalg.inv(x.T @ x) * float(res @ res) / dof
    return {"a_theta0": float(coef[1]), "b_r0": float(coef[2]),
            "se_theta0": float(np.sqrt(cov[1, 1])), "se_r0": float(np.sqrt(cov[2, 2])),
            "r2": float(1.0 - np.var(res) / np.var(y))}


def format_error_structure(s: ErrorStructure) -> str:
    """The error structure as text: quartile table, correlations, near-median spread, ESO."""
    lines = ["tomographic error [nm]  " + "".join(f"  {a:>6g}'" for a in s.asterisms_arcmin)]
    for label, row in zip(("25th percentile", "median", "75th percentile"), s.quartiles_nm,
                          strict=True):
        lines.append(f"{label:<23}" + "".join(f"  {v:>7.1f}" for v in row))
    iqr = (s.quartiles_nm[2] - s.quartiles_nm[0]) / s.quartiles_nm[1]
    lines.append(f"{'IQR / median':<23}" + "".join(f"  {v:>7.3f}" for v in iqr))
    if s.eso35_percentiles is not None:
        lines.append("ESO 35-layer profiles: percentile of their error in the database")
        for name, row in zip(ESO35_NAMES, s.eso35_percentiles, strict=True):
            lines.append(f"  {name:<21}" + "".join(f"  {v:>7.1f}" for v in row))
    lines.append(f"Spearman rank correlation with the {s.asterism_arcmin:g}' error")
    for name, label in PARAMETER_LABELS.items():
        lines.append(f"  {label:<25} {s.spearman[name]:+.3f}")
    f = s.log_fit
    lines.append(f"fit ln(error at {s.asterism_arcmin:g}') = c + a ln theta0 + b ln r0: "
                 f"a = {f['a_theta0']:+.3f} (±{f['se_theta0']:.3f}), "
                 f"b = {f['b_r0']:+.3f} (±{f['se_r0']:.3f}), R² {f['r2']:.3f}; "
                 f"a + b = {f['a_theta0'] + f['b_r0']:+.3f} (-5/6 for one shape scaled)")
    sp = s.near_median_spread
    pct = 100.0 * s.tolerance
    if sp["n"] == 0:
        lines.append(f"no profile has r0 and theta0 both within ±{pct:g} % of the medians")
    else:
        lines.append(
            f"{int(sp['n'])} profiles with r0 and theta0 both within ±{pct:g} % of the medians: "
            f"{s.asterism_arcmin:g}' error {sp['min_nm']:.1f}-{sp['max_nm']:.1f} nm "
            f"(median {sp['median_nm']:.1f}), range/median {sp['range_over_median']:.2f}, "
            f"sigma/mean {sp['cv']:.3f}")
    return "\n".join(lines)


# --- Re-deriving the generators' fitted constants from their published targets -----------------
# Used by tools/calibrate.py and `tomoscope generate --calibrate`; docs/generator.md describes
# each fit. The published targets are the generator's (tomoscope.atmosphere.generator) and
# ESO-258292's quartile profiles (data/eso35.json).

CAL_NIGHTS = 2000
CAL_PROFILES_PER_NIGHT = 10
CAL_SEED = 11
"""The calibration sample: many short nights, so that night-to-night sampling noise is small."""
SPREAD_SAMPLES = 200_000
SPREAD_SEED = 1
MAX_ITERATIONS = 60
SIGMA_RANGE = (0.05, 2.5)
TOLERANCE = {"median": 0.005, "share": 0.005, "layer": 0.04}
"""Convergence: every fitted statistic of the calibration sample within its tolerance of its
target (relative for the medians of r0, θ0, τ0 and for the layer strengths, absolute for the
median-profile share below 600 m). A layer's 95th percentile is not asked for where its σ sits at
an end of SIGMA_RANGE (the target is out of the model's reach)."""


@dataclass(frozen=True)
class EsoTargets:
    """ESO-258292's seeing-quartile profiles: Q4/Q1 ratios and the quartiles' r0 and θ0."""

    total_ratio: float
    free_ratio: float
    high_ratio: float
    r0_m: tuple[float, float]
    theta0_arcsec: tuple[float, float]


def eso_quartile_targets() -> EsoTargets:
    """Q4/Q1 of Σ J, of J at and above 1 km and of J above 10 km, and Q1/Q4 r0 and θ0."""
    q1, q4 = reference_profile(ESO35_NAMES[1]), reference_profile(ESO35_NAMES[4])

    def parts(p: Any) -> tuple[float, float, float]:
        h, j = p.heights_m, p.cn2dh.ravel()
        return float(j.sum()), float(j[h >= GROUND_BOUNDARY_M].sum()), \
            float(j[h >= HIGH_ALTITUDE_M].sum())

    a, b = parts(q1), parts(q4)
    return EsoTargets(b[0] / a[0], b[1] / a[1], b[2] / a[2],
                      (float(prof.r0_from_cn2dh(q1.cn2dh.ravel())),
                       float(prof.r0_from_cn2dh(q4.cn2dh.ravel()))),
                      (float(prof.theta0_arcsec(q1.cn2dh.ravel(), q1.heights_m)),
                       float(prof.theta0_arcsec(q4.cn2dh.ravel(), q4.heights_m))))


def _quartile_ratios(total: NDArray[np.float64], *parts: NDArray[np.float64]) -> list[float]:
    """Q4/Q1 of the bin means of ``total`` and of each part, binned by quartiles of ``total``."""
    q = np.searchsorted(np.percentile(total, [25.0, 50.0, 75.0]), total)
    lo, hi = q == 0, q == 3
    return [float(x[hi].mean() / x[lo].mean()) for x in (total, *parts)]


def fit_spreads(f1_median: float, rho: float, total_ratio: float, free_ratio: float
                ) -> tuple[float, float]:
    """σ of ln J_gl and ln J_fa for which the seeing quartiles of the two log-normals (median
    ratio f1 / (1 - f1), correlation ρ) have the given Q4/Q1 ratios of Σ J and of J_fa.

    Seeing quartiles are quartiles of Σ J; the ratios depend on nothing else of the generator.
    Solved on a fixed Monte-Carlo sample, so the answer is deterministic.
    """
    from scipy.optimize import least_squares

    rng = np.random.default_rng(SPREAD_SEED)
    za, zb = rng.standard_normal((2, SPREAD_SAMPLES))
    zf = rho * za + np.sqrt(1.0 - rho**2) * zb
    odds = f1_median / (1.0 - f1_median)

    def resid(x: NDArray[np.float64]) -> NDArray[np.float64]:
        gl, fa = odds * np.exp(x[0] * za), np.exp(x[1] * zf)
        t, f = _quartile_ratios(gl + fa, fa)
        return np.log([t / total_ratio, f / free_ratio])

    sol = least_squares(resid, [0.8, 0.5], bounds=([0.05, 0.05], [3.0, 3.0]), xtol=1e-12,
                        ftol=1e-12)
    return float(sol.x[0]), float(sol.x[1])


@dataclass(frozen=True)
class SampleStatistics:
    """What the fixed-point iteration compares with its targets."""

    r0_m: float
    theta0_arcsec: float
    tau0_ms: float
    median_profile_shares: tuple[float, ...]
    high_ratio: float
    free_ratio: float
    total_ratio: float
    layer_median: NDArray[np.float64]
    layer_p95: NDArray[np.float64]
    """Median and 95th percentile of each window's strength as a fraction of the profile's
    free atmosphere (Σ J at and above 1 km)."""


def sample_statistics(sample: Any) -> SampleStatistics:
    """The calibration statistics of a :class:`~tomoscope.atmosphere.generator.ParanalSample`."""
    from tomoscope.atmosphere import generator as gen

    ps = sample.profiles
    par = ps.parameters()
    h, j = ps.heights_m, ps.cn2dh
    med = np.median(j, axis=0)
    shares = tuple(float(prof.ground_fraction(med, h, a)) for a, _ in gen.MEDIAN_PROFILE_SHARES)
    total = j.sum(axis=1)
    t, f, hi = _quartile_ratios(total, j[:, h >= GROUND_BOUNDARY_M].sum(axis=1),
                                j[:, h >= HIGH_ALTITUDE_M].sum(axis=1))
    frac = sample.layers.fraction / (1.0 - prof.ground_fraction(j, h, GROUND_BOUNDARY_M))[:, None]
    return SampleStatistics(
        float(np.median(par["r0_m"])), float(np.median(par["theta0_arcsec"])),
        float(np.nanmedian(par["tau0_ms"])), shares, hi, f, t,
        np.median(frac, axis=0), np.percentile(frac, 95, axis=0))


def _step(c: Any, s: SampleStatistics, eso: EsoTargets) -> Any:
    """One fixed-point update of every fitted constant from the statistics of its sample."""
    from dataclasses import replace

    from scipy.special import expit, logit

    from tomoscope.atmosphere import generator as gen
    from tomoscope.atmosphere import paranal_report

    (_, share600), _ = gen.MEDIAN_PROFILE_SHARES
    f1 = float(expit(logit(c.f1_median) + logit(share600) - logit(s.median_profile_shares[0])))
    sg, sf = fit_spreads(f1, gen.RHO_GL_FA, eso.total_ratio, eso.free_ratio)
    # θ0 falls as the upper share grows (θ0 ∝ (Σ J h^(5/3))^(-3/5)).
    up = float(expit(logit(c.upper_share_median)
                     + 3.0 * (np.log(s.theta0_arcsec) - np.log(gen.THETA0_MEDIAN_ARCSEC))))
    t_med, t_p95 = paranal_report.layer_targets_of_free_atmosphere()
    mu = np.asarray(c.layer_logw_mu) + np.log(t_med / s.layer_median)
    sigma = np.asarray(c.layer_logw_sigma) * (np.log(t_p95 / t_med)
                                              / np.log(s.layer_p95 / s.layer_median))
    # The layers' lives and the compositions spread the strengths by themselves, and a window
    # cannot hold more than its part of the free atmosphere: a σ at SIGMA_RANGE's ends means
    # the target spread is out of reach, and the fit stops there.
    sigma = np.clip(sigma, *SIGMA_RANGE)
    # τ0 = 0.314 r0 / v̄: slower jets, longer τ0 (the ground wind dilutes the effect).
    jet = c.wind_jet_median_m_s * float((s.tau0_ms / gen.TAU0_MEDIAN_MS) ** 1.5)
    return replace(c, f1_median=f1, ln_j_gl_sigma=sg, ln_j_fa_sigma=sf, upper_share_median=up,

                   layer_logw_mu=tuple(float(v) for v in mu),
                   layer_logw_sigma=tuple(float(v) for v in sigma), wind_jet_median_m_s=jet)


def misfits(c: Any, s: SampleStatistics) -> dict[str, float]:
    """Misfit of every fitted statistic of a calibration sample, in units of its tolerance
    (≤ 1: met). The spreads are solved exactly for each f1 and are not listed."""
    from tomoscope.atmosphere import generator as gen
    from tomoscope.atmosphere import paranal_report

    t_med, t_p95 = paranal_report.layer_targets_of_free_atmosphere()
    out = {
        "median r0": abs(s.r0_m / gen.R0_MEDIAN_M - 1.0) / TOLERANCE["median"],
        "median theta0": abs(s.theta0_arcsec / gen.THETA0_MEDIAN_ARCSEC - 1.0)
        / TOLERANCE["median"],
        "median tau0": abs(s.tau0_ms / gen.TAU0_MEDIAN_MS - 1.0) / TOLERANCE["median"],
        "median-profile share below 600 m": abs(s.median_profile_shares[0]
                                                - gen.MEDIAN_PROFILE_SHARES[0][1])
        / TOLERANCE["share"],
    }
    lo, hi = SIGMA_RANGE
    for i in range(t_med.size):
        out[f"layer {i + 1} median"] = abs(s.layer_median[i] / t_med[i] - 1.0) / TOLERANCE["layer"]
        if lo < c.layer_logw_sigma[i] < hi:
            out[f"layer {i + 1} 95th percentile"] = (abs(s.layer_p95[i] / t_p95[i] - 1.0)
                                                     / TOLERANCE["layer"])
    return out


def calibration_step(c: Any) -> tuple[Any, SampleStatistics]:
    """Generate the calibration sample with constants ``c``; return the updated constants and
    the sample's statistics."""
    from tomoscope.atmosphere import generator as gen

    sample = gen.paranal_sample(n_nights=CAL_NIGHTS, profiles_per_night=CAL_PROFILES_PER_NIGHT,
                                seed=CAL_SEED, fitted=c)
    stats_ = sample_statistics(sample)
    return _step(c, stats_, eso_quartile_targets()), stats_


def fit_generator(start: Any = None, progress: Any = None) -> tuple[Any, int, float]:
    """Fixed-point iteration of the Paranal generator's fitted constants.

    Starts from the shipped constants unless ``start`` is given and stops at the first
    constants whose calibration sample meets every target (:func:`misfits` ≤ 1). Returns
    those constants, the number of samples drawn and their largest misfit;
    ``progress(i, misfit)`` is called per sample.
    """
    from tomoscope.atmosphere import generator as gen

    c = gen.FITTED if start is None else start
    worst = np.inf
    for i in range(1, MAX_ITERATIONS + 1):
        new, stats_ = calibration_step(c)
        worst = max(misfits(c, stats_).values())
        if progress is not None:
            progress(i, worst)
        if worst <= 1.0:
            return c, i, worst
        c = new
    return c, MAX_ITERATIONS, worst


def tiptop_constants() -> dict[str, float]:
    """The joint (r0, θ0) law fed to TipTop's model, from its published targets.

    ``LN_R0_SIGMA``: σ of ln r0 = 3/5 σ of ln Σ J, where a log-normal Σ J with that σ has
    ESO-258292's Q4/Q1 ratio of the quartile-mean Σ J ((r0 Q1 / r0 Q4)^(5/3)); closed form
    E[X | top quartile] / E[X | bottom quartile] = (1 - Φ(z₇₅ - σ)) / Φ(z₂₅ - σ).
    ``THETA0_R0_SLOPE``: d ln θ0 / d ln r0 between ESO's Q1 and Q4 profiles.
    ``THETA0_MEDIAN_ARCSEC``: Osborn et al. (2018)'s median θ0, first in priority.
    """
    from scipy.optimize import brentq
    from scipy.special import ndtr, ndtri

    from tomoscope.atmosphere import generator as gen

    eso = eso_quartile_targets()
    ratio = (eso.r0_m[0] / eso.r0_m[1]) ** (5.0 / 3.0)
    z25, z75 = ndtri(0.25), ndtri(0.75)
    sigma_j = brentq(lambda s: (1.0 - ndtr(z75 - s)) / ndtr(z25 - s) - ratio, 1e-3, 5.0,
                     xtol=1e-14)
    slope = np.log(eso.theta0_arcsec[0] / eso.theta0_arcsec[1]) / np.log(eso.r0_m[0]
                                                                         / eso.r0_m[1])
    return {"LN_R0_SIGMA": 0.6 * float(sigma_j), "THETA0_R0_SLOPE": float(slope),
            "THETA0_MEDIAN_ARCSEC": gen.THETA0_MEDIAN_ARCSEC}
