"""The thin free-atmosphere layers of the synthetic Paranal generator: their lives and bins.

A layer is born at a random (Poisson) time in one of five altitude windows, lives a log-normal
time with a strength rising and falling as sin²(π age / life), drifts in altitude, and is binned
on the altitude grid as a Gaussian of its FWHM. :mod:`tomoscope.atmosphere.generator` draws
them (:func:`layer_lives`), finds those alive at each profile (:func:`live_pairs`), bins them
(:func:`gaussian_layers`) and keeps their truth (:func:`thin_layers`, :class:`ThinLayers`); the
origin of every constant is in ``docs/generator.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import logit, ndtr

LAYER_WINDOWS_M = (
    (1000.0, 4000.0),
    (3000.0, 7000.0),
    (5000.0, 10000.0),
    (10000.0, 17000.0),
    (17000.0, 25000.0),
)
LAYER_ALTITUDE_MEDIAN_M = (1600.0, 3500.0, 6900.0, 13000.0, 17900.0)
LAYER_ALTITUDE_LOGIT_SIGMA = 1.0
"""Spread of a layer's birth altitude inside its window, in logit units about the published
median altitude (TipTop's model). Not published: a modelling choice."""
LAYER_DRIFT_LOGIT_PER_H = 0.25
"""σ of a layer's altitude drift in logit units per hour (about 0.3-0.5 km/h mid-window):
Stereo-SCIDAR sequences show layers rising and sinking by kilometres over a night."""
LAYER_FWHM_RANGE_M = (800.0, 1600.0)
"""Thin-layer FWHM, uniform in this range (TipTop's statistical model)."""
LAYER_LIFETIME_MEDIAN_H = 2.0
LAYER_LIFETIME_LN_SIGMA = 0.5
"""A layer's life: log-normal, median 2 h. Its strength rises and falls as sin²(π t / life)."""
LAYER_OCCUPANCY = 2.0
"""Mean number of live layers per window at any time; layers are born at random (Poisson)
times at the rate that gives it, so the number of layers varies from profile to profile and
night to night (a window is empty e^-2 = 14 % of the time). A modelling choice."""
LAYER_VISIBLE_FRACTION = 0.01
"""A layer carrying at least 1 % of Σ J is counted as present (``ThinLayers.n_layers``)."""


@dataclass(frozen=True)
class LayerLives:
    """Every thin layer's life: one entry per layer (episode) drawn.

    ``night`` (E,) night index, ``window`` (E,) 0-4, ``birth_s`` and ``life_s`` (E,) its birth
    (seconds from the night's first profile; negative: born before it) and duration,
    ``peak_weight`` (E,) its peak ln-weight latent (standard normal).
    """

    night: NDArray[np.int64]
    window: NDArray[np.int64]
    birth_s: NDArray[np.float64]
    life_s: NDArray[np.float64]
    peak_weight: NDArray[np.float64]


@dataclass(frozen=True)
class ThinLayers:
    """The generator's thin free-atmosphere layers (truth, for calibration and tests).

    Attributes
    ----------
    heights_m : (n_profiles, 5) Σ J-weighted altitude of the live layers of each window in
        metres, NaN where none lives.
    fwhm_m : (n_profiles, 5) their Σ J-weighted FWHM in metres, NaN where none lives.
    fraction : (n_profiles, 5) strength of each window's live layers as a fraction of Σ J.
    background_fraction : (n_profiles,) share of the free-atmosphere Σ J in the smooth background.
    n_layers : (n_profiles,) number of live layers carrying at least LAYER_VISIBLE_FRACTION of Σ J.
    lives : every layer drawn (:class:`LayerLives`).
    pair_profile, pair_layer, pair_fraction, pair_height_m : (N,) every (profile, live layer)
        pair: the layer's strength as a fraction of the profile's Σ J and its altitude.
    """

    heights_m: NDArray[np.float64]
    fwhm_m: NDArray[np.float64]
    fraction: NDArray[np.float64]
    background_fraction: NDArray[np.float64]
    n_layers: NDArray[np.int64]
    lives: LayerLives
    pair_profile: NDArray[np.int64]
    pair_layer: NDArray[np.int64]
    pair_fraction: NDArray[np.float64]
    pair_height_m: NDArray[np.float64]


def layer_lives(
    rng: np.random.Generator, counts: NDArray[np.int64], cadence_s: NDArray[np.float64]
) -> tuple[LayerLives, dict[str, NDArray[np.float64]]]:
    """Draw every layer of every night: Poisson births, log-normal lives, altitude and drift.

    Births are uniform over the night's span extended back by PAD (a layer born before the
    first profile may still be alive), at the rate LAYER_OCCUPANCY / E[life] per window, so the
    number of live layers in a window at any time is Poisson with mean LAYER_OCCUPANCY.
    """
    mean_life_s = LAYER_LIFETIME_MEDIAN_H * 3600.0 * np.exp(0.5 * LAYER_LIFETIME_LN_SIGMA**2)
    rate = LAYER_OCCUPANCY / mean_life_s
    pad_s = LAYER_LIFETIME_MEDIAN_H * 3600.0 * np.exp(4.0 * LAYER_LIFETIME_LN_SIGMA)
    span_s = counts * cadence_s + pad_s
    n_win = len(LAYER_WINDOWS_M)
    k = rng.poisson(rate * span_s[:, None] * np.ones(n_win))  # (nights, windows)
    total = int(k.sum())
    night = np.repeat(np.repeat(np.arange(counts.size), n_win), k.ravel())
    window = np.repeat(np.tile(np.arange(n_win), counts.size), k.ravel())
    birth = rng.uniform(size=total) * span_s[night] - pad_s
    life = LAYER_LIFETIME_MEDIAN_H * 3600.0 * np.exp(
        LAYER_LIFETIME_LN_SIGMA * rng.standard_normal(total))
    peak = rng.standard_normal(total)
    lo, hi = np.asarray(LAYER_WINDOWS_M).T
    med = np.asarray(LAYER_ALTITUDE_MEDIAN_M)
    x0 = logit((med - lo) / (hi - lo))[window] + LAYER_ALTITUDE_LOGIT_SIGMA * rng.standard_normal(
        total)
    drift = LAYER_DRIFT_LOGIT_PER_H / 3600.0 * rng.standard_normal(total)
    fw_lo, fw_hi = LAYER_FWHM_RANGE_M
    fwhm = rng.uniform(fw_lo, fw_hi, size=total)
    lives = LayerLives(night.astype(np.int64), window.astype(np.int64), birth, life, peak)
    return lives, {"x0": x0, "drift_per_s": drift, "fwhm_m": fwhm}


def live_pairs(
    lives: LayerLives, night_idx: NDArray[np.intp], step_idx: NDArray[np.intp],
    cadence_s: NDArray[np.float64], rows_range: tuple[int, int] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """(profile, layer) pairs of every layer alive at a profile's time, ordered by profile.

    Returns the profile and layer indices, the life envelope sin²(π age / life) and the age in s.
    With ``rows_range`` (start, stop), only the pairs of profiles start to stop - 1: the same
    pairs, in the same order, as those of the whole database.
    """
    lo, hi = (0, night_idx.size) if rows_range is None else rows_range
    order = np.argsort(lives.night, kind="stable")
    bounds = np.searchsorted(lives.night[order], np.arange(cadence_s.size + 1))
    first = np.clip(np.searchsorted(night_idx, np.arange(cadence_s.size + 1)), lo, hi)
    out_i, out_e, out_env, out_age = [], [], [], []
    for night in range(cadence_s.size):
        rows = np.arange(first[night], first[night + 1])
        if rows.size == 0:
            continue
        eps = order[bounds[night]:bounds[night + 1]]
        if eps.size == 0:
            continue
        t = step_idx[rows] * cadence_s[night]
        age = t[:, None] - lives.birth_s[eps][None, :]
        u = age / lives.life_s[eps][None, :]
        r, e = np.nonzero((u > 0.0) & (u < 1.0))
        out_i.append(rows[r])
        out_e.append(eps[e])
        out_env.append(np.sin(np.pi * u[r, e]) ** 2)
        out_age.append(age[r, e])
    if not out_i:
        empty = np.zeros(0)
        return empty.astype(np.int64), empty.astype(np.int64), empty, empty
    return (np.concatenate(out_i).astype(np.int64), np.concatenate(out_e).astype(np.int64),
            np.concatenate(out_env), np.concatenate(out_age))


def thin_layers(
    n: int, p_i: NDArray[np.int64], p_e: NDArray[np.int64], win: NDArray[np.int64],
    pair_j: NDArray[np.float64], pair_h: NDArray[np.float64], pair_fwhm: NDArray[np.float64],
    j_total: NDArray[np.float64], background_fraction: NDArray[np.float64], lives: LayerLives,
) -> ThinLayers:
    """Per-window summaries of the live layers of every profile."""
    n_win = len(LAYER_WINDOWS_M)
    cell = p_i * n_win + win
    size = n * n_win
    jw = np.bincount(cell, pair_j, minlength=size).reshape(n, n_win)
    with np.errstate(invalid="ignore", divide="ignore"):
        hw = np.bincount(cell, pair_j * pair_h, minlength=size).reshape(n, n_win) / jw
        fw = np.bincount(cell, pair_j * pair_fwhm, minlength=size).reshape(n, n_win) / jw
    hw[jw <= 0] = np.nan
    fw[jw <= 0] = np.nan
    frac = pair_j / j_total[p_i]
    visible = np.bincount(p_i[frac >= LAYER_VISIBLE_FRACTION], minlength=n)
    return ThinLayers(heights_m=hw, fwhm_m=fw, fraction=jw / j_total[:, None],
                      background_fraction=background_fraction, n_layers=visible.astype(np.int64),
                      lives=lives, pair_profile=p_i, pair_layer=p_e, pair_fraction=frac,
                      pair_height_m=pair_h)


def bin_edges(h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Edges of the bins centred on the grid altitudes (half spacing beyond the ends)."""
    mid = 0.5 * (h[1:] + h[:-1])
    return np.concatenate([[h[0] - (mid[0] - h[0])], mid, [h[-1] + (h[-1] - mid[-1])]])


def gaussian_layers(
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
