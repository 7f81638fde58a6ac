"""Reference tomographic errors from TipTop's Fourier model P3 (PyPI ``astro-p3``), on our problem.

:func:`p3_tomography` writes a P3 parameter file and runs
``p3.aoSystem.fourierModel.fourierModel`` (CPU, ``P3_DISABLE_GPU=TRUE``) so that it solves exactly
the model (docs/design.md): on-axis science at ``system.wavelength_m``, K guide stars evenly
on a circle of radius Θ/2 (the first on the x axis) at the LGS altitude (or at infinity), telescope
diameter D, Shack-Hartmann subaperture d, one DM at 0 m with the given pitch, von Kármán L0, MMSE
tomography with the *true* layers as prior, white noise at the science wavelength, and nothing
else (no servo lag, aliasing, fitting, ...). What had to be set or patched in P3, and why:

- ``NumberReconstructedLayers`` = the true number of layers. P3's default (10) would compress the
  profile into 10 equivalent layers for the reconstructor (``FourierUtils.eqLayers``), a different
  (sub-optimal) reconstructor from ours.
- ``computeFocalAnisoCov=False``: P3 classifies several NGS as 'SCAO' and would build a
  single-conjugate anisoplanatism structure function for them, which fails and is not used.
- ``AoArea = 'square'``: the PSDs are masked with ``|fx|, |fy| < kc`` (``kc = 1/(2 pitch)``) as
  ours. But ``spatialReconstructor`` and ``optimalProjector`` build the DM projection
  ``PbetaDM``/``Pdm`` with a *circular* mask ``k <= kc`` whatever AoArea says, so the corners of
  the square would be left uncorrected (full turbulence there, no noise).
  :class:`_SquareAreaFourierModel` widens the ``kc`` those two methods see to the circle
  circumscribing the square (√2 kc), so the DM acts on the whole square; the PSDs stay masked by
  P3's own square ``mskInAO_``.
- Noise: ``NoiseVariance`` is in rad² *at the science wavelength*
  (``system.noise_rad2_at_science``), the same on every guide star. P3's tomographic ``noisePSD``
  multiplies the propagated noise by a closed-loop gain ``g = min(0.8, 0.4 + 0.1333 delay)²``,
  which can never be 1. We set the loop delay to 0 frames (g = 0.16) and divide P3's noise PSD by
  g, computed with P3's own formula.
- No temporal error: all wind speeds are 0 (P3's ``spatioTemporalPSD`` then has no servo-lag phase
  and the WFS temporal sinc is 1); the loop gain is kept > 0 only because gain 0 switches P3 to
  its open-loop branch. Aliasing is replaced by zero (:class:`_SquareAreaFourierModel` overrides
  ``aliasingPSD``): it is not part of our problem and costs time. Fitting, chromatism and
  differential refraction are computed by P3 but not read.
- The grid: P3's PSD step is ``PSDstep = psInMas / (λ rad2mas k)`` with ``k = ceil(2/samp)`` and
  ``samp = λ rad2mas / (psInMas D)``, i.e. ``1/(k samp D)``: it is set by the *science camera
  pixel scale* and wavelength (``1/(2D)`` for a Nyquist-sampled PSF, ``1/(2.9 D)`` for TipTop's
  HARMONI example in K band). ``psd_step_factor = F`` picks a step of about ``1/(F D)``: we choose
  the odd number N of cells nearest ``2 kc F D`` and the pixel scale that makes ``PSDstep = 2 kc /
  N``, so P3's nodes are the centres of N × N equal cells tiling the controlled square exactly (a
  midpoint rule) and P3's own normalisation ``dk = 2 kc / resAO`` equals the cell size.
- Normalisation: P3's component PSDs (``psdSpatioTemporal``, ``psdNoise``) are in rad² m² at the
  science wavelength, sampled on that grid; we integrate ``Σ PSD × PSDstep²`` in rad² and convert
  to nm by ``λ/2π``. (P3's returned total ``PSD`` is the same times ``(dk λ 1e9 / 2π)²``, nm² per
  cell.)
- The turbulence PSD constant is P3's exact ``(24 Γ(6/5)/5)^(5/6) Γ(11/6)²/(2 π^(11/3)) =
  0.022896``; r0 is computed from Σ J by ``r0 = (0.423 k² Σ J)^(-3/5)`` (tomoscope's convention)
  and the layer weights are J / Σ J.
- Unsensed layers (h ≥ H, LGS only): P3 leaves them uncorrected *without* the piston filter
  (``w_unsensed × Wphi``), while tomoscope applies the piston filter to them too. Profiles below H
  are not affected; the agreement tests use only those.

Run ``python -m tests.fourier.p3_reference --table`` (from the repository root) to re-make the
convergence and agreement tables of docs/validation.md.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
import tempfile
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tomoscope.fourier.system import SystemConfig

# P3 picks CuPy at import time unless told not to; it also imports matplotlib.
os.environ.setdefault("P3_DISABLE_GPU", "TRUE")
os.environ.setdefault("MPLBACKEND", "Agg")

RAD2MAS = 3600.0 * 180.0 * 1000.0 / math.pi
ARCMIN_IN_ARCSEC = 60.0


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence P3's prints and warnings (it prints on import and warns about unsensed layers)."""
    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def import_p3() -> Any:
    """Import and return ``p3.aoSystem.fourierModel`` (CPU), or raise ImportError."""
    with _quiet():
        from p3.aoSystem import fourierModel as fm_module
    return fm_module


def p3_version() -> str:
    from importlib.metadata import version

    return version("astro-p3")


def _model_class() -> type:
    """fourierModel with the DM acting on the whole square controlled area and no aliasing."""
    fm_module = import_p3()
    base = fm_module.fourierModel

    class _SquareAreaFourierModel(base):  # type: ignore[misc, valid-type]
        def spatialReconstructor(self, MV: int = 0) -> None:
            # P3 masks the DM projection with k <= kc (a circle) even for AoArea = 'square';
            # a circle of radius sqrt(2) kc contains the whole square, so the DM controls every
            # frequency of the square, as in tomoscope. The PSDs keep P3's square mask.
            kc = self.freq.kc_
            self.freq.kc_ = kc * math.sqrt(2.0) * (1.0 + 1e-9)
            try:
                super().spatialReconstructor(MV=MV)
            finally:
                self.freq.kc_ = kc

        # With reduce_memory=True P3 drops its component PSDs once summed; keep the two we
        # integrate (rad² m², on the AO grid).
        def noisePSD(self) -> Any:
            psd = super().noisePSD()
            self.tomoscope_noise_psd = np.array(np.real(psd))
            return psd

        def spatioTemporalPSD(self) -> Any:
            psd = super().spatioTemporalPSD()
            self.tomoscope_tomography_psd = np.array(np.real(psd))
            return psd

        def aliasingPSD(self, *args: Any, **kwargs: Any) -> Any:
            # Aliasing is not part of the tomographic error; skip its (costly) computation. P3's
            # aliasing builds the single-conjugate filters Rx, Ry as a side effect, and
            # spatioTemporalPSD reads them (without using them for several guide stars).
            if not hasattr(self, "Rx"):
                self.reconstructionFilter()
            return np.zeros((self.freq.resAO, self.freq.resAO))

    return _SquareAreaFourierModel


def _grid(system: SystemConfig, psd_step_factor: float) -> tuple[int, float]:
    """Number of cells N (odd) across the controlled square and the PSD step 2 kc / N in m⁻¹."""
    kc = system.cutoff_frequency
    n = 2 * round((2.0 * kc * psd_step_factor * system.telescope_diameter_m - 1.0) / 2.0) + 1
    return int(n), 2.0 * kc / n


def _ini_text(heights_m: np.ndarray, weights: np.ndarray, r0_m: float, system: SystemConfig,
              asterism_diameter_arcmin: float, psd_step_factor: float) -> str:
    """P3 parameter file for one profile (r0 at 500 nm and zenith, weights summing to 1)."""
    n_cells, step = _grid(system, psd_step_factor)
    # Slightly finer than 2 kc / N so that P3's int(2 kc / PSDstep) is N and not N - 1 by rounding.
    step_p3 = step / (1.0 + 1e-9)
    wvl = system.wavelength_m
    ps_mas = step_p3 * wvl * RAD2MAS  # PSDstep = psInMas / (λ rad2mas) when samp >= 2 (k = 1)
    k = system.n_lgs
    radius_arcsec = 0.5 * asterism_diameter_arcmin * ARCMIN_IN_ARCSEC
    azimuths = [360.0 * i / k for i in range(k)]
    n_lenslets = max(1, round(system.telescope_diameter_m / system.subaperture_m))
    n_act = round(system.telescope_diameter_m / system.dm_pitch_m) + 1
    height = 0.0 if system.lgs_altitude_m is None else float(system.lgs_altitude_m)
    noise = system.noise_rad2_at_science
    nl = len(heights_m)

    def lst(values: Any) -> str:
        return "[" + ", ".join(repr(float(v)) for v in values) + "]"

    return f"""[telescope]
TelescopeDiameter = {system.telescope_diameter_m!r}
ZenithAngle = {float(system.zenith_deg)!r}
ObscurationRatio = 0.0
Resolution = 64

[atmosphere]
Wavelength = 500e-9
r0_value = {r0_m!r}
L0 = {system.outer_scale_m!r}
Cn2Weights = {lst(weights)}
Cn2Heights = {lst(heights_m)}
WindSpeed = {lst([0.0] * nl)}
WindDirection = {lst([0.0] * nl)}

[sources_science]
Wavelength = [{wvl!r}]
Zenith = [0.0]
Azimuth = [0.0]

[sources_HO]
Wavelength = [{system.noise_wavelength_m!r}]
Zenith = {lst([radius_arcsec] * k)}
Azimuth = {lst(azimuths)}
Height = {height!r}

[sensor_science]
PixelScale = {ps_mas!r}
FieldOfView = {n_cells + 2}

[sensor_HO]
WfsType = 'Shack-Hartmann'
NumberLenslets = {[n_lenslets] * k}
SizeLenslets = {lst([system.subaperture_m] * k)}
NoiseVariance = {lst([noise] * k)}
PixelScale = 1000
FieldOfView = 10
NumberPhotons = {[1000.0] * k}
SpotFWHM = {[[0.0, 0.0, 0.0]] * k}

[DM]
NumberActuators = [{n_act}]
DmPitchs = [{system.dm_pitch_m!r}]
DmHeights = [0.0]
OptimizationZenith = [0.0]
OptimizationAzimuth = [0.0]
OptimizationWeight = [1.0]
OptimizationConditioning = 1.0e2
NumberReconstructedLayers = {nl}
AoArea = 'square'

[RTC]
LoopGain_HO = 0.5
SensorFrameRate_HO = 1000.0
LoopDelaySteps_HO = 0
"""


def p3_noise_gain(delay_frames: float) -> float:
    """P3's closed-loop gain on the tomographic noise PSD (``fourierModel.noisePSD``)."""
    return min(0.8, 0.4 + 0.1333 * delay_frames) ** 2


def p3_tomography(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    system: SystemConfig,
    psd_step_factor: float = 4,
    asterism_diameter_arcmin: float | None = None,
    workdir: str | os.PathLike[str] | None = None,
) -> dict[str, float]:
    """On-axis MMSE tomographic error of one profile computed by P3 (see the module docstring).

    Parameters
    ----------
    heights_m : array (L,)
        Layer altitudes above the telescope at zenith, in metres.
    cn2dh : array (L,)
        Integrated strengths J in m^(1/3).
    system : SystemConfig
        The AO system (at least two guide stars: P3 treats one as single-conjugate AO).
    psd_step_factor : float
        P3's frequency step is about 1/(psd_step_factor × D); must be >= 2.
    asterism_diameter_arcmin : float, optional
        Θ, defaults to ``system.asterism_diameter_arcmin``.
    workdir : path, optional
        Where to write the .ini file (a temporary directory by default).

    Returns
    -------
    dict
        ``total_nm``, ``tomography_nm``, ``noise_nm`` (nm rms at the science wavelength),
        ``seconds`` (wall time of the fourierModel evaluation, parameter parsing included),
        ``n_cells`` and ``psd_step`` (m⁻¹) of the grid used.
    """
    h = np.asarray(heights_m, dtype=float)
    j = np.asarray(cn2dh, dtype=float)
    if h.ndim != 1 or h.shape != j.shape:
        raise ValueError(
            f"heights_m and cn2dh must be 1-D of equal length, got {h.shape}, {j.shape}")
    if system.n_lgs < 2:
        raise ValueError("n_lgs: P3's tomographic branch needs at least two guide stars")
    if psd_step_factor < 2:
        raise ValueError("psd_step_factor must be >= 2 (P3 oversamples the PSF otherwise)")
    theta = system.asterism_diameter_arcmin if asterism_diameter_arcmin is None \
        else float(asterism_diameter_arcmin)
    k500 = 2.0 * math.pi / 500e-9
    r0 = (0.423 * k500**2 * j.sum()) ** (-3.0 / 5.0)
    text = _ini_text(h, j / j.sum(), r0, system, theta, psd_step_factor)
    model_class = _model_class()
    with contextlib.ExitStack() as stack:
        if workdir is None:
            workdir = stack.enter_context(tempfile.TemporaryDirectory(prefix="p3_"))
        path = Path(workdir) / "tomoscope.ini"
        path.write_text(text, encoding="utf-8")
        with _quiet():
            t0 = time.perf_counter()
            fm = model_class(str(path), calcPSF=False, verbose=False, display=False,
                             getErrorBreakDown=False, computeFocalAnisoCov=False,
                             reduce_memory=False)
            seconds = time.perf_counter() - t0
    if getattr(fm.ao, "error", False):
        raise RuntimeError(f"P3 rejected the parameter file {path}")
    step = float(fm.freq.PSDstep)
    cell = step**2
    tomo_rad2 = float(np.real(np.sum(fm.tomoscope_tomography_psd[:, :, 0]))) * cell
    gain = p3_noise_gain(float(fm.ao.rtc.holoop["delay"]))
    noise_rad2 = float(np.real(np.sum(fm.tomoscope_noise_psd[:, :, 0]))) * cell / gain
    rad2nm = system.wavelength_m * 1e9 / (2.0 * math.pi)
    return {
        "total_nm": math.sqrt(tomo_rad2 + noise_rad2) * rad2nm,
        "tomography_nm": math.sqrt(max(tomo_rad2, 0.0)) * rad2nm,
        "noise_nm": math.sqrt(max(noise_rad2, 0.0)) * rad2nm,
        "seconds": seconds,
        "n_cells": float(fm.freq.resAO),
        "psd_step": step,
    }


# ---------------------------------------------------------------------------------------------
# Comparison cases, shared by test_p3_agreement.py and the tables of docs/validation.md.

ESO35_THETAS_ARCMIN = (1.0, 2.0, 4.0)


@dataclass(frozen=True)
class ThinLayerCase:
    """A profile of a few discrete layers and the system it is compared on.

    ``fractions`` are relative strengths (any scale), ``r0_m`` the Fried parameter at 500 nm;
    ``system`` holds the overrides of the reference system; ``step_factor`` is the P3 grid used
    for the comparison (chosen by the convergence study, see :func:`convergence_rows`).
    """

    name: str
    heights_m: tuple[float, ...]
    fractions: tuple[float, ...]
    r0_m: float
    theta_arcmin: float
    system: dict[str, Any] = field(default_factory=dict)
    step_factor: float = 8.0

    def cn2dh(self) -> np.ndarray:
        from tomoscope.atmosphere.profile import cn2dh_from_fractions

        return np.asarray(cn2dh_from_fractions(np.asarray(self.fractions), self.r0_m))

    def system_config(self) -> SystemConfig:
        return SystemConfig().replace(asterism_diameter_arcmin=self.theta_arcmin, **self.system)

    @property
    def guide_stars(self) -> str:
        s = self.system_config()
        kind = "NGS" if s.lgs_altitude_m is None else "LGS"
        return f"{s.n_lgs} {kind}"


NGS: dict[str, Any] = {"lgs_altitude_m": None}
NO_NOISE: dict[str, Any] = {"noise_rad2": 0.0}

THIN_LAYER_CASES: tuple[ThinLayerCase, ...] = (
    ThinLayerCase("ground + 16 km", (0.0, 16000.0), (0.6, 0.4), 0.157, 4.0, step_factor=16.0),
    ThinLayerCase("ground + 12 km", (0.0, 12000.0), (0.7, 0.3), 0.157, 2.0, NGS, step_factor=16.0),
    ThinLayerCase("ground + strong 14 km", (0.0, 14000.0), (0.3, 0.7), 0.10, 2.0, step_factor=16.0),
    ThinLayerCase("three equal layers", (0.0, 5000.0, 10000.0), (1.0, 1.0, 1.0), 0.157, 2.0),
    ThinLayerCase("near-degenerate pair", (0.0, 8000.0, 8250.0), (0.5, 0.25, 0.25), 0.157, 4.0,
                  step_factor=16.0),
    ThinLayerCase("four layers", (0.0, 2000.0, 7000.0, 14000.0), (0.5, 0.15, 0.2, 0.15), 0.157,
                  4.0, NGS),
    ThinLayerCase("six equal layers", (0.0, 3000.0, 6000.0, 9000.0, 12000.0, 15000.0),
                  (1.0,) * 6, 0.157, 1.0),
    ThinLayerCase("six layers, noise 4 rad²", (0.0, 500.0, 2000.0, 6000.0, 11000.0, 17000.0),
                  (0.45, 0.15, 0.1, 0.1, 0.15, 0.05), 0.157, 2.0, {**NGS, "noise_rad2": 4.0}),
    ThinLayerCase("four layers, 3 LGS, no noise", (0.0, 6000.0, 12000.0, 16000.0),
                  (0.55, 0.15, 0.2, 0.1), 0.157, 2.0, {**NO_NOISE, "n_lgs": 3}),
    ThinLayerCase("five layers, 4 NGS, no noise", (0.0, 1000.0, 4000.0, 9000.0, 15000.0),
                  (0.5, 0.1, 0.15, 0.15, 0.1), 0.157, 4.0, {**NGS, **NO_NOISE, "n_lgs": 4}),
    ThinLayerCase("ground + close pair, 2 LGS, no noise", (0.0, 10000.0, 10500.0),
                  (0.6, 0.2, 0.2), 0.157, 1.0, {**NO_NOISE, "n_lgs": 2}),
    ThinLayerCase("ground + 16 km, 1 arcmin", (0.0, 16000.0), (0.6, 0.4), 0.157, 1.0, NGS,
                  step_factor=16.0),
)


def convergence_rows(
    factors: tuple[float, ...] = (4.0, 8.0, 16.0),
    cases: tuple[ThinLayerCase, ...] | None = None,
    eso: tuple[tuple[str, float], ...] = (("eso35-median", 4.0),),
    eso_factors: tuple[float, ...] = (4.0, 6.0, 8.0),
) -> list[dict[str, Any]]:
    """P3's result against its grid step, for the cases given (default: the hardest ones)."""
    from tomoscope.atmosphere.reference import reference_profile

    if cases is None:
        hard = {"ground + 16 km", "near-degenerate pair", "four layers", "six layers, noise 4 rad²",
                "ground + close pair, 2 LGS, no noise"}
        cases = tuple(c for c in THIN_LAYER_CASES if c.name in hard)
    rows: list[dict[str, Any]] = []
    for c in cases:
        for f in factors:
            r = p3_tomography(c.heights_m, c.cn2dh(), c.system_config(), psd_step_factor=f)
            rows.append({"profile": c.name, "theta": c.theta_arcmin, "gs": c.guide_stars,
                         "factor": f, **r})
    for name, theta in eso:
        p = reference_profile(name)
        for f in eso_factors:
            r = p3_tomography(p.heights_m, p.cn2dh, SystemConfig(), psd_step_factor=f,
                              asterism_diameter_arcmin=theta)
            rows.append({"profile": name, "theta": theta, "gs": "6 LGS", "factor": f, **r})
    return rows


def convergence_markdown(rows: list[dict[str, Any]]) -> str:
    """Markdown table of :func:`convergence_rows`, each row relative to the finest grid."""
    lines = ["| profile | Θ (′) | guide stars | step | N | total nm | tomography nm | noise nm "
             "| total vs finest | s |", "|---|---|---|---|---|---|---|---|---|---|"]
    finest: dict[tuple[str, float], dict[str, Any]] = {}
    for r in rows:
        key = (r["profile"], r["theta"])
        if key not in finest or r["factor"] > finest[key]["factor"]:
            finest[key] = r
    for r in rows:
        ref = finest[(r["profile"], r["theta"])]["total_nm"]
        lines.append(
            f"| {r['profile']} | {r['theta']:g} | {r['gs']} | 1/({r['factor']:g} D) "
            f"| {int(r['n_cells'])} | {r['total_nm']:.3f} | {r['tomography_nm']:.3f} "
            f"| {r['noise_nm']:.3f} | {100 * (r['total_nm'] / ref - 1):+.2f} % "
            f"| {r['seconds']:.1f} |")
    return "\n".join(lines)


ESO35_STEP_FACTOR = 4.0
"""P3 grid for the ESO 35-layer comparisons: 1/(4 D) is within 0.3 % of 1/(8 D) on the total and
the tomographic part but 1.5 % low on the propagated noise (see the convergence table); a finer
grid costs 2-4 times more time and memory (2.5 GB at 1/(4 D), 5.5 GB at 1/(6 D)) on 35 layers."""


def agreement_rows(include_eso: bool = True) -> list[dict[str, Any]]:
    """tomoscope's engine and P3 on every comparison case: one dict per (profile, Θ)."""
    from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
    from tomoscope.fourier import tomographic_error

    rows: list[dict[str, Any]] = []
    if include_eso:
        for name in ESO35_NAMES:
            p = reference_profile(name)
            system = SystemConfig()
            eng = tomographic_error(p.heights_m, p.cn2dh, system, ESO35_THETAS_ARCMIN)
            for i, theta in enumerate(ESO35_THETAS_ARCMIN):
                ref = p3_tomography(p.heights_m, p.cn2dh, system, ESO35_STEP_FACTOR, theta)
                rows.append(_row(name, theta, "6 LGS", ESO35_STEP_FACTOR, eng, i, ref))
    for c in THIN_LAYER_CASES:
        system = c.system_config()
        eng = tomographic_error(np.asarray(c.heights_m), c.cn2dh(), system, [c.theta_arcmin])
        ref = p3_tomography(c.heights_m, c.cn2dh(), system, c.step_factor, c.theta_arcmin)
        rows.append(_row(c.name, c.theta_arcmin, c.guide_stars, c.step_factor, eng, 0, ref))
    return rows


def _row(name: str, theta: float, gs: str, factor: float, eng: Any, i: int,
         ref: dict[str, float]) -> dict[str, Any]:
    return {"profile": name, "theta": theta, "gs": gs, "factor": factor,
            "engine_total_nm": float(eng.total_nm[i]),
            "engine_tomography_nm": float(eng.tomography_nm[i]),
            "engine_noise_nm": float(eng.noise_nm[i]),
            "engine_rel_error_estimate": float(eng.rel_error_estimate[i]),
            "p3_total_nm": ref["total_nm"], "p3_tomography_nm": ref["tomography_nm"],
            "p3_noise_nm": ref["noise_nm"], "p3_seconds": ref["seconds"]}


def _pct(a: float, b: float) -> str:
    return "n/a" if b == 0 else f"{100 * (a / b - 1):+.2f} %"


def agreement_markdown(rows: list[dict[str, Any]]) -> str:
    """Markdown agreement table: total, tomographic and noise parts, tomoscope against P3."""
    lines = ["| profile | Θ (′) | guide stars | P3 step | tomoscope nm | P3 nm | diff | "
             "tomo. nm (ts / P3) | diff | noise nm (ts / P3) | diff | P3 s |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['profile']} | {r['theta']:g} | {r['gs']} | 1/({r['factor']:g} D) "
            f"| {r['engine_total_nm']:.2f} | {r['p3_total_nm']:.2f} "
            f"| {_pct(r['engine_total_nm'], r['p3_total_nm'])} "
            f"| {r['engine_tomography_nm']:.2f} / {r['p3_tomography_nm']:.2f} "
            f"| {_pct(r['engine_tomography_nm'], r['p3_tomography_nm'])} "
            f"| {r['engine_noise_nm']:.2f} / {r['p3_noise_nm']:.2f} "
            f"| {_pct(r['engine_noise_nm'], r['p3_noise_nm'])} | {r['p3_seconds']:.1f} |")
    return "\n".join(lines)


def _main(argv: list[str]) -> int:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--convergence", action="store_true", help="print the P3 grid study")
    parser.add_argument("--table", action="store_true",
                        help="print the grid study and the agreement table (markdown)")
    args = parser.parse_args(argv)
    if args.convergence or args.table:
        print(convergence_markdown(convergence_rows()), flush=True)
    if args.table:
        print()
        print(agreement_markdown(agreement_rows()))
    return 0


if __name__ == "__main__":  # pragma: no cover - exercised by hand
    sys.exit(_main(sys.argv[1:]))
