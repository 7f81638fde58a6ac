"""Synthetic Paranal-like Cn²(h) profile databases.

The real Stereo-SCIDAR database of ESO Paranal (Osborn et al. 2018, MNRAS 478, 825) is not public,
so tomoscope generates a stand-in that has its published statistics and, more importantly, its
physics: a strong ground layer with a fast component, a smooth free-atmosphere background, and
thin free-atmosphere layers that form, drift in altitude and dissipate within a night, their
number varying from profile to profile, with log-normal strengths (the property that makes
tomographic error differ between profiles of equal r0, Farley et al. 2019, MNRAS 488, 213).

The joint structure follows Paranal's: the ground layer (Σ J below 1 km) and the free atmosphere
are two correlated log-normals, the ground layer the more variable, and bad seeing brings a
stronger free atmosphere, mostly low down (ESO-258292's seeing quartiles), so that r0 tells
something about the tomographic error beyond θ0; the upper free atmosphere (layers above 5 km and
the tropopause part of the background) has its own share of the free atmosphere, which is what θ0
follows, without a long tail.

Every continuous random quantity is a Gaussian latent variable mapped to its physical range. A
latent is the sum of a per-night offset and an Ornstein-Uhlenbeck process in time within the
night, so values drift smoothly from one profile to the next and nights differ. The model, the
priority of the published sources and the origin of every constant are documented in
``docs/generator.md``; ``tools/calibrate.py`` re-derives the fitted constants and
:func:`tomoscope.atmosphere.paranal_report.calibration_report` compares the published
statistics with the generated ones.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import expit, logit, ndtr

from tomoscope.atmosphere import nights
from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.layers import (
    LAYER_WINDOWS_M,
    LayerLives,
    ThinLayers,
    bin_edges,
    gaussian_layers,
    layer_lives,
    live_pairs,
    thin_layers,
)
from tomoscope.atmosphere.profileset import ProfileSet

GENERATOR_VERSION = "3"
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
# Published targets, in the order of priority of docs/generator.md: the Stereo-SCIDAR data at
# Paranal (Osborn et al. 2018) first, TipTop's model of the 2016-2021 Stereo-SCIDAR data second,
# ESO-258292's seeing-quartile trends, as ratios, third.

R0_MEDIAN_M = 0.157
"""Median r0 at 500 nm (Osborn et al. 2018: median seeing 0.64″)."""
THETA0_MEDIAN_ARCSEC = 1.75
TAU0_MEDIAN_MS = 4.18
"""Median θ0 and τ0 (Osborn et al. 2018)."""
MEDIAN_PROFILE_SHARES = ((600.0, 0.40), (2000.0, 0.50))
"""(altitude in m, share of Σ J below it) of the bin-wise median profile (Osborn et al. 2018:
40 % below 600 m, 50 % below 2 km, read off the median profile's cumulative distribution)."""

GL_BOUNDARY_M = 1000.0
"""Altitude separating the ground layer from the free atmosphere (TipTop's statistical model)."""
J_TOTAL_MEDIAN = float(prof.cn2dh_total_from_r0(R0_MEDIAN_M))
"""Median Σ J in m^(1/3): the one of r0 = 0.157 m at 500 nm (3.276e-13)."""

# Ground layer and free atmosphere: two correlated log-normals, J_gl (Σ J below 1 km) and
# J_fa (Σ J at or above 1 km); f1 = J_gl / (J_gl + J_fa), logit f1 = ln J_gl - ln J_fa.
RHO_GL_FA = 0.5
"""Correlation of ln J_gl with ln J_fa. Bad seeing brings a stronger free atmosphere: with the
two nearly independent, the seeing is mostly the ground layer and r0 tells little about the
free atmosphere beyond θ0. A modelling choice (the scan is in docs/generator.md); the two
spreads are then fitted to ESO-258292's seeing-quartile ratios."""
F1_MEDIAN = 0.31123
"""Median of the fraction below 1 km; fitted so that the bin-wise median profile has 40 % of its
Σ J below 600 m (Osborn et al. 2018; tools/calibrate.py)."""
LN_J_GL_SIGMA = 1.00179
LN_J_FA_SIGMA = 0.46482
"""σ of ln J_gl and ln J_fa, fitted (with RHO_GL_FA and F1_MEDIAN) so that the seeing quartiles
of the two log-normals have ESO-258292's Q4/Q1 ratios: Σ J 4.34×, free atmosphere 2.81×."""
GL_FAST_SHARE = 0.3
GL_FAST_TAU_S = 600.0
"""Share of the variance of ln J_gl in a fast component (correlation time 10 min): the ground
layer changes faster than the free atmosphere (Osborn et al. 2018's sequences). The free
atmosphere is tied to the slow part only. Modelling choices."""
# Share of the below-1-km turbulence in the lowest bin: logit-normal.
G0_MEDIAN = 0.70
G0_LOGIT_SIGMA = 0.5
GL_SCALE_HEIGHT_MEDIAN_M = 300.0
"""e-folding height of the rest of the ground layer over the bins between the lowest and 1 km."""
GL_SCALE_HEIGHT_LN_SIGMA = 0.3

# Free atmosphere: a smooth background and thin layers that form, drift and dissipate (their
# windows, lives and widths are in tomoscope.atmosphere.layers; their fitted weights are here).
LAYER_LOGW_MU = (-3.7172, -3.6259, -1.7405, -1.3636, -2.6438)
LAYER_LOGW_SIGMA = (2.5, 1.9447, 2.5, 2.5, 0.05)
"""ln of a layer's peak weight in the composition of its part of the free atmosphere; fitted
(tools/calibrate.py) so that the strength of each window (the sum of its live layers) as a
fraction of the free atmosphere has TipTop's medians and 95th percentiles (3.0, 2.4, 3.0, 4.3,
0.4 % and 26, 20, 21, 21, 2.8 % of Σ J at TipTop's median ground fraction 0.625, i.e. 8.0, 6.4,
8.0, 11.5, 1.1 % and 69, 53, 56, 56, 7.5 % of the free atmosphere)."""
BACKGROUND_LOGW_MU = (-2.3, -3.768)
BACKGROUND_LOGW_SIGMA = 0.5
"""ln-weights of the smooth background's lower part (exponential decay above 1 km, in the lower
composition) and of its tropopause bump (in the upper one): the reference weights of the two
compositions, against which the layer weights are fitted."""
UPPER_LAYERS = (2, 3, 4)
"""Thin-layer windows (0-based) in the upper part of the free atmosphere: 5-10, 10-17, 17-25 km."""
UPPER_SHARE_MEDIAN = 0.35883
"""Median share of J_fa in the upper part (layers 3-5 and the tropopause bump), logit-normal;
fitted to the median θ0 of 1.75″ (Osborn et al. 2018)."""
UPPER_SHARE_LOGIT_SIGMA = 0.6
UPPER_VS_FA = 0.9
"""Correlation of logit(upper share) with -ln J_fa: when the free atmosphere is strong it is
strong mostly low down, so J above 10 km grows less than J_fa from the best to the worst seeing
quartile (ESO-258292: 1.42× against 2.8×). A modelling choice: ESO's 1.42× is out of this
model's reach (1.6× at 0.98), 0.9 keeps it within 1.2-2× (docs/generator.md)."""

# Shape of the smooth background above 1 km: exponential decay plus a broad tropopause bump.
BG_SCALE_HEIGHT_MEDIAN_M = 4000.0
"""Median e-folding height of the lower background above 1 km. A modelling choice that puts the
bin-wise median profile's share below 2 km near Osborn et al. (2018)'s 50 %: fitted as well, it
and the upper share trade off along a valley (θ0 and both shares unchanged) and the iteration
drifts (docs/generator.md)."""
BG_SCALE_HEIGHT_LN_SIGMA = 0.3
BG_TROPOPAUSE_WIDTH_M = 3000.0

# Winds: Bufton (1973, Appl. Opt. 12, 1785) profile v(h) = v_g + v_j exp(-((h - h_j)/T)²).
WIND_GROUND_MEDIAN_M_S = 6.0
WIND_GROUND_LN_SIGMA = 0.4
WIND_JET_MEDIAN_M_S = 22.210
"""Jet-stream peak speed: fitted to the median τ0 of 4.18 ms (Osborn et al. 2018)."""
WIND_JET_LN_SIGMA = 0.35
WIND_JET_ALTITUDE_M = 12000.0
WIND_JET_ALTITUDE_SIGMA_M = 1500.0
WIND_JET_THICKNESS_M = 4800.0
"""Bufton's T = 4.8 km."""


@dataclass(frozen=True)
class Fitted:
    """The constants :mod:`tools/calibrate.py` fits to their published targets.

    The module constants of the same names are the shipped values; the calibration evaluates
    the generator with trial values through ``paranal_sample(..., fitted=...)``.
    """

    f1_median: float = F1_MEDIAN
    ln_j_gl_sigma: float = LN_J_GL_SIGMA
    ln_j_fa_sigma: float = LN_J_FA_SIGMA
    upper_share_median: float = UPPER_SHARE_MEDIAN
    layer_logw_mu: tuple[float, ...] = LAYER_LOGW_MU
    layer_logw_sigma: tuple[float, ...] = LAYER_LOGW_SIGMA
    wind_jet_median_m_s: float = WIND_JET_MEDIAN_M_S

    @property
    def j_fa_median(self) -> float:
        """Median J_fa for which the median Σ J is J_TOTAL_MEDIAN (:func:`fa_median`)."""
        return fa_median(J_TOTAL_MEDIAN, self.f1_median, self.ln_j_gl_sigma,
                         self.ln_j_fa_sigma, RHO_GL_FA)

    @property
    def j_gl_median(self) -> float:
        return self.j_fa_median * self.f1_median / (1.0 - self.f1_median)


def fa_median(total_median: float, f1_median: float, sigma_gl: float, sigma_fa: float,
              rho: float) -> float:
    """Median of J_fa for which Σ J = J_gl + J_fa has the median ``total_median``.

    With J_fa = m e^(σ_f z_f), J_gl = m (f1 / (1 - f1)) e^(σ_g z_g), corr(z_g, z_f) = ρ, Σ J / m
    has a fixed law; its median x solves P(Σ J / m ≤ x) = 1/2, computed by Gauss-Hermite
    quadrature over z_g (z_f given z_g is normal), then m = total_median / x.
    """
    z, w = np.polynomial.hermite_e.hermegauss(160)
    w = w / w.sum()
    gl = f1_median / (1.0 - f1_median) * np.exp(sigma_gl * z)
    sd = np.sqrt(1.0 - rho**2)

    def cdf(x: float) -> float:
        rest = x - gl
        ok = rest > 0
        arg = (np.log(rest[ok]) / sigma_fa - rho * z[ok]) / sd
        return float(w[ok] @ ndtr(arg))

    lo, hi = 1e-3, 1e3
    for _ in range(200):  # bisection in log space, to far below float precision
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if cdf(mid) < 0.5 else (lo, mid)
    return total_median / float(np.sqrt(lo * hi))


FITTED = Fitted()
J_FA_MEDIAN = FITTED.j_fa_median
"""Median J_fa in m^(1/3), so that the median of Σ J is J_TOTAL_MEDIAN."""
J_GL_MEDIAN = FITTED.j_gl_median
F1_LOGIT_SIGMA = float(np.sqrt(LN_J_GL_SIGMA**2 + LN_J_FA_SIGMA**2
                               - 2.0 * RHO_GL_FA * LN_J_GL_SIGMA * LN_J_FA_SIGMA))
"""σ of logit f1, which follows from the two spreads and their correlation."""


WIND_LATENTS = (
    nights.Latent("wind_g", 1, 7200.0, 0.7),
    nights.Latent("wind_j", 1, 10800.0, 0.8),
    nights.Latent("jet_h", 1, 10800.0, 0.8),
)
"""The latents of the winds (:func:`_winds`) and of the jet-stream altitude, which both
generators draw last."""

# Correlation times and the share of the variance that is night-to-night (the rest drifts within
# the night). Paranal turbulence changes on time scales of tens of minutes to hours
# (Osborn et al. 2018 show hour-long drifts of layers); the values are modelling choices.
_LATENTS = (
    nights.Latent("ln_jg", 1, 5400.0, 0.5),
    nights.Latent("ln_jg_fast", 1, GL_FAST_TAU_S, 0.0),
    nights.Latent("ln_jf", 1, 7200.0, 0.6),
    nights.Latent("g0", 1, 1800.0, 0.5),
    nights.Latent("gl_height", 1, 7200.0, 0.5),
    nights.Latent("bg_w", 2, 3600.0, 0.5),
    nights.Latent("upper", 1, 5400.0, 0.5),
    nights.Latent("bg_height", 1, 10800.0, 0.8),
    *WIND_LATENTS,
)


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
        ``synthetic-paranal v3``.
    """
    return paranal_sample(n_nights, profiles_per_night, n_profiles, seed, heights_m).profiles


def paranal_sample(
    n_nights: int = DEFAULT_N_NIGHTS,
    profiles_per_night: int | None = None,
    n_profiles: int | None = None,
    seed: int = DEFAULT_SEED,
    heights_m: ArrayLike | None = None,
    fitted: Fitted = FITTED,
) -> ParanalSample:
    """As :func:`generate_paranal`, also returning the thin layers drawn.

    ``fitted`` replaces the fitted constants (the calibration's trial values); the random draws
    do not depend on it, so one seed gives the same weather for any constants.
    """
    d = _draw(n_nights, profiles_per_night, n_profiles, seed, heights_m, fitted)
    n = len(d.when.night_idx)
    b = _block(d, 0, n)
    profiles = ProfileSet(d.h, b.cn2dh, d.when.meta(SOURCE_LABEL), b.wind)
    return ParanalSample(profiles, thin_layers(n, b.p_i, b.p_e, b.win, b.pair_j, b.pair_h,
                                                b.pair_fwhm, b.j_total, b.background_fraction,
                                                d.lives))


GENERATE_BLOCK = 10_000
"""Profiles computed at once by :func:`paranal_blocks` (its memory: about 20 kB a profile)."""


def paranal_blocks(
    n_nights: int = DEFAULT_N_NIGHTS,
    profiles_per_night: int | None = None,
    n_profiles: int | None = None,
    seed: int = DEFAULT_SEED,
    heights_m: ArrayLike | None = None,
    block: int = GENERATE_BLOCK,
) -> tuple[int, Iterator[ProfileSet]]:
    """The database of :func:`generate_paranal`, as consecutive blocks of at most ``block``
    profiles: the number of profiles and an iterator over the blocks.

    Every random number is drawn first, as :func:`generate_paranal` draws them (a few hundred
    bytes a profile); the profiles are then computed a block at a time, so the blocks put
    together equal, bit for bit, the database of :func:`generate_paranal` with the same
    arguments, and the memory does not grow with the database's size beyond the draws.
    """
    if int(block) != block or block < 1:
        raise ValueError(f"block: must be a positive integer, got {block}")
    d = _draw(n_nights, profiles_per_night, n_profiles, seed, heights_m, FITTED)
    n = len(d.when.night_idx)

    def blocks() -> Iterator[ProfileSet]:
        for start in range(0, n, int(block)):
            stop = min(n, start + int(block))
            b = _block(d, start, stop)
            yield ProfileSet(d.h, b.cn2dh, d.when.meta(SOURCE_LABEL, slice(start, stop)),
                             b.wind)

    return n, blocks()


@dataclass(frozen=True)
class _Draws:
    """Every random draw of a database (:func:`_draw`) and the constants it is built with."""

    h: NDArray[np.float64]
    when: nights.Schedule
    z: dict[str, NDArray[np.float64]]
    lives: LayerLives
    life_draws: dict[str, NDArray[np.float64]]
    fitted: Fitted


def _draw(n_nights: int, profiles_per_night: int | None, n_profiles: int | None, seed: int,
          heights_m: ArrayLike | None, fitted: Fitted) -> _Draws:
    h = default_heights_m() if heights_m is None else np.asarray(heights_m, dtype=float)
    _check_grid(h)
    counts = _check_counts(n_nights, profiles_per_night, n_profiles)
    rng = np.random.Generator(np.random.PCG64(seed))

    # Night structure: lengths, counts, cadence, dates, start times.
    when = nights.schedule(rng, n_nights, counts,
                           DEFAULT_N_PROFILES if n_profiles is None else n_profiles)
    z = nights.latent_processes(rng, when.counts, when.cadence_s, when.night_idx, when.step_idx,
                                _LATENTS)
    lives, life_draws = layer_lives(rng, when.counts, when.cadence_s)
    return _Draws(h, when, z, lives, life_draws, fitted)


@dataclass(frozen=True)
class _Block:
    """Profiles ``start:stop`` of a database and their thin layers' (profile, layer) pairs,
    ``p_i`` counted from ``start``."""

    cn2dh: NDArray[np.float64]
    wind: NDArray[np.float64]
    p_i: NDArray[np.int64]
    p_e: NDArray[np.int64]
    win: NDArray[np.int64]
    pair_j: NDArray[np.float64]
    pair_h: NDArray[np.float64]
    pair_fwhm: NDArray[np.float64]
    j_total: NDArray[np.float64]
    background_fraction: NDArray[np.float64]


def _block(d: _Draws, start: int, stop: int) -> _Block:
    """Profiles ``start:stop`` from the draws: every quantity is per profile or per (profile,
    layer) pair, so a block's values do not depend on the others'."""
    h, c, lives, life_draws = d.h, d.fitted, d.lives, d.life_draws
    when = d.when
    z = {name: v[start:stop] for name, v in d.z.items()}

    # Ground layer (a slow and a fast part) and free atmosphere (tied to the slow part), two
    # log-normals correlated by RHO_GL_FA.
    z_slow = z["ln_jg"][:, 0]
    z_g = np.sqrt(1.0 - GL_FAST_SHARE) * z_slow + np.sqrt(GL_FAST_SHARE) * z["ln_jg_fast"][:, 0]
    tie = RHO_GL_FA / np.sqrt(1.0 - GL_FAST_SHARE)
    z_f = tie * z_slow + np.sqrt(1.0 - tie**2) * z["ln_jf"][:, 0]
    j_fa_median = c.j_fa_median
    j_low = j_fa_median * c.f1_median / (1.0 - c.f1_median) * np.exp(c.ln_j_gl_sigma * z_g)
    j_free = j_fa_median * np.exp(c.ln_j_fa_sigma * z_f)
    j_total = j_low + j_free
    g0 = expit(logit(G0_MEDIAN) + G0_LOGIT_SIGMA * z["g0"][:, 0])
    gl_height = GL_SCALE_HEIGHT_MEDIAN_M * np.exp(GL_SCALE_HEIGHT_LN_SIGMA * z["gl_height"][:, 0])

    low = h < GL_BOUNDARY_M
    n = stop - start
    cn2dh = np.zeros((n, h.size))
    rest = np.flatnonzero(low)[1:]
    if rest.size:
        shape = np.exp(-(h[rest][None, :] - h[0]) / gl_height[:, None])
        shape /= shape.sum(axis=1, keepdims=True)
        cn2dh[:, 0] = g0 * j_low
        cn2dh[:, rest] = ((1.0 - g0) * j_low)[:, None] * shape
    else:
        cn2dh[:, 0] = j_low

    # The live layers of every profile: (profile, layer) pairs, the layer's weight in its part's
    # composition at that time, its altitude and width.
    p_i, p_e, env, age_s = live_pairs(lives, when.night_idx, when.step_idx,
                                      when.cadence_s, (start, stop))
    p_i -= start
    win = lives.window[p_e]
    w_pair = env * np.exp(np.asarray(c.layer_logw_mu)[win]
                          + np.asarray(c.layer_logw_sigma)[win] * lives.peak_weight[p_e])
    lo_w, hi_w = np.asarray(LAYER_WINDOWS_M).T
    x = life_draws["x0"][p_e] + life_draws["drift_per_s"][p_e] * age_s
    pair_h = lo_w[win] + (hi_w - lo_w)[win] * expit(x)
    pair_fwhm = life_draws["fwhm_m"][p_e]

    # Free atmosphere: an upper part (layers of windows 3-5 and the tropopause bump of the
    # background) with a logit-normal share of J_fa, and a lower part (layers of windows 1-2 and
    # the lower background); each a composition of its components.
    up_logit = -UPPER_VS_FA * z_f + np.sqrt(1.0 - UPPER_VS_FA**2) * z["upper"][:, 0]
    s_up = expit(logit(c.upper_share_median) + UPPER_SHARE_LOGIT_SIGMA * up_logit)
    w_bg = np.exp(np.asarray(BACKGROUND_LOGW_MU) + BACKGROUND_LOGW_SIGMA * z["bg_w"])
    is_up = np.isin(win, UPPER_LAYERS)
    w_up = w_bg[:, 1] + np.bincount(p_i[is_up], w_pair[is_up], minlength=n)
    w_lo = w_bg[:, 0] + np.bincount(p_i[~is_up], w_pair[~is_up], minlength=n)
    part = np.where(is_up, (j_free * s_up / w_up)[p_i], (j_free * (1.0 - s_up) / w_lo)[p_i])
    pair_j = part * w_pair
    bg_lo_j = j_free * (1.0 - s_up) * w_bg[:, 0] / w_lo
    bg_up_j = j_free * s_up * w_bg[:, 1] / w_up

    free = ~low
    hf = h[free]
    edges = bin_edges(h)[np.flatnonzero(free)[0]:]
    # The tropopause bump of the background follows the jet stream.
    jet_h = WIND_JET_ALTITUDE_M + WIND_JET_ALTITUDE_SIGMA_M * z["jet_h"][:, 0]
    bg_scale = BG_SCALE_HEIGHT_MEDIAN_M * np.exp(BG_SCALE_HEIGHT_LN_SIGMA * z["bg_height"][:, 0])
    bg_lo = np.exp(-(hf[None, :] - hf[0]) / bg_scale[:, None])
    bg_up = np.exp(-0.5 * ((hf[None, :] - jet_h[:, None]) / BG_TROPOPAUSE_WIDTH_M) ** 2)
    bg_lo /= bg_lo.sum(axis=1, keepdims=True)
    bg_up /= bg_up.sum(axis=1, keepdims=True)
    cn2dh[:, free] = bg_lo_j[:, None] * bg_lo + bg_up_j[:, None] * bg_up
    layer_bins = gaussian_layers(pair_h[:, None], pair_fwhm[:, None], pair_j[:, None], edges)
    # pairs are ordered by profile: sum each profile's layers in one pass
    starts = np.flatnonzero(np.r_[True, p_i[1:] != p_i[:-1]]) if p_i.size else p_i
    if p_i.size:
        cn2dh[np.ix_(p_i[starts], np.flatnonzero(free))] += np.add.reduceat(layer_bins, starts)

    wind = _winds(h, z, jet_h, c.wind_jet_median_m_s)
    return _Block(cn2dh, wind, p_i, p_e, win, pair_j, pair_h, pair_fwhm, j_total,
                  (bg_lo_j + bg_up_j) / j_free)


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


def _winds(
    h: NDArray[np.float64], z: dict[str, NDArray[np.float64]], jet_h: NDArray[np.float64],
    jet_median_m_s: float = WIND_JET_MEDIAN_M_S,
) -> NDArray[np.float64]:
    """Bufton wind profile v(h) = v_g + v_j exp(-((h - h_j)/T)²) in m/s, per profile."""
    v_g = WIND_GROUND_MEDIAN_M_S * np.exp(WIND_GROUND_LN_SIGMA * z["wind_g"][:, 0])
    v_j = jet_median_m_s * np.exp(WIND_JET_LN_SIGMA * z["wind_j"][:, 0])
    shape = np.exp(-(((h[None, :] - jet_h[:, None]) / WIND_JET_THICKNESS_M) ** 2))
    return np.asarray(v_g[:, None] + v_j[:, None] * shape)


# --- Calibration report ------------------------------------------------------------------------
