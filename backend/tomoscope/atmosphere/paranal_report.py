"""The published Paranal statistics the generator is made to, beside a database's own.

:func:`calibration_report` lists each published statistic (Osborn et al. 2018's Stereo-SCIDAR
data first, then TipTop's model) with the value of any profile set (generated or imported);
``tomoscope generate --report`` prints it. The generator itself is
:mod:`tomoscope.atmosphere.generator`; the sources and their priority are in docs/generator.md.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.generator import (
    MEDIAN_PROFILE_SHARES,
    R0_MEDIAN_M,
    TAU0_MEDIAN_MS,
    THETA0_MEDIAN_ARCSEC,
)
from tomoscope.atmosphere.layers import LAYER_WINDOWS_M, ThinLayers
from tomoscope.atmosphere.profileset import ProfileSet


class CalibrationRow(NamedTuple):
    """One line of the calibration report: a published statistic and its generated value.

    ``target`` is None where nothing is published (spreads reported for information).
    """

    quantity: str
    target: float | None
    generated: float
    source: str = ""


OSBORN = "Osborn 2018"
TIPTOP = "TipTop 2016-21"


def calibration_report(
    profiles: ProfileSet, layers: ThinLayers | None = None
) -> list[CalibrationRow]:
    """Published Paranal statistics beside those of ``profiles``.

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
        CalibrationRow("median r0 [m]", R0_MEDIAN_M, float(np.median(par["r0_m"])), OSBORN),
        CalibrationRow("median seeing [arcsec]", 0.64, float(np.median(par["seeing_arcsec"])),
                       OSBORN),
        CalibrationRow("median theta0 [arcsec]", THETA0_MEDIAN_ARCSEC,
                       float(np.median(par["theta0_arcsec"])), OSBORN),
    ]
    tau = par["tau0_ms"].to_numpy()
    if np.isfinite(tau).any():
        rows.append(CalibrationRow("median tau0 [ms]", TAU0_MEDIAN_MS, float(np.nanmedian(tau)),
                                   OSBORN))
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
        CalibrationRow("fraction below 1 km: per-profile median", 0.625, float(p50), TIPTOP),
        CalibrationRow("fraction below 1 km: 1st percentile", 0.13, float(p1), TIPTOP),
        CalibrationRow("fraction below 1 km: 99th percentile", 0.94, float(p99), TIPTOP),
    ]
    low = j[:, h < 1000.0].sum(axis=1)
    rows.append(CalibrationRow("share of the below-1-km turbulence in the lowest bin: median",
                               0.70, float(np.median(j[:, 0] / low)), TIPTOP))
    # Osborn's shares are read off the bin-wise median profile; the Σ J-weighted mean profile
    # and the per-profile median are other statistics of the same data, reported beside them.
    mean_profile = j.mean(axis=0)
    median_profile = np.median(j, axis=0)
    for below, target in MEDIAN_PROFILE_SHARES:
        label = f"fraction below {below / 1000:g} km"
        rows += [
            CalibrationRow(f"{label}: median profile", target,
                           float(prof.ground_fraction(median_profile, h, below)), OSBORN),
            CalibrationRow(f"{label}: mean profile", None,
                           float(prof.ground_fraction(mean_profile, h, below))),
            CalibrationRow(f"{label}: per-profile median", None,
                           float(np.median(prof.ground_fraction(j, h, below)))),
        ]
    if layers is not None:
        rows.append(CalibrationRow("background share of the free atmosphere: median", 0.31,
                                   float(np.median(layers.background_fraction)), TIPTOP))
        n5, n50, n95 = np.percentile(layers.n_layers, [5, 50, 95])
        rows += [CalibrationRow(f"layers carrying >= 1 % of Sigma J: {label}", None, float(v))
                 for label, v in (("5th percentile", n5), ("median", n50),
                                  ("95th percentile", n95))]
        t_med, t_p95 = layer_targets_of_free_atmosphere()
        free = 1.0 - f1
        for i in range(5):
            lo, hi = LAYER_WINDOWS_M[i]
            tag = f"layer {i + 1} ({lo / 1000:g}-{hi / 1000:g} km)"
            frac = layers.fraction[:, i] / free * 100.0
            rows += [
                CalibrationRow(f"{tag}: median altitude [km]", PUBLISHED_LAYER_ALTITUDE_KM[i],
                               float(np.nanmedian(layers.heights_m[:, i])) / 1000.0, TIPTOP),
                CalibrationRow(f"{tag}: median strength [% of FA]", 100.0 * t_med[i],
                               float(np.median(frac)), TIPTOP),
                CalibrationRow(f"{tag}: 95th pct strength [% of FA]", 100.0 * t_p95[i],
                               float(np.percentile(frac, 95)), TIPTOP),
                CalibrationRow(f"{tag}: median strength [% of Sigma J]", None,
                               float(np.median(layers.fraction[:, i] * 100.0))),
            ]
    return rows


PUBLISHED_LAYER_ALTITUDE_KM = (1.6, 3.5, 6.9, 13.0, 17.9)
PUBLISHED_LAYER_MEDIAN_PERCENT = (3.0, 2.4, 3.0, 4.3, 0.4)
PUBLISHED_LAYER_P95_PERCENT = (26.0, 20.0, 21.0, 21.0, 2.8)
"""TipTop's statistical model of the 2016-2021 Stereo-SCIDAR data, in % of Σ J at its median
ground fraction TIPTOP_F1_MEDIAN."""
TIPTOP_F1_MEDIAN = 0.625
"""The median fraction below 1 km at which TipTop's layer strengths are quoted. In TipTop's model
the layers share a fixed part of the free atmosphere (its background carries 31 % of it), so the
statistic that carries over to a stronger free atmosphere is the strength as a fraction of the
free atmosphere: the published % of Σ J divided by 1 - 0.625."""


def layer_targets_of_free_atmosphere() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """TipTop's layer medians and 95th percentiles as fractions of the free atmosphere."""
    scale = 100.0 * (1.0 - TIPTOP_F1_MEDIAN)
    return (np.asarray(PUBLISHED_LAYER_MEDIAN_PERCENT) / scale,
            np.asarray(PUBLISHED_LAYER_P95_PERCENT) / scale)


def format_calibration_report(rows: list[CalibrationRow]) -> str:
    """The report as an aligned text table: quantity, target, generated, generated/target."""
    width = max(len(r.quantity) for r in rows)
    src = max(len("source"), *(len(r.source) for r in rows))
    lines = [f"{'quantity':<{width}}  {'target':>9}  {'generated':>9}  {'ratio':>6}  "
             f"{'source':<{src}}"]
    lines.append("-" * len(lines[0]))
    for r in rows:
        target = "-" if r.target is None else f"{r.target:.4g}"
        ratio = "" if r.target is None or r.target == 0 else f"{r.generated / r.target:.3f}"
        lines.append(f"{r.quantity:<{width}}  {target:>9}  {r.generated:>9.4g}  {ratio:>6}  "
                     f"{r.source:<{src}}")
    return "\n".join(lines)
