"""Synthetic Paranal-like Cn²(h) profile databases.

The real Stereo-SCIDAR database of ESO Paranal (Osborn et al. 2018, MNRAS 478, 825) is not public,
so tomoscope generates a stand-in that has its published statistics and, more importantly, its
physics: a strong ground layer, a smooth weak free-atmosphere background, and about five thin
free-atmosphere layers whose altitudes and strengths drift smoothly during a night, with
log-normal strengths that vary from profile to profile (the property that makes tomographic error
differ between profiles of equal r0, Farley et al. 2019, MNRAS 488, 213).

The joint structure follows Paranal's: the ground layer (Σ J below 1 km) and the free atmosphere
are drawn as two log-normals with their own spreads, the ground layer the more variable, nearly
independent, so that bad seeing is mostly a strong ground layer (ESO-258292's seeing quartiles);
the upper free atmosphere (layers above 5 km and the tropopause part of the background) has its
own share of the free atmosphere, which is what θ0 follows, without a long tail.

Every random quantity is a Gaussian latent variable mapped to its physical range. A latent is the
sum of a per-night offset and an Ornstein-Uhlenbeck process in time within the night, so values
drift smoothly from one profile to the next and nights differ. The model and the origin of every
constant are documented in ``docs/generator.md``; the statistics it is calibrated against
(DESIGN.md section 4) are compared with the generated ones by :func:`calibration_report`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit, logit, ndtr

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.profileset import ProfileSet

GENERATOR_VERSION = "2"
SOURCE_LABEL = f"synthetic-paranal v{GENERATOR_VERSION}"
DEFAULT_SEED = 20190213
"""Seed of the shipped default database (the date of Farley et al. 2019's acceptance is as good a
number as any; it only has to be fixed)."""

DEFAULT_N_NIGHTS = 83
DEFAULT_N_PROFILES = 10691
"""Size of the Stereo-SCIDAR database used by Farley et al. (2019): 10 691 profiles, 83 nights."""


def default_heights_m() -> NDArray[np.float64]:
    """The Stereo-SCIDAR altitude grid: 100 bins of 250 m from 0 to 24 750 m."""
    return np.arange(100, dtype=np.float64) * 250.0


# --- Calibration constants (see docs/generator.md for where each comes from) -----------------

GL_BOUNDARY_M = 1000.0
"""Altitude separating the ground layer from the free atmosphere (TipTop's statistical model)."""

# Ground layer and free atmosphere: two correlated log-normals, J_gl (Σ J below 1 km) and
# J_fa (Σ J at or above 1 km). f1 = J_gl / (J_gl + J_fa), so logit f1 = ln J_gl - ln J_fa is
# normal with median ln(J_GL_MEDIAN / J_FA_MEDIAN) and variance
# LN_J_GL_SIGMA² + LN_J_FA_SIGMA² - 2 RHO_GL_FA LN_J_GL_SIGMA LN_J_FA_SIGMA = F1_LOGIT_SIGMA².
F1_MEDIAN = 0.625
F1_LOGIT_SIGMA = 1.0
"""With F1_MEDIAN this puts the 1st and 99th percentiles of f1 at expit(logit(0.625) ∓ 2.326 σ)
= 0.140 and 0.945, the compromise between the published 0.13 (σ = 1.04) and 0.94 (σ = 0.96)."""
LN_J_GL_SIGMA = 0.80
"""σ of ln J_gl: the ground layer is the more variable part (bad seeing at Paranal is mostly a
strong ground layer). Set with LN_J_FA_SIGMA so that the seeing quartiles of a generated database
have ESO-258292's structure: Q4/Q1 total 4.4×, free atmosphere 2.8× (docs/generator.md)."""
LN_J_FA_SIGMA = 0.66
"""σ of ln J_fa, the free atmosphere at and above 1 km."""
RHO_GL_FA = float(
    (LN_J_GL_SIGMA**2 + LN_J_FA_SIGMA**2 - F1_LOGIT_SIGMA**2) / (2 * LN_J_GL_SIGMA * LN_J_FA_SIGMA)
)
"""Correlation of ln J_gl with ln J_fa, fixed by the two spreads and the spread of logit f1."""
J_TOTAL_MEDIAN = 3.3e-13
"""Target median Σ J in m^(1/3): r0 = 0.157 m at 500 nm (Osborn et al. 2018; DESIGN.md §1)."""


def _fa_median(total_median: float) -> float:
    """Median of J_fa for which Σ J = J_gl + J_fa has the median ``total_median``.

    With J_fa = m e^(σ_f z_f), J_gl = m (F1_MEDIAN / (1 - F1_MEDIAN)) e^(σ_g z_g), Σ J / m has a
    fixed law; its median x solves P(Σ J / m ≤ x) = 1/2, computed by Gauss-Hermite quadrature
    over z_g (z_f given z_g is normal), then m = total_median / x.
    """
    z, w = np.polynomial.hermite_e.hermegauss(160)
    w = w / w.sum()
    gl = F1_MEDIAN / (1.0 - F1_MEDIAN) * np.exp(LN_J_GL_SIGMA * z)
    sd = np.sqrt(1.0 - RHO_GL_FA**2)

    def cdf(x: float) -> float:
        rest = x - gl
        ok = rest > 0
        arg = (np.log(rest[ok]) / LN_J_FA_SIGMA - RHO_GL_FA * z[ok]) / sd
        return float(w[ok] @ ndtr(arg))

    lo, hi = 1e-3, 1e3
    for _ in range(200):  # bisection in log space, to far below float precision
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if cdf(mid) < 0.5 else (lo, mid)
    return total_median / float(np.sqrt(lo * hi))


J_FA_MEDIAN = _fa_median(J_TOTAL_MEDIAN)
"""Median J_fa in m^(1/3), so that the median of Σ J is J_TOTAL_MEDIAN (1.125e-13)."""
J_GL_MEDIAN = J_FA_MEDIAN * F1_MEDIAN / (1.0 - F1_MEDIAN)
# Share of the below-1-km turbulence in the lowest bin: logit-normal.
G0_MEDIAN = 0.70
G0_LOGIT_SIGMA = 0.5
GL_SCALE_HEIGHT_MEDIAN_M = 300.0
"""e-folding height of the rest of the ground layer over the bins between the lowest and 1 km."""
GL_SCALE_HEIGHT_LN_SIGMA = 0.3

# Free atmosphere: background + five thin layers as a log-normal composition.
LAYER_WINDOWS_M = (
    (1000.0, 4000.0),
    (3000.0, 7000.0),
    (5000.0, 10000.0),
    (10000.0, 17000.0),
    (17000.0, 25000.0),
)
LAYER_ALTITUDE_MEDIAN_M = (1600.0, 3500.0, 6900.0, 13000.0, 17900.0)
LAYER_ALTITUDE_LOGIT_SIGMA = 1.0
"""Spread of a layer's altitude inside its window (in logit units: a layer spends most of its
time in the middle half of the window but visits the edges). Not published: a modelling choice."""
LAYER_FWHM_RANGE_M = (800.0, 1600.0)
"""Thin-layer FWHM, uniform in this range (TipTop's statistical model)."""
LAYER_LOGW_MU = (-1.579, -1.734, -4.656, -4.271, -6.519)
LAYER_LOGW_SIGMA = (2.453, 1.429, 2.095, 1.618, 1.178)
"""ln-weights of the thin layers in the composition of their part of the free atmosphere; fitted
so that the layer strengths as fractions of Σ J have the published medians (3.0, 2.4, 3.0, 4.3,
0.4 %) and 95th percentiles (26, 20, 21, 21, 2.8 %); see docs/generator.md for the fit."""
BACKGROUND_LOGW_MU = (-2.3, -3.768)
BACKGROUND_LOGW_SIGMA = 0.5
"""ln-weights of the smooth background's lower part (exponential decay above 1 km, in the lower
composition) and of its tropopause bump (in the upper one). The lower part is a modelling choice
(the ESO 35-layer profiles hold their smooth free-atmosphere turbulence at the tropopause); the
bump is fitted with the layers to a median background share of 31 % of the free atmosphere."""
UPPER_LAYERS = (2, 3, 4)
"""Thin layers (0-based) in the upper part of the free atmosphere: 5-10, 10-17, 17-25 km."""
UPPER_SHARE_MEDIAN = 0.70
UPPER_SHARE_LOGIT_SIGMA = 0.9
"""Share of J_fa in the upper part (layers 3-5 and the tropopause bump): logit-normal. Drawn for
itself rather than left to the composition, so that a strong low layer does not empty the upper
atmosphere (which gave θ0 a long tail); see docs/generator.md."""
UPPER_VS_FA = 0.95
"""Correlation of logit(upper share) with -ln J_fa: when the free atmosphere is strong it is
strong mostly low down, so J above 10 km varies less than J_fa (ESO-258292: from Q1 to Q4 J above
10 km grows 1.4× while J_fa grows 2.8×). The upper atmosphere follows the synoptic weather, the
lower free atmosphere the boundary layer."""
RHO_LAYERS = 0.4
"""Correlation between the latent ln-weights of any two thin layers. The composition's
normalisation makes the layers of one part compete (negative correlation); 0.4 leaves the
observed correlations of the layer strengths weak (|ρ| < 0.3), as in the data (TipTop's R_p:
-0.07 to 0.24)."""

# Shape of the smooth background above 1 km: exponential decay plus a broad tropopause bump.
BG_SCALE_HEIGHT_MEDIAN_M = 2500.0
BG_SCALE_HEIGHT_LN_SIGMA = 0.3
BG_TROPOPAUSE_WIDTH_M = 3000.0

# Winds: Bufton (1973, Appl. Opt. 12, 1785) profile v(h) = v_g + v_j exp(-((h - h_j)/T)²).
WIND_GROUND_MEDIAN_M_S = 6.0
WIND_GROUND_LN_SIGMA = 0.4
WIND_JET_MEDIAN_M_S = 23.5
"""Jet-stream peak speed: fitted to the median τ0 of 4.18 ms (Osborn et al. 2018)."""
WIND_JET_LN_SIGMA = 0.35
WIND_JET_ALTITUDE_M = 12000.0
WIND_JET_ALTITUDE_SIGMA_M = 1500.0
WIND_JET_THICKNESS_M = 4800.0
"""Bufton's T = 4.8 km."""

# Time structure.
NIGHT_HOURS_RANGE = (5.0, 11.0)
"""Length of the observed part of a night, uniform: counts per night are proportional to it."""
CAMPAIGN_NIGHTS_RANGE = (3, 8)
CAMPAIGN_GAP_DAYS_RANGE = (18, 60)
FIRST_NIGHT = "2016-04-20"
"""Stereo-SCIDAR campaigns at Paranal started in April 2016 (Osborn et al. 2018)."""
NIGHT_START_UTC_HOURS = (23.0, 24.5)
"""Start of a night's sequence, uniform (evening twilight at Paranal, UTC-4)."""


@dataclass(frozen=True)
class _Latent:
    """One family of latent Gaussian processes: correlation time and share of nightly variance."""

    name: str
    size: int
    tau_s: float
    night_share: float


# Correlation times and the share of the variance that is night-to-night (the rest drifts within
# the night). Paranal turbulence changes on time scales of tens of minutes to hours
# (Osborn et al. 2018 show hour-long drifts of layers); the values are modelling choices.
_LATENTS = (
    _Latent("ln_jg", 1, 5400.0, 0.5),
    _Latent("ln_jf", 1, 7200.0, 0.6),
    _Latent("g0", 1, 3600.0, 0.5),
    _Latent("gl_height", 1, 7200.0, 0.5),
    _Latent("bg_w", 2, 3600.0, 0.5),
    _Latent("upper", 1, 5400.0, 0.5),
    _Latent("layer_w", 5, 7200.0, 0.3),
    _Latent("layer_h", 5, 10800.0, 0.6),
    _Latent("layer_fwhm", 5, 10800.0, 0.6),
    _Latent("bg_height", 1, 10800.0, 0.8),
    _Latent("wind_g", 1, 7200.0, 0.7),
    _Latent("wind_j", 1, 10800.0, 0.8),
    _Latent("jet_h", 1, 10800.0, 0.8),
)


@dataclass(frozen=True)
class ThinLayers:
    """The generator's thin free-atmosphere layers (truth, for calibration and tests).

    Attributes
    ----------
    heights_m : (n_profiles, 5) centre altitude of each layer in metres.
    fwhm_m : (n_profiles, 5) full width at half maximum in metres.
    fraction : (n_profiles, 5) layer strength as a fraction of the profile's Σ J.
    background_fraction : (n_profiles,) share of the free-atmosphere Σ J in the smooth background.
    """

    heights_m: NDArray[np.float64]
    fwhm_m: NDArray[np.float64]
    fraction: NDArray[np.float64]
    background_fraction: NDArray[np.float64]


@dataclass(frozen=True)
class ParanalSample:
    """A generated database and the model parameters it was drawn from."""

    profiles: ProfileSet
    layers: ThinLayers


def generate_paranal(
    n_nights: int = DEFAULT_N_NIGHTS,
    profiles_per_night: int | None = None,
    n_profiles: int | None = None,
    seed: int = DEFAULT_SEED,
    heights_m: ArrayLike | None = None,
) -> ProfileSet:
    """Generate a synthetic Paranal-like database of Cn²(h) profiles.

    Parameters
    ----------
    n_nights : int
        Number of nights (default 83).
    profiles_per_night : int, optional
        Profiles in every night. Without it, ``n_profiles`` are shared among the nights in
        proportion to random night lengths (5-11 h at a constant cadence per night).
    n_profiles : int, optional
        Total number of profiles (default 10 691); not allowed together with
        ``profiles_per_night`` unless equal to ``n_nights * profiles_per_night``.
    seed : int
        Seed of the ``numpy.random.Generator(PCG64)`` stream: same seed, same database.
    heights_m : array (L,), optional
        Altitude grid in metres (default :func:`default_heights_m`). Needs at least one bin below
        and one at or above 1 km.

    Returns
    -------
    ProfileSet
        ``cn2dh`` (P, L) in m^(1/3), wind speeds (P, L) in m/s, meta with ids ``Nnn-kkkk``,
        ISO-8601 UTC times, night labels ``YYYY-MM-DD`` (local date of the evening) and source
        ``synthetic-paranal v2``.
    """
    return paranal_sample(n_nights, profiles_per_night, n_profiles, seed, heights_m).profiles


def paranal_sample(
    n_nights: int = DEFAULT_N_NIGHTS,
    profiles_per_night: int | None = None,
    n_profiles: int | None = None,
    seed: int = DEFAULT_SEED,
    heights_m: ArrayLike | None = None,
) -> ParanalSample:
    """As :func:`generate_paranal`, also returning the thin-layer parameters drawn."""
    h = default_heights_m() if heights_m is None else np.asarray(heights_m, dtype=float)
    _check_grid(h)
    counts = _check_counts(n_nights, profiles_per_night, n_profiles)
    rng = np.random.Generator(np.random.PCG64(seed))

    # Night structure: lengths, counts, cadence, dates, start times.
    night_hours = rng.uniform(*NIGHT_HOURS_RANGE, size=n_nights)
    if counts is None:
        counts = _share(DEFAULT_N_PROFILES if n_profiles is None else n_profiles, night_hours)
    cadence_s = night_hours * 3600.0 / np.maximum(counts, 1)
    dates = _night_dates(rng, n_nights)
    start_h = rng.uniform(*NIGHT_START_UTC_HOURS, size=n_nights)

    night_idx = np.repeat(np.arange(n_nights), counts)
    step_idx = np.concatenate([np.arange(c) for c in counts])
    z = _latent_processes(rng, counts, cadence_s, night_idx, step_idx)

    # Ground layer and free atmosphere, separate log-normals correlated by RHO_GL_FA.
    z_g = z["ln_jg"][:, 0]
    z_f = RHO_GL_FA * z_g + np.sqrt(1.0 - RHO_GL_FA**2) * z["ln_jf"][:, 0]
    j_low = J_GL_MEDIAN * np.exp(LN_J_GL_SIGMA * z_g)
    j_free = J_FA_MEDIAN * np.exp(LN_J_FA_SIGMA * z_f)
    j_total = j_low + j_free
    g0 = expit(logit(G0_MEDIAN) + G0_LOGIT_SIGMA * z["g0"][:, 0])
    gl_height = GL_SCALE_HEIGHT_MEDIAN_M * np.exp(GL_SCALE_HEIGHT_LN_SIGMA * z["gl_height"][:, 0])

    low = h < GL_BOUNDARY_M
    cn2dh = np.zeros((len(night_idx), h.size))
    rest = np.flatnonzero(low)[1:]
    if rest.size:
        shape = np.exp(-(h[rest][None, :] - h[0]) / gl_height[:, None])
        shape /= shape.sum(axis=1, keepdims=True)
        cn2dh[:, 0] = g0 * j_low
        cn2dh[:, rest] = ((1.0 - g0) * j_low)[:, None] * shape
    else:
        cn2dh[:, 0] = j_low

    # Free atmosphere: an upper part (layers 3-5 and the tropopause bump of the background) with
    # a logit-normal share of J_fa, and a lower part (layers 1-2 and the lower background); each
    # a log-normal composition of its components.
    up_logit = -UPPER_VS_FA * z_f + np.sqrt(1.0 - UPPER_VS_FA**2) * z["upper"][:, 0]
    s_up = expit(logit(UPPER_SHARE_MEDIAN) + UPPER_SHARE_LOGIT_SIGMA * up_logit)
    mix = _equicorrelated_cholesky(5, RHO_LAYERS)
    z_w = z["layer_w"] @ mix.T
    w_layers = np.exp(np.asarray(LAYER_LOGW_MU) + np.asarray(LAYER_LOGW_SIGMA) * z_w)
    w_bg = np.exp(np.asarray(BACKGROUND_LOGW_MU) + BACKGROUND_LOGW_SIGMA * z["bg_w"])
    upper = np.zeros(5, dtype=bool)
    upper[list(UPPER_LAYERS)] = True
    w_lo = w_bg[:, 0] + w_layers[:, ~upper].sum(axis=1)
    w_up = w_bg[:, 1] + w_layers[:, upper].sum(axis=1)
    part = np.where(upper[None, :], (j_free * s_up / w_up)[:, None],
                    (j_free * (1.0 - s_up) / w_lo)[:, None])
    layer_j = part * w_layers
    bg_lo_j = j_free * (1.0 - s_up) * w_bg[:, 0] / w_lo
    bg_up_j = j_free * s_up * w_bg[:, 1] / w_up
    bg_share = (bg_lo_j + bg_up_j) / j_free

    lo, hi = np.asarray(LAYER_WINDOWS_M).T
    med = np.asarray(LAYER_ALTITUDE_MEDIAN_M)
    layer_h = lo + (hi - lo) * expit(
        logit((med - lo) / (hi - lo)) + LAYER_ALTITUDE_LOGIT_SIGMA * z["layer_h"]
    )
    fw_lo, fw_hi = LAYER_FWHM_RANGE_M
    layer_fwhm = fw_lo + (fw_hi - fw_lo) * ndtr(z["layer_fwhm"])

    free = ~low
    hf = h[free]
    edges = _bin_edges(h)[np.flatnonzero(free)[0]:]
    # The tropopause bump of the background follows the jet stream.
    jet_h = WIND_JET_ALTITUDE_M + WIND_JET_ALTITUDE_SIGMA_M * z["jet_h"][:, 0]
    bg_scale = BG_SCALE_HEIGHT_MEDIAN_M * np.exp(BG_SCALE_HEIGHT_LN_SIGMA * z["bg_height"][:, 0])
    bg_lo = np.exp(-(hf[None, :] - hf[0]) / bg_scale[:, None])
    bg_up = np.exp(-0.5 * ((hf[None, :] - jet_h[:, None]) / BG_TROPOPAUSE_WIDTH_M) ** 2)
    bg_lo /= bg_lo.sum(axis=1, keepdims=True)
    bg_up /= bg_up.sum(axis=1, keepdims=True)
    cn2dh[:, free] = bg_lo_j[:, None] * bg_lo + bg_up_j[:, None] * bg_up
    cn2dh[:, free] += _gaussian_layers(layer_h, layer_fwhm, layer_j, edges)

    wind = _winds(h, z, jet_h)
    meta = _meta(dates, start_h, cadence_s, counts, night_idx, step_idx)
    profiles = ProfileSet(h, cn2dh, meta, wind)
    layers = ThinLayers(
        heights_m=layer_h,
        fwhm_m=layer_fwhm,
        fraction=layer_j / j_total[:, None],
        background_fraction=bg_share,
    )
    return ParanalSample(profiles, layers)


def _check_grid(h: NDArray[np.float64]) -> None:
    if h.ndim != 1 or h.size < 2:
        raise ValueError("heights_m: needs at least two altitudes")
    if not np.all(np.isfinite(h)) or np.any(np.diff(h) <= 0) or h[0] < 0:
        raise ValueError("heights_m: altitudes must be finite, >= 0 and strictly increasing")
    if not (h[0] < GL_BOUNDARY_M <= h[-1]):
        raise ValueError("heights_m: needs bins both below and at or above 1000 m")


def _check_counts(
    n_nights: int, profiles_per_night: int | None, n_profiles: int | None
) -> NDArray[np.int64] | None:
    if int(n_nights) != n_nights or n_nights < 1:
        raise ValueError(f"n_nights: must be a positive integer, got {n_nights}")
    if profiles_per_night is not None:
        if int(profiles_per_night) != profiles_per_night or profiles_per_night < 1:
            raise ValueError(
                f"profiles_per_night: must be a positive integer, got {profiles_per_night}"
            )
        if n_profiles is not None and n_profiles != n_nights * profiles_per_night:
            raise ValueError(
                "n_profiles: conflicts with n_nights * profiles_per_night "
                f"({n_nights} * {profiles_per_night} != {n_profiles})"
            )
        return np.full(n_nights, int(profiles_per_night), dtype=np.int64)
    total = DEFAULT_N_PROFILES if n_profiles is None else n_profiles
    if int(total) != total or total < n_nights:
        raise ValueError(f"n_profiles: must be an integer >= n_nights ({n_nights}), got {total}")
    return None


def _share(total: int, weights: NDArray[np.float64]) -> NDArray[np.int64]:
    """Split ``total`` into integer counts >= 1 proportional to ``weights`` (largest remainder)."""
    n = weights.size
    quota = (total - n) * weights / weights.sum()
    counts = np.floor(quota).astype(np.int64)
    left = int(total - n - counts.sum())
    order = np.argsort(-(quota - counts), kind="stable")
    counts[order[:left]] += 1
    return counts + 1


def _night_dates(rng: np.random.Generator, n_nights: int) -> NDArray[np.datetime64]:
    """Nights in campaigns of consecutive nights separated by gaps, from FIRST_NIGHT."""
    days: list[int] = []
    day = 0
    while len(days) < n_nights:
        length = int(rng.integers(CAMPAIGN_NIGHTS_RANGE[0], CAMPAIGN_NIGHTS_RANGE[1] + 1))
        days.extend(range(day, day + length))
        day += length + int(rng.integers(*CAMPAIGN_GAP_DAYS_RANGE))
    return np.datetime64(FIRST_NIGHT, "D") + np.asarray(days[:n_nights])


def _latent_processes(
    rng: np.random.Generator,
    counts: NDArray[np.int64],
    cadence_s: NDArray[np.float64],
    night_idx: NDArray[np.intp],
    step_idx: NDArray[np.intp],
    latents: tuple[_Latent, ...] = _LATENTS,
) -> dict[str, NDArray[np.float64]]:
    """Standard-normal latents per profile: √s · (night offset) + √(1-s) · OU(τ) within the night.

    The Ornstein-Uhlenbeck process is sampled exactly on the night's cadence Δt:
    x[n+1] = ρ x[n] + √(1-ρ²) ε, ρ = exp(-Δt/τ), started from its stationary law, so every
    latent is N(0, 1) for every profile and its autocorrelation is exp(-|t - t'|/τ).
    """
    n_nights, n_steps = counts.size, int(counts.max())
    sizes = [lat.size for lat in latents]
    k = sum(sizes)
    tau = np.repeat([lat.tau_s for lat in latents], sizes)
    share = np.repeat([lat.night_share for lat in latents], sizes)
    night = rng.standard_normal((n_nights, k))
    eps = rng.standard_normal((n_steps, n_nights, k))
    rho = np.exp(-cadence_s[:, None] / tau[None, :])
    kick = np.sqrt(1.0 - rho**2)
    ou = np.empty_like(eps)
    ou[0] = eps[0]
    for n in range(1, n_steps):
        ou[n] = rho * ou[n - 1] + kick * eps[n]
    z = np.sqrt(share) * night[night_idx] + np.sqrt(1.0 - share) * ou[step_idx, night_idx]
    out: dict[str, NDArray[np.float64]] = {}
    start = 0
    for lat in latents:
        out[lat.name] = z[:, start:start + lat.size]
        start += lat.size
    return out


def _equicorrelated_cholesky(n: int, rho: float) -> NDArray[np.float64]:
    c = np.full((n, n), rho) + (1.0 - rho) * np.eye(n)
    return np.asarray(np.linalg.cholesky(c), dtype=np.float64)


def _bin_edges(h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Edges of the bins centred on the grid altitudes (half spacing beyond the ends)."""
    mid = 0.5 * (h[1:] + h[:-1])
    return np.concatenate([[h[0] - (mid[0] - h[0])], mid, [h[-1] + (h[-1] - mid[-1])]])


def _gaussian_layers(
    centre_m: NDArray[np.float64],
    fwhm_m: NDArray[np.float64],
    j: NDArray[np.float64],
    edges: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Gaussian layers integrated over the bins between ``edges``, renormalised to the grid.

    A layer near the 1 km boundary or the top of the grid keeps its whole strength J on the
    free-atmosphere bins (its tail beyond them is folded back by the renormalisation), so the
    ground-layer fraction and the layer strengths stay exactly as drawn.
    """
    sigma = fwhm_m / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    centre = np.clip(centre_m, edges[0], edges[-1])
    cdf = ndtr((edges[None, None, :] - centre[..., None]) / sigma[..., None])
    mass = np.diff(cdf, axis=-1)
    mass /= mass.sum(axis=-1, keepdims=True)
    return np.einsum("pl,plb->pb", j, mass)


def _winds(
    h: NDArray[np.float64], z: dict[str, NDArray[np.float64]], jet_h: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Bufton wind profile v(h) = v_g + v_j exp(-((h - h_j)/T)²) in m/s, per profile."""
    v_g = WIND_GROUND_MEDIAN_M_S * np.exp(WIND_GROUND_LN_SIGMA * z["wind_g"][:, 0])
    v_j = WIND_JET_MEDIAN_M_S * np.exp(WIND_JET_LN_SIGMA * z["wind_j"][:, 0])
    shape = np.exp(-(((h[None, :] - jet_h[:, None]) / WIND_JET_THICKNESS_M) ** 2))
    return np.asarray(v_g[:, None] + v_j[:, None] * shape)


def _meta(
    dates: NDArray[np.datetime64],
    start_h: NDArray[np.float64],
    cadence_s: NDArray[np.float64],
    counts: NDArray[np.int64],
    night_idx: NDArray[np.intp],
    step_idx: NDArray[np.intp],
) -> pd.DataFrame:
    width = max(2, len(str(counts.size)))
    kwidth = max(4, len(str(int(counts.max()))))
    offset_s = np.round(start_h[night_idx] * 3600.0 + step_idx * cadence_s[night_idx])
    times = dates[night_idx].astype("datetime64[s]") + offset_s.astype(np.int64)
    time_str = np.char.add(np.datetime_as_string(times, unit="s"), "Z")
    ids = [f"N{n + 1:0{width}d}-{k + 1:0{kwidth}d}"
           for n, k in zip(night_idx, step_idx, strict=True)]
    return pd.DataFrame({
        "id": ids,
        "time": time_str,
        "night": np.datetime_as_string(dates, unit="D")[night_idx],
        "source": SOURCE_LABEL,
    })


# --- Calibration report ------------------------------------------------------------------------


class CalibrationRow(NamedTuple):
    """One line of the calibration report: a published statistic and its generated value.

    ``target`` is None where nothing is published (spreads reported for information).
    """

    quantity: str
    target: float | None
    generated: float


def calibration_report(
    profiles: ProfileSet, layers: ThinLayers | None = None
) -> list[CalibrationRow]:
    """Published Paranal statistics (DESIGN.md section 4) beside those of ``profiles``.

    Parameters
    ----------
    profiles : ProfileSet
        Any database (generated or imported).
    layers : ThinLayers, optional
        The generator's thin-layer parameters (:func:`paranal_sample`); without them the
        rows on thin-layer altitudes and strengths and on the background share are left out,
        since they cannot be read unambiguously off binned profiles.

    Returns
    -------
    list of CalibrationRow
        (quantity, target, generated); fractions in [0, 1], r0 in m, θ0 and seeing in arcsec,
        τ0 in ms, altitudes in km, layer strengths in % of Σ J.
    """
    par = profiles.parameters()
    j, h = profiles.cn2dh, profiles.heights_m
    rows = [
        CalibrationRow("median r0 [m]", 0.157, float(np.median(par["r0_m"]))),
        CalibrationRow("median seeing [arcsec]", 0.64, float(np.median(par["seeing_arcsec"]))),
        CalibrationRow("median theta0 [arcsec]", 1.75, float(np.median(par["theta0_arcsec"]))),
    ]
    tau = par["tau0_ms"].to_numpy()
    if np.isfinite(tau).any():
        rows.append(CalibrationRow("median tau0 [ms]", 4.18, float(np.nanmedian(tau))))
    for name, col in (("r0 [m]", "r0_m"), ("theta0 [arcsec]", "theta0_arcsec"),
                      ("tau0 [ms]", "tau0_ms")):
        v = par[col].to_numpy()
        if np.isfinite(v).any():
            p5, p95 = np.nanpercentile(v, [5, 95])
            rows.append(CalibrationRow(f"{name} 5th percentile", None, float(p5)))
            rows.append(CalibrationRow(f"{name} 95th percentile", None, float(p95)))
    f1 = prof.ground_fraction(j, h, 1000.0)
    p1, p50, p99 = np.percentile(f1, [1, 50, 99])
    rows += [
        CalibrationRow("fraction below 1 km: median", 0.625, float(p50)),
        CalibrationRow("fraction below 1 km: 1st percentile", 0.13, float(p1)),
        CalibrationRow("fraction below 1 km: 99th percentile", 0.94, float(p99)),
    ]
    low = j[:, h < 1000.0].sum(axis=1)
    rows.append(CalibrationRow("share of the below-1-km turbulence in the lowest bin: median",
                               0.70, float(np.median(j[:, 0] / low))))
    mean_profile = j.mean(axis=0)
    median_profile = np.median(j, axis=0)
    for below, target in ((600.0, 0.40), (2000.0, 0.50)):
        label = f"fraction below {below / 1000:g} km"
        rows += [
            CalibrationRow(f"{label}: mean profile", target,
                           float(prof.ground_fraction(mean_profile, h, below))),
            CalibrationRow(f"{label}: median profile", target,
                           float(prof.ground_fraction(median_profile, h, below))),
            CalibrationRow(f"{label}: per-profile median", None,
                           float(np.median(prof.ground_fraction(j, h, below)))),
        ]
    if layers is not None:
        rows.append(CalibrationRow("background share of the free atmosphere: median", 0.31,
                                   float(np.median(layers.background_fraction))))
        for i in range(5):
            lo, hi = LAYER_WINDOWS_M[i]
            tag = f"layer {i + 1} ({lo / 1000:g}-{hi / 1000:g} km)"
            frac = layers.fraction[:, i] * 100.0
            rows += [
                CalibrationRow(f"{tag}: median altitude [km]", PUBLISHED_LAYER_ALTITUDE_KM[i],
                               float(np.median(layers.heights_m[:, i])) / 1000.0),
                CalibrationRow(f"{tag}: median strength [%]", PUBLISHED_LAYER_MEDIAN_PERCENT[i],
                               float(np.median(frac))),
                CalibrationRow(f"{tag}: 95th pct strength [%]", PUBLISHED_LAYER_P95_PERCENT[i],
                               float(np.percentile(frac, 95))),
            ]
    return rows


PUBLISHED_LAYER_ALTITUDE_KM = (1.6, 3.5, 6.9, 13.0, 17.9)
PUBLISHED_LAYER_MEDIAN_PERCENT = (3.0, 2.4, 3.0, 4.3, 0.4)
PUBLISHED_LAYER_P95_PERCENT = (26.0, 20.0, 21.0, 21.0, 2.8)
"""TipTop's statistical model of the 2016-2021 Stereo-SCIDAR data (DESIGN.md section 4)."""


def format_calibration_report(rows: list[CalibrationRow]) -> str:
    """The report as an aligned text table: quantity, target, generated, generated/target."""
    width = max(len(r.quantity) for r in rows)
    lines = [f"{'quantity':<{width}}  {'target':>9}  {'generated':>9}  {'ratio':>6}"]
    lines.append("-" * len(lines[0]))
    for r in rows:
        target = "-" if r.target is None else f"{r.target:.4g}"
        ratio = "" if r.target is None or r.target == 0 else f"{r.generated / r.target:.3f}"
        lines.append(f"{r.quantity:<{width}}  {target:>9}  {r.generated:>9.4g}  {ratio:>6}")
    return "\n".join(lines)
