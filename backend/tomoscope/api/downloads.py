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
from tomoscope.atmosphere.formats.tiptop_ini_write import tiptop_parameter_file
from tomoscope.fourier import SystemConfig
from tomoscope.fourier.system import p3_noise_gain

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
        ("NOISELD", -1.0 if system.noise_loop_delay_frames is None
         else float(system.noise_loop_delay_frames),
         "[frames] closed-loop noise delay, -1: open"),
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


def profile_ini(
    meta: dict[str, str],
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    system: SystemConfig,
    wind_speed_m_s: NDArray[np.float64] | None = None,
    asterisms_arcmin: list[float] | None = None,
    *,
    science_wavelength_m: float | None = None,
    wind_direction_deg: NDArray[np.float64] | None = None,
    errors: list[dict[str, Any]] | None = None,
) -> bytes:
    """A complete TipTop parameter file for this profile and the system of the errors
    (:func:`tomoscope.atmosphere.formats.tiptop_ini_write.tiptop_parameter_file`), HO part only.

    The asterism written is the system's diameter if the database was built at it, else the
    first one built; the others are named in a comment. ``errors`` (the profile's errors per
    asterism, as in its JSON) adds tomoscope's figures at that asterism as comments, the noise
    also in TipTop's closed-loop convention, which is what TipTop reports for this file.
    """

    built = [float(a) for a in (asterisms_arcmin or [system.asterism_diameter_arcmin])]
    theta = next((a for a in built if abs(a - system.asterism_diameter_arcmin) < 1e-9), built[0])
    others = ", ".join(f"{a:g}" for a in built if a != theta)
    header = [
        f"; TipTop parameter file written by tomoscope for profile {meta['id']}"
        + (f" ({meta['time']})" if meta.get("time") else "")
        + (f", night {meta['night']}" if meta.get("night") else ""),
        *([f"; the database also holds Θ = {others} arcmin: Zenith in [sources_HO] is Θ/2"
           " in arcsec"] if others else []),
        "; tomoscope reports the tomographic error and its propagated noise; TipTop adds"
        " fitting, aliasing and temporal errors",
    ]
    e = next((x for x in errors or [] if x.get("asterism_arcmin") is not None
              and abs(float(x["asterism_arcmin"]) - theta) < 1e-9), None)
    if e is not None and e.get("tomography_nm") is not None and e.get("noise_nm") is not None:
        delay = system.noise_loop_delay_frames
        loop = "open loop" if delay is None else f"closed loop, {delay:g} frames"
        closed = float(e["noise_nm"]) * (p3_noise_gain(2.0 if delay is None else delay)
                                         / system.noise_variance_gain) ** 0.5
        header.append(f"; tomoscope at {theta:g} arcmin: tomography {float(e['tomography_nm']):.4g}"
                      f" nm, noise {float(e['noise_nm']):.4g} nm ({loop}; "
                      f"{closed:.4g} nm in TipTop's closed-loop convention for this file), in nm at"
                      " any wavelength")
    text = tiptop_parameter_file(
        heights_m, cn2dh, system, wind_speed_m_s=wind_speed_m_s,
        wind_direction_deg=wind_direction_deg, asterism_arcmin=theta,
        science_wavelength_m=science_wavelength_m, header=header)
    return text.encode()


def profile_json(detail: dict[str, Any]) -> bytes:
    return json.dumps(detail, indent=1).encode()
