"""Representative profile selection (Farley et al. 2019, §5): single measured profiles at the
wanted percentiles of tomographic error, r0 and θ0 at once, for a given system and asterism.

Every quantity is turned into its percentile within the database (0-100, see
:func:`~tomoscope.analysis.distribution.percentile_ranks`), so the distance

    d_i = sqrt( Σ_k w_k (p_ik − t_k)² / Σ_k w_k )

between profile i's percentiles p_ik and the targets t_k is in percentile points, whatever the
units and spreads of the quantities.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.analysis.distribution import percentile_ranks
from tomoscope.serialize import to_json

DEFAULT_TARGETS = {"error": 50.0, "r0": 50.0, "theta0": 50.0}
DEFAULT_WEIGHTS = {"error": 1.0, "r0": 1.0, "theta0": 1.0}


@dataclass
class Selection:
    """The ``n`` profiles nearest to the targets, nearest first.

    ``percentiles[k]`` and ``values[k]`` (n,) are each profile's percentile and value of quantity
    k (``error`` in nm, or ``error_<Θ>`` per asterism in joint mode, ``r0`` in m, ``theta0`` in
    arcsec); ``distance`` (n,) in percentile points.
    """

    asterisms_arcmin: list[float]
    targets: dict[str, float]
    weights: dict[str, float]
    index: NDArray[np.int64]
    ids: list[str] | None
    distance: NDArray[np.float64]
    percentiles: dict[str, NDArray[np.float64]]
    values: dict[str, NDArray[np.float64]]

    def to_dict(self) -> dict[str, Any]:
        return to_json({"asterisms_arcmin": self.asterisms_arcmin, "targets": self.targets,
                        "weights": self.weights, "index": self.index, "ids": self.ids,
                        "distance": self.distance, "percentiles": self.percentiles,
                        "values": self.values})


def _merge(base: Mapping[str, float], given: Mapping[str, float] | None, name: str
           ) -> dict[str, float]:
    out = dict(base)
    for k, v in (given or {}).items():
        if k not in base:
            raise ValueError(f"{name}: unknown key {k!r}; known: {', '.join(base)}")
        out[k] = float(v)
    return out


def select_profiles(
    errors_nm: ArrayLike,
    r0_m: ArrayLike,
    theta0_arcsec: ArrayLike,
    asterisms_arcmin: ArrayLike | None = None,
    targets: Mapping[str, float] | None = None,
    weights: Mapping[str, float] | None = None,
    n: int = 10,
    joint: bool = False,
    ids: Sequence[str] | None = None,
) -> list[Selection]:
    """Profiles nearest to target percentiles of error, r0 and θ0 together.

    Parameters
    ----------
    errors_nm : (P,) or (P, A) errors in nm.
    r0_m, theta0_arcsec : (P,) integrated parameters.
    asterisms_arcmin : (A,) diameters of the error columns (labels only).
    targets : percentiles (0-100) wanted for ``error``, ``r0``, ``theta0`` (default 50 each).
        A low r0 percentile is strong turbulence; a low error percentile is an easy profile.
    weights : relative weights of the three (default 1 each; 0 ignores a quantity).
    n : number of profiles returned per selection.
    joint : with several asterisms, one selection whose error term is the mean squared
        percentile distance over all asterisms (a profile typical at every diameter) instead of
        one selection per asterism.
    ids : optional profile ids.

    Returns
    -------
    One :class:`Selection` per asterism, or a single one in joint mode.
    """
    e = np.asarray(errors_nm, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    if e.ndim != 2 or e.shape[0] == 0:
        raise ValueError(f"errors_nm: must have shape (P,) or (P, A), got {e.shape}")
    p, a = e.shape
    ast = (list(range(a)) if asterisms_arcmin is None
           else [float(v) for v in np.atleast_1d(np.asarray(asterisms_arcmin, float))])
    if len(ast) != a:
        raise ValueError(f"asterisms_arcmin: {len(ast)} values for {a} error columns")
    r0 = np.asarray(r0_m, dtype=float).ravel()
    th = np.asarray(theta0_arcsec, dtype=float).ravel()
    for name, v in (("r0_m", r0), ("theta0_arcsec", th)):
        if v.size != p:
            raise ValueError(f"{name}: has {v.size} values for {p} profiles")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: contains NaN or infinite values")
    if not np.all(np.isfinite(e)):
        raise ValueError("errors_nm: contains NaN or infinite values")
    if ids is not None and len(ids) != p:
        raise ValueError(f"ids: has {len(ids)} entries for {p} profiles")
    t = _merge(DEFAULT_TARGETS, targets, "targets")
    w = _merge(DEFAULT_WEIGHTS, weights, "weights")
    for key, target in t.items():
        if not 0 <= target <= 100:
            raise ValueError(f"targets: {key} must be a percentile within [0, 100], got {target}")
    if any(v < 0 for v in w.values()) or sum(w.values()) <= 0:
        raise ValueError("weights: must be >= 0 with a positive sum")
    k = max(1, min(int(n), p))

    pe = percentile_ranks(e, axis=0)
    pr, pt = percentile_ranks(r0), percentile_ranks(th)
    base: NDArray[np.float64] = (w["r0"] * (pr - t["r0"]) ** 2
                                 + w["theta0"] * (pt - t["theta0"]) ** 2)
    wsum = sum(w.values())
    groups = [list(range(a))] if joint else [[i] for i in range(a)]
    out = []
    for cols in groups:
        err_term = np.mean((pe[:, cols] - t["error"]) ** 2, axis=1)
        d = np.sqrt((base + w["error"] * err_term) / wsum)
        best = np.argpartition(d, k - 1)[:k] if k < p else np.arange(p)
        best = best[np.lexsort((best, d[best]))]  # nearest first, ties by row
        if len(cols) == 1:
            pct = {"error": pe[best, cols[0]]}
            val = {"error": e[best, cols[0]]}
        else:
            pct = {f"error_{ast[c]:g}": pe[best, c] for c in cols}
            val = {f"error_{ast[c]:g}": e[best, c] for c in cols}
        pct.update(r0=pr[best], theta0=pt[best])
        val.update(r0=r0[best], theta0=th[best])
        out.append(Selection([ast[c] for c in cols], t, w, best.astype(np.int64),
                             None if ids is None else [str(ids[i]) for i in best],
                             d[best], pct, val))
    return out


TRACK_DIAMETERS_ARCMIN = tuple(float(x) for x in np.round(np.linspace(0.5, 6.0, 12), 3))
"""Default diameters of a percentile track computed with the engine: 0.5′ to 6′ in 12 steps
(the dashboard's what-if track's)."""


@dataclass
class PercentileTrack:
    """How a profile's error percentile within the database moves with the asterism diameter.

    ``percentile`` (n, D) of each of ``n`` profiles at each of ``diameters_arcmin`` (D,);
    ``low`` and ``high`` (n,) its smallest and largest over them: a profile whose range is
    narrow stays representative over the range, one whose range is wide does not.
    """

    diameters_arcmin: list[float]
    percentile: NDArray[np.float64]
    error_nm: NDArray[np.float64]

    @property
    def low(self) -> NDArray[np.float64]:
        return np.asarray(self.percentile.min(axis=1))

    @property
    def high(self) -> NDArray[np.float64]:
        return np.asarray(self.percentile.max(axis=1))

    def row(self, k: int) -> dict[str, Any]:
        """The track of the k-th profile, JSON-ready."""
        return to_json({"diameters_arcmin": self.diameters_arcmin,
                        "percentile": self.percentile[k], "error_nm": self.error_nm[k],
                        "low": float(self.low[k]), "high": float(self.high[k])})


def percentile_track(errors_nm: ArrayLike, diameters_arcmin: ArrayLike,
                     rows: ArrayLike) -> PercentileTrack:
    """The percentile tracks of profiles ``rows`` from the errors (P, D) of every profile of
    the database at ``diameters_arcmin`` (D,): the percentile of each is its rank within its
    column, as :func:`select_profiles` ranks the error (ties count half)."""
    e = np.asarray(errors_nm, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    d = [float(v) for v in np.atleast_1d(np.asarray(diameters_arcmin, float))]
    if e.ndim != 2 or e.shape[1] != len(d) or e.shape[0] == 0:
        raise ValueError(f"errors_nm: shape {e.shape} does not fit {len(d)} diameters")
    r = np.asarray(rows, dtype=np.int64).ravel()
    if r.size and (r.min() < 0 or r.max() >= e.shape[0]):
        raise ValueError(f"rows: outside the {e.shape[0]} profiles")
    return PercentileTrack(d, percentile_ranks(e, axis=0)[r], e[r])
