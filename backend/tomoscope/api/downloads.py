"""One profile as a file: JSON, CSV (the wide format of ``tomoscope export profiles``), FITS and a
TipTop/P3 ``[atmosphere]`` ini section."""

from __future__ import annotations

import csv
import io
import json
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.export_sim import P3_SEEING_COEF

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


def profile_fits(
    meta: dict[str, str],
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    errors: list[dict[str, Any]],
) -> bytes:
    """A FITS binary table (HEIGHT in m, CN2DH in m^(1/3)); parameters and errors in the header."""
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
    for k, e in enumerate(errors[:99]):
        if e.get("total_nm") is None:
            continue
        h[f"AST{k}"] = (float(e["asterism_arcmin"]), "[arcmin] asterism diameter")
        h[f"TOMO{k}"] = (float(e["total_nm"]), "[nm] tomographic error (total)")
    out = io.BytesIO()
    fits.HDUList([fits.PrimaryHDU(), hdu]).writeto(out)
    return out.getvalue()


def profile_ini(
    meta: dict[str, str],
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    outer_scale_m: float,
    wind_speed_m_s: NDArray[np.float64] | None = None,
) -> bytes:
    """The ``[atmosphere]`` section of a TipTop/P3 parameter file for this profile.

    P3 takes a seeing at 500 nm and relative layer weights summing to one (its ``template.ini``
    keys: Wavelength, Seeing, L0, Cn2Weights, Cn2Heights, WindSpeed, WindDirection).
    """
    total = float(np.sum(cn2dh))
    weights = np.asarray(cn2dh, float) / total
    # P3's r0 = 0.976 lambda / seeing: written so, P3 (and the ini reader) recover this r0
    seeing = float(P3_SEEING_COEF * prof.WAVELENGTH_REF_M / prof.r0_from_cn2dh(cn2dh)
                   / prof.ARCSEC)
    if wind_speed_m_s is None or not np.isfinite(wind_speed_m_s).all():
        # P3 needs winds for its temporal terms only; a uniform 10 m/s keeps the file valid.
        wind = np.full(heights_m.shape, 10.0)
    else:
        wind = np.asarray(wind_speed_m_s, float)

    def arr(a: NDArray[np.float64]) -> str:
        return "[" + ", ".join(repr(float(x)) for x in a) + "]"

    lines = [
        f"; tomoscope profile {meta['id']} ({meta['time']}), night {meta['night']}",
        "[atmosphere]",
        "Wavelength = 500e-9",
        f"Seeing = {seeing!r}",
        f"L0 = {float(outer_scale_m)!r}",
        f"Cn2Weights = {arr(weights)}",
        f"Cn2Heights = {arr(np.asarray(heights_m, float))}",
        f"WindSpeed = {arr(wind)}",
        f"WindDirection = {arr(np.zeros(heights_m.shape))}",
        "",
    ]
    return "\n".join(lines).encode()


def profile_json(detail: dict[str, Any]) -> bytes:
    return json.dumps(detail, indent=1).encode()
