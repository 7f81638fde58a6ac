"""The nights of a synthetic profile database: their lengths, dates, profile times and ids, and
the latent Gaussian processes that drift within them (both generators share them).

Every continuous random quantity of a generated profile is a standard-normal latent mapped to
its physical range. A latent is the sum of a per-night offset and an Ornstein-Uhlenbeck process
in time within the night, so values drift smoothly from one profile to the next and nights
differ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.special import ndtri

NIGHT_HOURS_RANGE = (5.0, 11.0)
"""Length of the observed part of a night, uniform: counts per night are proportional to it."""
CAMPAIGN_NIGHTS_RANGE = (3, 8)
CAMPAIGN_GAP_DAYS_RANGE = (18, 60)
FIRST_NIGHT = "2016-04-20"
"""Stereo-SCIDAR campaigns at Paranal started in April 2016 (Osborn et al. 2018)."""
NIGHT_START_UTC_HOURS = (23.0, 24.5)
"""Start of a night's sequence, uniform (evening twilight at Paranal, UTC-4)."""
_ROWS = 65_536


@dataclass(frozen=True)
class Latent:
    """One family of latent Gaussian processes: correlation time and share of nightly variance."""

    name: str
    size: int
    tau_s: float
    night_share: float


def latent_processes(
    rng: np.random.Generator,
    counts: NDArray[np.int64],
    cadence_s: NDArray[np.float64],
    night_idx: NDArray[np.intp],
    step_idx: NDArray[np.intp],
    latents: tuple[Latent, ...],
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
    # Per-night offsets stratified over the nights (each latent's offsets are one draw from
    # each of n equal-probability strata, in random order): a database of n nights covers the
    # climatology evenly, as a campaign spread over all seasons does, and its medians scatter
    # less about the model's than n independent nights would.
    strata = rng.permuted(np.tile(np.arange(n_nights), (k, 1)), axis=1).T
    night = ndtri((strata + rng.uniform(size=(n_nights, k))) / n_nights)
    eps = rng.standard_normal((n_steps, n_nights, k))
    rho = np.exp(-cadence_s[:, None] / tau[None, :])
    kick = np.sqrt(1.0 - rho**2)
    ou = eps  # the process in place of its innovations (each step needs only the one before)
    for n in range(1, n_steps):
        ou[n] = rho * ou[n - 1] + kick * eps[n]
    z = np.empty((night_idx.size, k))
    for a in range(0, night_idx.size, _ROWS):  # a bounded temporary for any database size
        b = a + _ROWS
        z[a:b] = (np.sqrt(share) * night[night_idx[a:b]]
                  + np.sqrt(1.0 - share) * ou[step_idx[a:b], night_idx[a:b]])
    del ou, eps
    out: dict[str, NDArray[np.float64]] = {}
    start = 0
    for lat in latents:
        out[lat.name] = z[:, start:start + lat.size]
        start += lat.size
    return out


def share(total: int, weights: NDArray[np.float64]) -> NDArray[np.int64]:
    """Split ``total`` into integer counts >= 1 proportional to ``weights`` (largest remainder)."""
    n = weights.size
    quota = (total - n) * weights / weights.sum()
    counts = np.floor(quota).astype(np.int64)
    left = int(total - n - counts.sum())
    order = np.argsort(-(quota - counts), kind="stable")
    counts[order[:left]] += 1
    return counts + 1



def night_dates(rng: np.random.Generator, n_nights: int) -> NDArray[np.datetime64]:
    """Nights in campaigns of consecutive nights separated by gaps, from FIRST_NIGHT."""
    days: list[int] = []
    day = 0
    while len(days) < n_nights:
        length = int(rng.integers(CAMPAIGN_NIGHTS_RANGE[0], CAMPAIGN_NIGHTS_RANGE[1] + 1))
        days.extend(range(day, day + length))
        day += length + int(rng.integers(*CAMPAIGN_GAP_DAYS_RANGE))
    return np.datetime64(FIRST_NIGHT, "D") + np.asarray(days[:n_nights])



@dataclass(frozen=True)
class Schedule:
    """When a database's profiles were taken: ``counts`` (nights,) profiles per night,
    ``cadence_s`` (nights,) seconds between them, ``dates`` and ``start_h`` (nights,) each night's
    date and first profile's UTC hour, and per profile its night and step in the night."""

    counts: NDArray[np.int64]
    cadence_s: NDArray[np.float64]
    dates: NDArray[np.datetime64]
    start_h: NDArray[np.float64]
    night_idx: NDArray[np.intp]
    step_idx: NDArray[np.intp]

    def meta(self, source: str, rows: slice | None = None) -> pd.DataFrame:
        """Profile ids ``Nnn-kkkk``, ISO-8601 UTC times, night labels and the source label (of
        the profiles ``rows``, default all)."""
        rows = slice(None) if rows is None else rows
        counts, night_idx, step_idx = self.counts, self.night_idx[rows], self.step_idx[rows]
        width = max(2, len(str(counts.size)))
        kwidth = max(4, len(str(int(counts.max()))))
        offset_s = np.round(self.start_h[night_idx] * 3600.0
                            + step_idx * self.cadence_s[night_idx])
        times = self.dates[night_idx].astype("datetime64[s]") + offset_s.astype(np.int64)
        time_str = np.char.add(np.datetime_as_string(times, unit="s"), "Z")
        ids = [f"N{n + 1:0{width}d}-{k + 1:0{kwidth}d}"
               for n, k in zip(night_idx, step_idx, strict=True)]
        return pd.DataFrame({
            "id": ids,
            "time": time_str,
            "night": np.datetime_as_string(self.dates, unit="D")[night_idx],
            "source": source,
        })


def schedule(rng: np.random.Generator, n_nights: int, counts: NDArray[np.int64] | None,
             n_profiles: int) -> Schedule:
    """Night lengths (NIGHT_HOURS_RANGE), then ``n_profiles`` shared in proportion to them unless
    ``counts`` are given, one cadence per night, the dates and the start times, drawn in this
    order from ``rng``."""
    night_hours = rng.uniform(*NIGHT_HOURS_RANGE, size=n_nights)
    if counts is None:
        counts = share(n_profiles, night_hours)
    cadence_s = night_hours * 3600.0 / np.maximum(counts, 1)
    dates = night_dates(rng, n_nights)
    start_h = rng.uniform(*NIGHT_START_UTC_HOURS, size=n_nights)
    night_idx = np.repeat(np.arange(n_nights), counts)
    step_idx = np.concatenate([np.arange(c) for c in counts])
    return Schedule(counts, cadence_s, dates, start_h, night_idx, step_idx)
