"""Writing TipTop / P3 parameter files: the ``[atmosphere]`` section of each profile
(:func:`write_tiptop_ini`, which :mod:`tomoscope.atmosphere.formats.tiptop_ini` reads back), and
a complete TipTop parameter file for one profile and a system (:func:`tiptop_parameter_file`),
with the P3 conventions it is written in (photon noise, WFS pixels, loop delay).
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.export_sim import P3_SEEING_COEF, format_p3_ini
from tomoscope.atmosphere.formats.common import atomic_open
from tomoscope.atmosphere.formats.tiptop_ini import RAD2ARCSEC
from tomoscope.atmosphere.profileset import ProfileSet

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def write_tiptop_ini(ps: ProfileSet, path: Path, outer_scale_m: float = 25.0) -> list[Path]:
    """One ``[atmosphere]`` file per profile: ``path`` itself for one profile (unless it is a
    folder), else ``<folder>/<id>.ini`` (characters other than letters, digits, ``._-`` in ids
    become ``_``)."""
    ids = [str(i) for i in ps.ids]
    if path.is_dir() or str(path).endswith(("/", "\\")):
        names = [_UNSAFE.sub("_", i) or "profile" for i in ids]
        if len(set(names)) != len(names):
            raise ValueError("path: two profile ids give the same file name")
        targets = [path / f"{n}.ini" for n in names]
    elif len(ps) == 1:
        targets = [path]
    else:
        raise ValueError(f"path: {len(ps)} profiles need a folder (one .ini file per profile), "
                         f"got the file {path}")
    texts = []
    for i, target in enumerate(targets):
        wind = None
        if ps.wind_speed_m_s is not None and np.isfinite(ps.wind_speed_m_s[i]).all():
            wind = ps.wind_speed_m_s[i]
        texts.append((target, format_p3_ini(heights_m=ps.heights_m, cn2dh=ps.cn2dh[i],
                                            wind_speed_m_s=wind, outer_scale_m=outer_scale_m,
                                            name=" ".join(ids[i].split()))))
    for target, text in texts:
        with atomic_open(target) as fh:
            fh.write(text.encode("utf-8"))
    return targets


# -- a complete TipTop parameter file -------------------------------------------------------------
SCIENCE_BANDS_M = {"V": 500e-9, "J": 1.25e-6, "H": 1.65e-6, "K": 2.2e-6}
"""Science wavelengths the dashboard offers (V: the reference system's 500 nm)."""
TIPTOP_LOOP_DELAY_FRAMES = 2.0
"""TipTop/P3's default ``[RTC] LoopDelaySteps_HO``, written when the system reports open-loop
noise."""


def p3_photons_for_noise(noise_rad2: float) -> float:
    """``NumberPhotons`` per subaperture and frame that give ``noise_rad2`` (rad² at the WFS
    wavelength) in P3's Shack-Hartmann noise model (``p3.aoSystem.sensor.NoiseVariance``).

    With ``Algorithm = 'cog'``, no read-out noise, an excess factor of 1 and a pixel wider than
    both the diffraction and the seeing spot (P3 then counts the spot as one pixel, N_T = N_D = 1),
    P3's centroid noise is the photon noise π² / (2 ln 2 N_ph) alone (Thomas et al. 2006).
    P3 computes it at the WFS wavelength and scales it by (λ_WFS / λ_science)² itself, so the
    file stays right when the science wavelength is edited.
    """
    return math.pi**2 / (2.0 * math.log(2.0) * noise_rad2)


def p3_wfs_pixel_arcsec(wfs_wavelength_m: float, subaperture_m: float) -> float:
    """A WFS pixel that holds the whole spot: twice λ/d, and at least 20″ (the seeing spot at
    the WFS is < 3″ for any r0 > 5 cm), so that P3's noise does not depend on the seeing."""
    return max(20.0, 2.0 * RAD2ARCSEC * wfs_wavelength_m / subaperture_m)


def _arr(a: Any) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.asarray(a, float).ravel()) + "]"


def tiptop_parameter_file(
    heights_m: Any,
    cn2dh: Any,
    system: Any,
    *,
    wind_speed_m_s: Any = None,
    wind_direction_deg: Any = None,
    asterism_arcmin: float | None = None,
    science_wavelength_m: float | None = None,
    header: list[str] | None = None,
) -> str:
    """A complete TipTop parameter file (telescope, atmosphere, science and guide-star sources,
    sensors, DM, RTC) for one profile and a :class:`~tomoscope.fourier.system.SystemConfig`,
    high-order part only, written to be edited.

    - ``[atmosphere]``: ``Seeing`` at 500 nm as 0.976 λ / r0 (P3's constant: it recovers this
      r0 exactly), weights summing to one, the profile's winds and directions where known
      (else 10 m/s and 0°, P3's defaults, said in a comment: neither enters the tomographic
      error).
    - ``[sources_science] Wavelength``: ``science_wavelength_m`` (default the system's).
    - the noise as photons (:func:`p3_photons_for_noise`), not as a ``NoiseVariance``: P3 takes
      a ``NoiseVariance`` at the *science* wavelength, so a file with one would silently change
      its noise when the science wavelength is edited. Zero noise is written as
      ``NoiseVariance = 0``, which holds at every wavelength.
    - ``[RTC] LoopDelaySteps_HO``: the system's ``noise_loop_delay_frames``, else TipTop's 2;
      TipTop's noise is then tomoscope's with that option (P3's closed-loop gain).
    - ``NumberReconstructedLayers``: the profile's layers (tomoscope's MMSE uses the true
      profile), ``AoArea = 'square'`` (tomoscope's controlled domain).
    """
    h = np.asarray(heights_m, float).ravel()
    j = np.asarray(cn2dh, float).ravel()
    if h.size != j.size:
        raise ValueError(f"cn2dh: has {j.size} layers, heights_m has {h.size}")
    prof.validate_layers(h, j)
    weights = j / float(np.sum(j))
    seeing = float(P3_SEEING_COEF * prof.WAVELENGTH_REF_M / prof.r0_from_cn2dh(j)
                   / prof.ARCSEC)
    notes: list[str] = []
    wind = None if wind_speed_m_s is None else np.asarray(wind_speed_m_s, float).ravel()
    if wind is None or wind.size != h.size or not np.isfinite(wind).all():
        wind = np.full(h.shape, 10.0)
        notes.append("; WindSpeed: not known for this profile, P3's default of 10 m/s")
    wdir = None if wind_direction_deg is None else np.asarray(wind_direction_deg, float).ravel()
    if wdir is None or wdir.size != h.size or not np.isfinite(wdir).all():
        wdir = np.zeros(h.shape)
        notes.append("; WindDirection: not known for this profile, P3's default of 0 deg "
                     "(directions enter TipTop's temporal terms only)")
    theta = float(system.asterism_diameter_arcmin if asterism_arcmin is None else asterism_arcmin)
    lam = float(system.wavelength_m if science_wavelength_m is None else science_wavelength_m)
    if not 1e-7 <= lam <= 1e-4:
        raise ValueError(f"science_wavelength_m: {lam:g} m is not a science wavelength")
    n = int(system.n_lgs)
    radius_arcsec = theta / 2 * 60.0
    lam_wfs = float(system.noise_wavelength_m)
    d = float(system.subaperture_m)
    n_lenslets = max(1, int(round(system.telescope_diameter_m / d)))
    n_act = max(2, int(round(system.telescope_diameter_m / system.dm_pitch_m)) + 1)
    height = 0.0 if system.lgs_altitude_m is None else float(system.lgs_altitude_m)
    pixel_mas = lam / (2 * system.telescope_diameter_m) * RAD2ARCSEC * 1e3
    delay = (TIPTOP_LOOP_DELAY_FRAMES if system.noise_loop_delay_frames is None
             else float(system.noise_loop_delay_frames))
    noise = float(system.noise_rad2)
    if noise > 0:
        noise_lines = [
            f"; the noise: {noise:g} rad² per subaperture at the WFS wavelength "
            f"({lam_wfs * 1e9:g} nm), given as photons: with Algorithm 'cog', SigmaRON 0 and a",
            "; pixel wider than the spot, P3's noise is pi²/(2 ln2 NumberPhotons) rad² at the WFS",
            "; wavelength, scaled by P3 to the science wavelength (edit Wavelength freely)",
            f"NumberPhotons = {_arr(np.full(n, p3_photons_for_noise(noise)))}",
            "SigmaRON = 0.0",
            "ExcessNoiseFactor = 1.0",
            f"PixelScale = {p3_wfs_pixel_arcsec(lam_wfs, d) * 1e3!r}",
            "FieldOfView = 2",
            "Algorithm = 'cog'",
        ]
    else:
        noise_lines = ["; no WFS noise: a NoiseVariance of 0 holds at every wavelength",
                       f"NoiseVariance = {_arr(np.zeros(n))}",
                       "PixelScale = 1000", "FieldOfView = 200", "Algorithm = 'cog'"]
    lines = [
        *(header or []),
        f"; system: {n} {'NGS' if system.lgs_altitude_m is None else 'LGS'}, asterism diameter"
        f" {theta:g} arcmin (radius {radius_arcsec:g} arcsec), one DM at 0 m, on-axis science",
        "[telescope]",
        f"TelescopeDiameter = {float(system.telescope_diameter_m)!r}",
        f"ZenithAngle = {float(system.zenith_deg)!r}",
        "ObscurationRatio = 0.0",
        "Resolution = 256",
        "",
        "[atmosphere]",
        "Wavelength = 500e-9",
        f"Seeing = {seeing!r}",
        f"L0 = {float(system.outer_scale_m)!r}",
        f"Cn2Weights = {_arr(weights)}",
        f"Cn2Heights = {_arr(h)}",
        *notes,
        f"WindSpeed = {_arr(wind)}",
        f"WindDirection = {_arr(wdir)}",
        "",
        "[sources_science]",
        "; the science wavelength; PixelScale in [sensor_science] samples its PSF at Nyquist",
        f"Wavelength = [{lam!r}]",
        "Zenith = [0.0]",
        "Azimuth = [0.0]",
        "",
        "[sources_HO]",
        f"Wavelength = {lam_wfs!r}",
        f"Zenith = {_arr(np.full(n, radius_arcsec))}",
        f"Azimuth = {_arr(np.arange(n) * 360.0 / n)}",
        f"Height = {height!r}",
        "",
        "[sensor_science]",
        f"PixelScale = {float(pixel_mas)!r}",
        "FieldOfView = 256",
        "",
        "[sensor_HO]",
        "WfsType = 'Shack-Hartmann'",
        "Modulation = None",
        "Binning = 1",
        f"NumberLenslets = [{', '.join([str(n_lenslets)] * n)}]",
        f"SizeLenslets = {_arr(np.full(n, d))}",
        *noise_lines,
        "",
        "[DM]",
        f"NumberActuators = [{n_act}]",
        f"DmPitchs = [{float(system.dm_pitch_m)!r}]",
        "InfModel = 'gaussian'",
        "InfCoupling = [0.2]",
        "DmHeights = [0.0]",
        "OptimizationZenith = [0.0]",
        "OptimizationAzimuth = [0.0]",
        "OptimizationWeight = [1.0]",
        "OptimizationConditioning = 1.0e2",
        f"NumberReconstructedLayers = {int(np.count_nonzero(j > 0))}",
        "AoArea = 'square'",
        "",
        "[RTC]",
        "LoopGain_HO = 0.5",
        "SensorFrameRate_HO = 500.0",
        "; P3 multiplies the propagated noise variance by min(0.8, 0.4 + 0.1333 delay)²",
        f"LoopDelaySteps_HO = {delay:g}",
        "",
    ]
    return "\n".join(lines)
