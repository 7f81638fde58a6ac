"""The averaging study (Farley et al. 2019, §4.4, Fig. 10): what averaging does to the error.

The 50 profiles nearest to the joint medians of r0, θ0 and tomographic error are averaged
cumulatively (mean of the first N, normalised median of the first N, nearest first); the
averages' r0, θ0, ground-layer fraction and tomographic error are followed against N. Averaging
smears thin layers into a broad profile, and broad profiles are hard for tomography, so the error
of the average climbs above the error of the profiles it is made of.

Nearness is measured in percentile-rank space: each of r0, θ0 and error becomes its percentile in
the database (0-100) and the distance to (50, 50, 50) is Euclidean. Ranks are unitless and
insensitive to the long tails of the three distributions, which a log-space distance would need
a choice of scales for.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.analysis._engine import Evaluator, engine_evaluator
from tomoscope.analysis.distribution import percentile_ranks
from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.averaging import cumulative_mean_profiles, cumulative_median_profiles
from tomoscope.fourier import SystemConfig
from tomoscope.serialize import to_json


def nearest_to_joint_median(
    r0_m: ArrayLike, theta0_arcsec: ArrayLike, errors_nm: ArrayLike, n: int = 50
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Rows of the ``n`` profiles nearest to the joint median (percentile-rank distance to
    (50, 50, 50)), nearest first, and their distances in percentile points."""
    r0 = np.asarray(r0_m, float).ravel()
    th = np.asarray(theta0_arcsec, float).ravel()
    e = np.asarray(errors_nm, float).ravel()
    if not (r0.size == th.size == e.size) or e.size == 0:
        raise ValueError(
            f"r0_m, theta0_arcsec, errors_nm: need equal non-zero lengths, got {r0.size}, "
            f"{th.size}, {e.size}")
    d = np.sqrt((percentile_ranks(r0) - 50) ** 2 + (percentile_ranks(th) - 50) ** 2
                + (percentile_ranks(e) - 50) ** 2)
    k = max(1, min(int(n), e.size))
    order = np.lexsort((np.arange(e.size), d))[:k]
    return order.astype(np.int64), d[order]


@dataclass
class AveragingStudy:
    """Cumulative averages of the selected profiles against N = 1 … n.

    ``index`` (n,) rows of the selected profiles (nearest first); ``mean_cn2dh`` and
    ``median_cn2dh`` (n, L) the cumulative mean and normalised median profiles; for each kind
    (``mean``, ``median``) ``r0_m``, ``theta0_arcsec``, ``gl_fraction`` and ``error_nm`` (n,);
    ``member_error_nm`` (n,) the selected profiles' own errors and
    ``member_median_error_nm`` (n,) the running median of those (what the average "should" give).
    """

    asterism_arcmin: float
    heights_m: NDArray[np.float64]
    index: NDArray[np.int64]
    ids: list[str] | None
    distance: NDArray[np.float64]
    mean_cn2dh: NDArray[np.float64]
    median_cn2dh: NDArray[np.float64]
    reference_total_cn2dh: float
    stats: dict[str, dict[str, NDArray[np.float64]]]
    member_error_nm: NDArray[np.float64]
    member_median_error_nm: NDArray[np.float64]

    @property
    def n(self) -> NDArray[np.int64]:
        return np.arange(1, self.index.size + 1)

    def to_dict(self, profiles: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {
            "asterism_arcmin": self.asterism_arcmin, "n": self.n, "index": self.index,
            "ids": self.ids, "distance": self.distance,
            "reference_total_cn2dh": self.reference_total_cn2dh, "stats": self.stats,
            "member_error_nm": self.member_error_nm,
            "member_median_error_nm": self.member_median_error_nm,
        }
        if profiles:
            out.update(heights_m=self.heights_m, mean_cn2dh=self.mean_cn2dh,
                       median_cn2dh=self.median_cn2dh)
        return to_json(out)


def averaging_study(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    errors_nm: ArrayLike,
    asterism_arcmin: float,
    r0_m: ArrayLike | None = None,
    theta0_arcsec: ArrayLike | None = None,
    n: int = 50,
    system: SystemConfig | None = None,
    evaluate: Evaluator | None = None,
    reference_total_cn2dh: float | None = None,
    ids: Sequence[str] | None = None,
) -> AveragingStudy:
    """Run the averaging study at one asterism.

    Parameters
    ----------
    heights_m : (L,) altitude grid; cn2dh : (P, L) the database's profiles (m^(1/3)).
    errors_nm : (P,) the database's errors at ``asterism_arcmin``.
    r0_m, theta0_arcsec : (P,) optional, computed from the profiles when missing.
    n : number of profiles averaged (default 50).
    system, evaluate : how the averages' errors are computed (default: the engine for
        ``system``, which should be the database's).
    reference_total_cn2dh : Σ J the median profiles are scaled to; default the database median.
    """
    h = np.asarray(heights_m, dtype=float)
    j = np.atleast_2d(np.asarray(cn2dh, dtype=float))
    e = np.asarray(errors_nm, dtype=float).ravel()
    if e.size != j.shape[0]:
        raise ValueError(f"errors_nm: has {e.size} values for {j.shape[0]} profiles")
    r0 = prof.r0_from_cn2dh(j) if r0_m is None else np.asarray(r0_m, float)
    th = prof.theta0_arcsec(j, h) if theta0_arcsec is None else np.asarray(theta0_arcsec, float)
    idx, dist = nearest_to_joint_median(r0, th, e, n)
    ref = (float(np.median(j.sum(axis=1))) if reference_total_cn2dh is None
           else float(reference_total_cn2dh))
    sel = j[idx]
    mean = cumulative_mean_profiles(sel)
    med = cumulative_median_profiles(sel, ref)
    ev = evaluate or engine_evaluator(system)
    err = np.asarray(ev(h, np.concatenate([mean, med]), np.array([float(asterism_arcmin)])))
    err = err.reshape(2, idx.size)
    stats: dict[str, dict[str, NDArray[np.float64]]] = {}
    for k, (name, arr) in enumerate((("mean", mean), ("median", med))):
        stats[name] = {
            "r0_m": prof.r0_from_cn2dh(arr),
            "theta0_arcsec": prof.theta0_arcsec(arr, h),
            "gl_fraction": prof.ground_fraction(arr, h),
            "error_nm": err[k],
        }
    member = e[idx]
    running = np.array([np.median(member[: m + 1]) for m in range(idx.size)])
    return AveragingStudy(float(asterism_arcmin), h, idx,
                          None if ids is None else [str(ids[i]) for i in idx], dist, mean, med,
                          ref, stats, member, running)
