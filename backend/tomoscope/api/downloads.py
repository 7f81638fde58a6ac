"""One profile as a file: JSON, CSV (the wide format of ``tomoscope export profiles``), FITS (with
the AO system in its header) and a complete TipTop parameter file."""

from __future__ import annotations

import csv
import io
import json
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.export_sim import P3_SEEING_COEF
from tomoscope.fourier import SystemConfig

MEDIA_TYPES = {
    "json": "application/json",
    "csv": "text/csv; charset=utf-8",
    "fits": "application/fits",
    "ini": "text/plain; charset=utf-8",
}


def profile_csv(
    meta: dict[str, str], heights_m: NDArray[np.float64], cn2dh: NDArray[np.float64]
) -> bytes:
    """``id,time,night``, then one column per altitude (its name: the altitude in m), J in m^(1/3).

    The wide CSV that the profile readers take back (``tomoscope export profiles`` columns plus
    the optional time and night).
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["id", "time", "night", *(f"{h:g}" for h in heights_m)])
    w.writerow([meta["id"], meta["time"], meta["night"], *(repr(float(j)) for j in cn2dh)])
    return buf.getvalue().encode()


def system_cards(system: SystemConfig) -> list[tuple[str, object, str]]:
    """FITS header cards (keyword, value, comment) describing the AO system of the errors."""
    lgs = system.lgs_altitude_m
    return [
        ("TELDIAM", float(system.telescope_diameter_m), "[m] telescope diameter"),
        ("SUBAP", float(system.subaperture_m), "[m] projected Shack-Hartmann subaperture"),
        ("DMPITCH", float(system.dm_pitch_m), "[m] projected DM pitch, one DM at 0 m"),
        ("NGUIDE", int(system.n_lgs), "number of guide stars on a circle"),
        ("GSTYPE", "NGS" if lgs is None else "LGS", "guide stars: laser or natural"),
        ("LGSALT", float(lgs) if lgs is not None else 0.0, "[m] LGS altitude (0: NGS)"),
        ("L0", float(system.outer_scale_m), "[m] outer scale"),
        ("WFSNOISE", float(system.noise_rad2), "[rad2] WFS noise per subaperture"),
        ("NOISEWL", float(system.noise_wavelength_m), "[m] wavelength of WFSNOISE"),
        ("WAVELEN", float(system.wavelength_m), "[m] wavelength of the errors"),
        ("ZENITH", float(system.zenith_deg), "[deg] zenith angle"),
        ("RECON", "MMSE", "tomographic reconstructor (prior: this profile)"),
    ]


ERROR_CARDS = (("TOTAL", "total_nm", "total error"),
               ("TOMOG", "tomography_nm", "tomographic part"),
               ("NOISE", "noise_nm", "noise part"))
"""FITS card prefix, error name (as in the JSON answers), comment."""


def profile_fits(
    meta: dict[str, str],
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    errors: list[dict[str, Any]],
    system: SystemConfig | None = None,
) -> bytes:
    """A FITS binary table (HEIGHT in m, CN2DH in m^(1/3)); parameters, the AO system and the
    errors in the header."""
    from astropy.io import fits

    cols = [
        fits.Column(name="HEIGHT", format="D", unit="m", array=np.asarray(heights_m, float)),
        fits.Column(name="CN2DH", format="D", unit="m^(1/3)", array=np.asarray(cn2dh, float)),
    ]
    hdu = fits.BinTableHDU.from_columns(cols, name="PROFILE")
    h = hdu.header
    h["PROF_ID"] = (str(meta["id"])[:68], "profile id")
    h["DATE-OBS"] = (str(meta["time"])[:68], "UTC time of the measurement")
    h["NIGHT"] = (str(meta["night"])[:68], "night label")
    h["R0"] = (float(prof.r0_from_cn2dh(cn2dh)), "[m] Fried parameter at 500 nm, zenith")
    h["THETA0"] = (float(prof.theta0_arcsec(cn2dh, heights_m)), "[arcsec] isoplanatic angle")
    if system is not None:
        for key, value, comment in system_cards(system):
            h[key] = (value, comment)
    # AST<k>, TOTAL<k>, TOMOG<k>, NOISE<k> for k = 1, 2, ... (the FITS habit of TTYPE1):
    # asterism diameter, total error, its tomographic part and its noise part
    k = 0
    for e in errors:
        if e.get("total_nm") is None:
            continue
        k += 1
        if k > 99:
            break
        h[f"AST{k}"] = (float(e["asterism_arcmin"]), "[arcmin] asterism diameter")
        for key, name, what in ERROR_CARDS:
            if e.get(name) is not None:
                h[f"{key}{k}"] = (float(e[name]), f"[nm] {what} at AST{k}")
    out = io.BytesIO()
    fits.HDUList([fits.PrimaryHDU(), hdu]).writeto(out)
    return out.getvalue()


def _arr(a: Any) -> str:
    return "[" + ", ".join(repr(float(x)) for x in np.asarray(a, float).ravel()) + "]"


def profile_ini(
    meta: dict[str, str],
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    system: SystemConfig,
    wind_speed_m_s: NDArray[np.float64] | None = None,
    asterisms_arcmin: list[float] | None = None,
) -> bytes:
    """A complete TipTop parameter file (telescope, atmosphere, science and guide-star sources,
    sensors, DM, RTC) for this profile and the system of the errors, HO part only.

    TipTop/P3 takes a seeing at 500 nm (``Seeing`` = 0.976 λ / r0, its convention) and relative
    layer weights summing to one, guide stars
    in polar coordinates (zenith in arcsec, azimuth in degrees), the noise variance in rad² at
    the *science* wavelength (converted here from the WFS wavelength), and reconstructs
    ``NumberReconstructedLayers`` layers (set to the profile's layers, as tomoscope's MMSE uses
    the true profile). The asterism written is the system's diameter if the database was built
    at it, else the first one built; the others are named in a comment.
    """
    h = np.asarray(heights_m, float)
    j = np.asarray(cn2dh, float)
    total = float(np.sum(j))
    weights = j / total
    # TipTop/P3 turn the seeing into r0 = 0.976 λ / seeing (tomoscope's seeing uses 0.98): the
    # seeing written with TipTop's constant gives it this profile's r0 exactly.
    seeing = float(P3_SEEING_COEF * prof.WAVELENGTH_REF_M / prof.r0_from_cn2dh(j)
                   / prof.ARCSEC)
    if wind_speed_m_s is None or not np.isfinite(wind_speed_m_s).all():
        # P3 needs winds for its temporal terms only; a uniform 10 m/s keeps the file valid.
        wind = np.full(h.shape, 10.0)
    else:
        wind = np.asarray(wind_speed_m_s, float)
    built = [float(a) for a in (asterisms_arcmin or [system.asterism_diameter_arcmin])]
    theta = next((a for a in built if abs(a - system.asterism_diameter_arcmin) < 1e-9), built[0])
    n = int(system.n_lgs)
    radius_arcsec = theta / 2 * 60.0
    lam = float(system.wavelength_m)
    lam_wfs = float(system.noise_wavelength_m)
    noise_sci = float(system.noise_rad2) * (lam_wfs / lam) ** 2
    n_lenslets = max(1, int(round(system.telescope_diameter_m / system.subaperture_m)))
    n_act = max(2, int(round(system.telescope_diameter_m / system.dm_pitch_m)) + 1)
    height = 0.0 if system.lgs_altitude_m is None else float(system.lgs_altitude_m)
    pixel_mas = lam / (2 * system.telescope_diameter_m) * 180 / np.pi * 3600e3
    others = ", ".join(f"{a:g}" for a in built if a != theta)
    lines = [
        f"; TipTop parameter file written by tomoscope for profile {meta['id']}"
        f" ({meta['time']}), night {meta['night']}",
        f"; system: {n} {'NGS' if system.lgs_altitude_m is None else 'LGS'}, asterism diameter"
        f" {theta:g} arcmin (radius {radius_arcsec:g} arcsec), one DM at 0 m, on-axis science",
        *([f"; the database also holds Θ = {others} arcmin: Zenith in [sources_HO] is Θ/2"
           " in arcsec"] if others else []),
        "; tomoscope reports only the tomographic error (with its propagated noise); TipTop adds"
        " fitting, aliasing and temporal errors",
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
        f"WindSpeed = {_arr(wind)}",
        f"WindDirection = {_arr(np.zeros(h.shape))}",
        "",
        "[sources_science]",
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
        "PixelScale = 1000",
        "FieldOfView = 200",
        "Binning = 1",
        f"NumberPhotons = {_arr(np.full(n, 500.0))}",
        "SigmaRON = 0.0",
        f"NumberLenslets = [{', '.join([str(n_lenslets)] * n)}]",
        f"SizeLenslets = {_arr(np.full(n, float(system.subaperture_m)))}",
        f"; {float(system.noise_rad2):g} rad² at {lam_wfs * 1e9:g} nm, scaled to {lam * 1e9:g} nm",
        f"NoiseVariance = {_arr(np.full(n, noise_sci))}",
        "Algorithm = 'wcog'",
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
        "LoopDelaySteps_HO = 2",
        "",
    ]
    return "\n".join(lines).encode()


def profile_json(detail: dict[str, Any]) -> bytes:
    return json.dumps(detail, indent=1).encode()
