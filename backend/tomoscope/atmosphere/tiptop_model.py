"""TipTop's parametric Stereo-SCIDAR profile model as a second synthetic-database generator.

The profile model is a port of ``generateProfile`` and its helpers from ``tiptop/atmoProfile.py``
of astro-tiptop 1.6.0 (PyPI; https://github.com/astro-tiptop/TIPTOP), with its constants
``tiptop/data/cn2_bump_model.npz`` (fitted by the TipTop authors to the Stereo-SCIDAR Paranal
database 2016-2021) shipped unchanged as ``data/tiptop_cn2_bump_model.npz``. The package itself
is not a dependency: it pulls in torch and TipTop's PSF simulator, none of which this model needs.
The port keeps the algorithm and the order of the random draws of the original; only names and
the vectorised unit-shape handling differ. Original code: MIT License, Copyright (c) 2021
FabioRossiArcetri; the licence text is in ``data/tiptop_LICENSE.txt``.

TipTop's model, for one profile normalised to Σ w = 1 with f the fraction below 1 km:
a ground bump (a share g0 in the lowest bin, the rest in a fixed tail up to 1 km), a fixed-shape
background carrying B (1 - f) above 1 km, and five Gaussian bumps (windows 1-4, 3-7, 5-10, 10-17
and 17-25 km, fixed FWHM per window) sharing (1 - B)(1 - f). g0, the bump altitudes and their power
shares are drawn from the Stereo-SCIDAR marginals through a Gaussian copula. Given θ0 (and r0),
f is solved so that Σ w h^(5/3) gives that θ0.

:func:`generate_tiptop` feeds it a joint (r0, θ0) distribution (:data:`R0_MEDIAN_M`,
:data:`THETA0_MEDIAN_ARCSEC` and the constants below; the choice is argued in docs/generator.md)
drifting through the night like the main generator's latents, and gives the profiles the same
night structure, ids, times and Bufton winds as
:func:`tomoscope.atmosphere.generator.generate_paranal`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import norm

from tomoscope.atmosphere import generator as gen
from tomoscope.atmosphere import nights
from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.profileset import ProfileSet

TIPTOP_MODEL_VERSION = "2"
SOURCE_LABEL = f"synthetic-tiptop v{TIPTOP_MODEL_VERSION}"
RAD2ARCSEC = 180.0 / np.pi * 3600.0

# --- The joint (r0, θ0) distribution fed to the model (docs/generator.md) ----------------------
R0_MEDIAN_M = gen.R0_MEDIAN_M
"""Median r0 at 500 nm (Osborn et al. 2018)."""
LN_R0_SIGMA = 0.3442
"""σ of ln r0: 3/5 of the σ of ln Σ J for which a log-normal Σ J has ESO-258292's ratio of the
best and worst seeing quartiles' mean Σ J ((0.234 / 0.097)^(5/3) = 4.34); derived in closed form
by ``tools/calibrate.py`` (:func:`tomoscope.atmosphere.calibration.tiptop_constants`)."""
THETA0_MEDIAN_ARCSEC = gen.THETA0_MEDIAN_ARCSEC
"""Median θ0 fed to the model: Osborn et al. (2018)'s 1.75″, first in priority. TipTop's own
median profile (median bumps, f = 0.625) has 2.10″ at the median r0; fed with 1.75″ the model
solves for a median ground fraction near 0.48, which is the stronger free atmosphere of
Osborn's median profile (40 % below 600 m; docs/generator.md)."""
THETA0_R0_SLOPE = 0.3011
"""d ln θ0 / d ln r0 between ESO-258292's Q1 and Q4 profiles (θ0 2.81″ at r0 0.234 m, 2.15″ at
0.097 m), derived by ``tools/calibrate.py``. Most of the θ0 spread is independent of r0 (it is
set by the high free atmosphere, not the ground layer)."""
LN_THETA0_SIGMA = 0.25
"""Total σ of ln θ0 (slope part and independent part). TipTop's model at fixed r0 and f spreads
θ0 by σ_ln = 0.20 from its bump draws alone; 0.25 leaves room for the spread of f and puts the
95th percentile at 1.75″ · exp(1.645 · 0.25) = 2.6″, below the 4″ of a site without a long
tail. A modelling choice."""
MAX_TRIES = 100
"""Redraws of the bumps for an (r0, θ0) the model cannot reach (TipTop's ``maxTries``)."""
MAX_CONDITION_REDRAWS = 20
"""Redraws of the (r0, θ0) pair when no bump draw reaches it (counted in the sample)."""

_LATENTS = (
    nights.Latent("ln_r0", 1, 5400.0, 0.5),
    nights.Latent("ln_theta0", 1, 7200.0, 0.6),
    *gen.WIND_LATENTS,
)


@dataclass(frozen=True)
class _Model:
    grid: NDArray[np.float64]
    h_gl: float
    fwhm: NDArray[np.float64]
    s_bg: NDArray[np.float64]
    s_gl_tail: NDArray[np.float64]
    s_ground: NDArray[np.float64]
    b: float
    b_gl: float
    f_gl_median: float
    f_gl_range: tuple[float, float]
    q_probs: NDArray[np.float64]
    q_g0: NDArray[np.float64]
    q_h: NDArray[np.float64]
    q_p: NDArray[np.float64]
    r_h: NDArray[np.float64]
    r_p: NDArray[np.float64]
    jet: int

    @property
    def n_bumps(self) -> int:
        return int(self.fwhm.size)

    @property
    def f_gl_min(self) -> float:
        """Smallest f: below it the background alone would put more than f below 1 km."""
        return self.b * self.b_gl / (1.0 - self.b_gl + self.b * self.b_gl)

    @property
    def knob_order(self) -> list[int]:
        return [self.jet] + [k for k in range(self.n_bumps) if k != self.jet]


@lru_cache(maxsize=1)
def model() -> _Model:
    """TipTop's model constants (``cn2_bump_model.npz`` of astro-tiptop 1.6.0).

    Read from the package's own data directory, not ``$TOMOSCOPE_DATA_DIR``: they are part of
    the model, not data a deployment replaces.
    """
    path = Path(__file__).resolve().parent.parent / "data" / "tiptop_cn2_bump_model.npz"
    with np.load(path) as m:
        grid = np.asarray(m["h"], dtype=float)
        names = [str(n) for n in m["names"]]
        return _Model(
            grid=grid, h_gl=float(m["h_gl"]), fwhm=np.asarray(m["fwhm"], dtype=float),
            s_bg=np.asarray(m["s_bg"], dtype=float),
            s_gl_tail=np.asarray(m["s_gl_tail"], dtype=float),
            s_ground=(grid == 0).astype(float), b=float(m["B"]), b_gl=float(m["b_gl"]),
            f_gl_median=float(m["f_gl_median"]),
            f_gl_range=(float(m["f_gl_range"][0]), float(m["f_gl_range"][1])),
            q_probs=np.asarray(m["q_probs"], dtype=float), q_g0=np.asarray(m["q_g0"], dtype=float),
            q_h=np.asarray(m["q_h"], dtype=float), q_p=np.asarray(m["q_p"], dtype=float),
            r_h=np.asarray(m["R_h"], dtype=float), r_p=np.asarray(m["R_p"], dtype=float),
            jet=names.index("jet"))


class UnreachableError(ValueError):
    """(r0, θ0, f) that TipTop's model cannot produce."""


def generate_profile(
    r0_m: float, theta0_arcsec: float | None = None, gl_fraction: float | None = None,
    rng: np.random.Generator | None = None, max_tries: int = MAX_TRIES,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """TipTop's ``generateProfile`` on its 250 m grid (``layerHeights=None``).

    Returns the normalised weights (Σ = 1) on :func:`model` ``().grid`` and a dict with
    ``gl_fraction``, ``g0``, ``bump_heights_m`` and ``bump_powers``. ``rng=None`` gives the
    median profile. Raises :class:`UnreachableError` when no draw reaches (θ0, f); warns, as
    TipTop does, when f falls outside the range observed at Paranal.
    """
    m = model()
    if gl_fraction is not None and not m.f_gl_min <= gl_fraction <= 1:
        raise UnreachableError(
            f"gl_fraction = {gl_fraction:.3f} outside [{m.f_gl_min:.3f}, 1]: below "
            f"{m.f_gl_min:.3f} the background alone puts more Cn2 below 1 km")
    mu_target = None if theta0_arcsec is None else (
        (0.314 * r0_m / (theta0_arcsec / RAD2ARCSEC)) ** (5.0 / 3.0))
    h53 = m.grid ** (5.0 / 3.0)
    problem: str | None = None
    for _ in range(max_tries):
        g0, bump_heights, shares = _draw_bumps(m, rng)
        s_gl = g0 * m.s_ground + (1.0 - g0) * m.s_gl_tail
        bumps = _bump_shapes(m, bump_heights)
        f, powers, problem = _solve_powers(m, mu_target, gl_fraction, shares,
                                           float(s_gl @ h53), float(m.s_bg @ h53), bumps @ h53)
        if problem is None or rng is None:
            break
    if problem is not None or powers is None:
        raise UnreachableError(f"r0 = {r0_m:.3f} m, theta0 = {theta0_arcsec}\", "
                               f"gl_fraction = {gl_fraction}: {problem}")
    if not m.f_gl_range[0] <= f <= m.f_gl_range[1]:
        warnings.warn(f"GL fraction {f:.3f} outside the range observed at Paranal "
                      f"[{m.f_gl_range[0]:.2f}, {m.f_gl_range[1]:.2f}] (p1-p99)", stacklevel=2)
    p_gl, p_bg, _ = _components(m, f, shares)
    weights = p_gl * s_gl + p_bg * m.s_bg + powers @ bumps
    return weights, {"gl_fraction": f, "g0": g0, "bump_heights_m": bump_heights,
                     "bump_powers": powers}


def _draw_bumps(m: _Model, rng: np.random.Generator | None
                ) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
    """g0, bump heights [m] and power shares (sum 1); medians if rng is None."""
    n = m.n_bumps
    if rng is None:
        u_g, u_h, u_p = 0.5, np.full(n, 0.5), np.full(n, 0.5)
    else:
        u_g = float(rng.uniform())
        u_h = norm.cdf(rng.multivariate_normal(np.zeros(n), m.r_h))
        u_p = norm.cdf(rng.multivariate_normal(np.zeros(n), m.r_p))
    g0 = float(np.interp(u_g, m.q_probs, m.q_g0))
    heights = np.array([np.interp(u_h[k], m.q_probs, m.q_h[:, k]) for k in range(n)])
    powers = np.array([np.interp(u_p[k], m.q_probs, m.q_p[:, k]) for k in range(n)])
    return g0, heights, powers / powers.sum()


def _bump_shapes(m: _Model, heights: NDArray[np.float64]) -> NDArray[np.float64]:
    """Gaussians with the FWHM of their window, zero below 1 km, unit sum on the grid."""
    sigma = m.fwhm / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    g = np.exp(-0.5 * ((m.grid - heights[:, None]) / sigma[:, None]) ** 2) * (m.grid > m.h_gl)
    return np.asarray(g / g.sum(1, keepdims=True))


def _components(m: _Model, f: float, shares: NDArray[np.float64]
                ) -> tuple[float, float, NDArray[np.float64]]:
    """Powers of the ground bump, the background and the bumps for a GL fraction f."""
    p_bg = m.b * (1.0 - f) / (1.0 - m.b_gl)
    return f - m.b_gl * p_bg, p_bg, (1.0 - m.b) * (1.0 - f) * shares


def _solve_powers(
    m: _Model, mu_target: float | None, gl_fraction: float | None,
    shares: NDArray[np.float64], m_gl: float, m_bg: float, m_bumps: NDArray[np.float64],
) -> tuple[float, NDArray[np.float64] | None, str | None]:
    """Impose θ0 (through μ = Σ w h^(5/3)) and/or f, as TipTop's ``_solvePowers``."""

    def mu(f: float) -> float:
        p_gl, p_bg, p_k = _components(m, f, shares)
        return float(p_gl * m_gl + p_bg * m_bg + p_k @ m_bumps)

    if mu_target is None:
        f = m.f_gl_median if gl_fraction is None else gl_fraction
        return f, _components(m, f, shares)[2], None
    if gl_fraction is None:
        f = (mu_target - mu(0.0)) / (mu(1.0) - mu(0.0))  # μ is linear in f
        if not m.f_gl_min <= f <= 1:
            return f, None, f"needs a GL fraction {f:.3f}, outside [{m.f_gl_min:.3f}, 1]"
        return f, _components(m, f, shares)[2], None
    p_gl, p_bg, p_k = _components(m, gl_fraction, shares)
    powers = np.full(m.n_bumps, np.nan)
    p_free = float(p_k.sum())
    mu_free = mu_target - p_gl * m_gl - p_bg * m_bg
    for k in m.knob_order:
        others = np.isnan(powers)
        others[k] = False
        if not others.any():
            break
        q = np.where(others, shares, 0.0) / shares[others].sum()
        m_others = float(q @ m_bumps)
        x = (mu_free - p_free * m_others) / (m_bumps[k] - m_others)
        if 0 <= x <= p_free:
            return gl_fraction, (np.where(others, (p_free - x) * q, np.nan_to_num(powers))
                                 + np.eye(m.n_bumps)[k] * x), None
        powers[k] = np.clip(x, 0.0, p_free)
        p_free -= powers[k]
        mu_free -= powers[k] * m_bumps[k]
    return gl_fraction, None, f"theta0 not reachable with GL fraction {gl_fraction:.3f}"


# --- The database generator --------------------------------------------------------------------


@dataclass(frozen=True)
class TipTopSample:
    """A database drawn from TipTop's model and what was fed to it.

    ``r0_m``, ``theta0_arcsec`` (P,) are the requested pairs (the profiles have them exactly);
    ``n_condition_redraws`` counts pairs the model could not reach and that were drawn again.
    """

    profiles: ProfileSet
    r0_m: NDArray[np.float64]
    theta0_arcsec: NDArray[np.float64]
    n_condition_redraws: int


def generate_tiptop(
    n_nights: int = gen.DEFAULT_N_NIGHTS,
    profiles_per_night: int | None = None,
    n_profiles: int | None = None,
    seed: int = gen.DEFAULT_SEED,
    heights_m: ArrayLike | None = None,
) -> ProfileSet:
    """A synthetic database from TipTop's parametric model; arguments as ``generate_paranal``.

    Only TipTop's grid (100 bins of 250 m from 0 m) is supported: the model's shapes are
    tabulated on it.
    """
    return tiptop_sample(n_nights, profiles_per_night, n_profiles, seed, heights_m).profiles


def tiptop_sample(
    n_nights: int = gen.DEFAULT_N_NIGHTS,
    profiles_per_night: int | None = None,
    n_profiles: int | None = None,
    seed: int = gen.DEFAULT_SEED,
    heights_m: ArrayLike | None = None,
) -> TipTopSample:
    """As :func:`generate_tiptop`, also returning the (r0, θ0) fed to the model."""
    m = model()
    if heights_m is not None:
        h = np.asarray(heights_m, dtype=float)
        if h.shape != m.grid.shape or not np.allclose(h, m.grid):
            raise ValueError("heights_m: TipTop's model is tabulated on 100 bins of 250 m "
                             "from 0 m only")
    counts = gen._check_counts(n_nights, profiles_per_night, n_profiles)
    rng = np.random.Generator(np.random.PCG64(seed))
    when = nights.schedule(rng, n_nights, counts,
                           gen.DEFAULT_N_PROFILES if n_profiles is None else n_profiles)
    z = nights.latent_processes(rng, when.counts, when.cadence_s, when.night_idx, when.step_idx,
                                _LATENTS)

    slope_sd = THETA0_R0_SLOPE * LN_R0_SIGMA
    indep_sd = np.sqrt(LN_THETA0_SIGMA**2 - slope_sd**2)
    z_r0 = z["ln_r0"][:, 0]
    r0 = R0_MEDIAN_M * np.exp(LN_R0_SIGMA * z_r0)
    theta0 = THETA0_MEDIAN_ARCSEC * np.exp(slope_sd * z_r0 + indep_sd * z["ln_theta0"][:, 0])

    n = r0.size
    weights = np.empty((n, m.grid.size))
    redraws = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # f outside p1-p99 is reported, not warned
        for i in range(n):
            for attempt in range(MAX_CONDITION_REDRAWS + 1):
                try:
                    weights[i], _ = generate_profile(float(r0[i]), float(theta0[i]), rng=rng)
                    break
                except UnreachableError:
                    if attempt == MAX_CONDITION_REDRAWS:
                        raise
                    redraws += 1
                    # a new pair from the same conditional law of θ0 given r0
                    theta0[i] = THETA0_MEDIAN_ARCSEC * np.exp(
                        slope_sd * z_r0[i] + indep_sd * rng.standard_normal())
    cn2dh = weights * prof.cn2dh_total_from_r0(r0)[:, None]
    jet_h = gen.WIND_JET_ALTITUDE_M + gen.WIND_JET_ALTITUDE_SIGMA_M * z["jet_h"][:, 0]
    wind = gen._winds(m.grid, z, jet_h)
    meta = when.meta(SOURCE_LABEL)
    return TipTopSample(ProfileSet(m.grid.copy(), cn2dh, meta, wind), r0, theta0, redraws)
