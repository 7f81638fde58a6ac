"""Average profiles built from many measured profiles (Farley et al. 2019, MNRAS 488, 213, §4.4).

Two averages of the first N profiles of an ordered set, for every N at once:

- the cumulative mean  J̄(h, N) = (1/N) Σ_{i≤N} J_i(h);
- the normalised median  J̃(h, N) = median_{i≤N} [J_i(h) / Σ_h J_i] scaled so that
  Σ_h J̃(h, N) equals a reference integrated strength (the median of a layer-wise median of
  normalised profiles does not sum to one, so the rescaling fixes r0 at the reference's).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _profiles(cn2dh: ArrayLike) -> NDArray[np.float64]:
    j = np.asarray(cn2dh, dtype=float)
    if j.ndim != 2 or j.shape[0] == 0 or j.shape[1] == 0:
        raise ValueError(f"cn2dh: must have shape (n_profiles, n_layers), got {j.shape}")
    if not np.all(np.isfinite(j)) or np.any(j < 0):
        raise ValueError("cn2dh: must be finite and >= 0")
    if np.any(j.sum(axis=1) <= 0):
        raise ValueError("cn2dh: a profile has zero total turbulence")
    return j


def cumulative_mean_profiles(cn2dh: ArrayLike) -> NDArray[np.float64]:
    """J̄(h, N) for N = 1 … P: row N−1 is the layer-wise mean of the first N profiles (m^(1/3)).

    Parameters
    ----------
    cn2dh : (P, L) strengths J in m^(1/3), in the order they are to be accumulated.
    """
    j = _profiles(cn2dh)
    return np.asarray(np.cumsum(j, axis=0) / np.arange(1, j.shape[0] + 1)[:, None])


def cumulative_median_profiles(
    cn2dh: ArrayLike, reference_total_cn2dh: float | None = None
) -> NDArray[np.float64]:
    """J̃(h, N) for N = 1 … P: layer-wise median of the first N normalised profiles, rescaled.

    Parameters
    ----------
    cn2dh : (P, L) strengths J in m^(1/3), in the order they are to be accumulated.
    reference_total_cn2dh : Σ J (m^(1/3)) every median profile is scaled to; default the median
        Σ J of the given profiles.

    Returns
    -------
    (P, L) array; each row sums to ``reference_total_cn2dh``.
    """
    j = _profiles(cn2dh)
    totals = j.sum(axis=1)
    ref = float(np.median(totals) if reference_total_cn2dh is None else reference_total_cn2dh)
    if not (np.isfinite(ref) and ref > 0):
        raise ValueError(f"reference_total_cn2dh: must be > 0, got {reference_total_cn2dh}")
    norm = j / totals[:, None]
    out = np.empty_like(norm)
    for n in range(1, j.shape[0] + 1):
        out[n - 1] = np.median(norm[:n], axis=0)
    s = out.sum(axis=1, keepdims=True)
    if np.any(s <= 0):
        # the layer-wise median can vanish everywhere only when no layer is non-zero in more
        # than half of the profiles; fall back to the mean shape for those N
        bad = s[:, 0] <= 0
        out[bad] = (np.cumsum(norm, axis=0) / np.arange(1, j.shape[0] + 1)[:, None])[bad]
        s = out.sum(axis=1, keepdims=True)
    return np.asarray(out / s * ref)
