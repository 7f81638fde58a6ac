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
    errors (median, Q1-Q4) in the database's distribution, if given.
    """

    asterisms_arcmin: tuple[float, ...]
    quartiles_nm: NDArray[np.float64]
    asterism_arcmin: float
    spearman: dict[str, float]
    tolerance: float
    near_median_errors_nm: NDArray[np.float64]
    eso35_percentiles: NDArray[np.float64] | None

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
                          float(asterism_arcmin), rho, float(tolerance), e2[near], eso_pct)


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
