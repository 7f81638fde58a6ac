"""Writers of (compressed) profiles in formats Monte-Carlo AO simulators read.

One profile per file, as simulators take it: layer altitudes above the telescope at zenith (m),
strengths J (m^(1/3)) and fractions of Σ J, r0 at the atmosphere wavelength, optional winds.

- JSON: the fields of :func:`simulator_profile`;
- CSV: one row per layer (``height_m, cn2dh_m13, fraction, wind_speed_m_s, wind_direction_deg``);
- FITS: one binary table of the same columns, integrated parameters in the header
  (``R0``, ``THETA0``, ``WAVELEN``, ``L0``, ``NLAYERS``);
- TipTop/P3 ini: an ``[atmosphere]`` section with ``Wavelength``, ``Seeing``, ``L0``,
  ``Cn2Weights``, ``Cn2Heights``, ``WindSpeed``, ``WindDirection`` (keys of P3's
  ``aoSystem/parFiles/*.ini``). P3 converts seeing to r0 with 0.976 λ / seeing, so the Seeing
  written is 0.976 λ / r0: P3 then recovers this r0 exactly.

Files are written atomically (temporary file in the same directory, fsync, rename).
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.atmosphere import profile as prof
from tomoscope.atomic import atomic_write

FORMATS = ("json", "csv", "fits", "p3")
_SUFFIX = {".json": "json", ".csv": "csv", ".fits": "fits", ".fit": "fits", ".ini": "p3"}
P3_SEEING_COEF = 0.976
"""P3's r0 = 0.976 λ / seeing (``aoSystem.py``); tomoscope's own seeing uses 0.98."""


def _layers(
    heights_m: ArrayLike, cn2dh: ArrayLike, wind_speed_m_s: ArrayLike | None,
    wind_direction_deg: ArrayLike | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None,
           NDArray[np.float64] | None]:
    h = np.asarray(heights_m, dtype=float).ravel()
    j = np.asarray(cn2dh, dtype=float).ravel()
    if j.size != h.size:
        raise ValueError(f"cn2dh: has {j.size} layers, heights_m has {h.size}")
    prof.validate_layers(h, j)
    winds: list[NDArray[np.float64] | None] = []
    for name, w in (("wind_speed_m_s", wind_speed_m_s), ("wind_direction_deg", wind_direction_deg)):
        if w is None:
            winds.append(None)
            continue
        a = np.asarray(w, dtype=float).ravel()
        if a.size != h.size:
            raise ValueError(f"{name}: has {a.size} values for {h.size} layers")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: contains NaN or infinite values")
        winds.append(a)
    return h, j, winds[0], winds[1]


def simulator_profile(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    wind_speed_m_s: ArrayLike | None = None,
    wind_direction_deg: ArrayLike | None = None,
    wavelength_m: float = prof.WAVELENGTH_REF_M,
    outer_scale_m: float = 25.0,
    name: str = "",
) -> dict[str, Any]:
    """JSON-native description of one profile for a simulator (zenith, SI units)."""
    h, j, ws, wd = _layers(heights_m, cn2dh, wind_speed_m_s, wind_direction_deg)
    if not (wavelength_m > 0 and outer_scale_m > 0):
        raise ValueError("wavelength_m, outer_scale_m: must be > 0")
    r0 = float(prof.r0_from_cn2dh(j, wavelength_m))
    return {
        "name": name,
        "wavelength_m": float(wavelength_m),
        "r0_m": r0,
        "seeing_arcsec": float(prof.seeing_arcsec(r0, wavelength_m)),
        "theta0_arcsec": float(prof.theta0_arcsec(j, h, wavelength_m)),
        "outer_scale_m": float(outer_scale_m),
        "heights_m": h.tolist(),
        "cn2dh": j.tolist(),
        "fractions": (j / j.sum()).tolist(),
        "wind_speed_m_s": None if ws is None else ws.tolist(),
        "wind_direction_deg": None if wd is None else wd.tolist(),
    }


def format_json(**profile: Any) -> str:
    """The profile (arguments of :func:`simulator_profile`) as JSON text."""
    return json.dumps(simulator_profile(**profile), indent=2) + "\n"


def format_csv(**profile: Any) -> str:
    """One row per layer; wind columns empty when unknown."""
    d = simulator_profile(**profile)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["height_m", "cn2dh_m13", "fraction", "wind_speed_m_s", "wind_direction_deg"])
    n = len(d["heights_m"])
    ws = d["wind_speed_m_s"] or [""] * n
    wd = d["wind_direction_deg"] or [""] * n
    for row in zip(d["heights_m"], d["cn2dh"], d["fractions"], ws, wd, strict=True):
        w.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return buf.getvalue()


def _list(values: list[float]) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def format_p3_ini(**profile: Any) -> str:
    """The TipTop/P3 ``[atmosphere]`` section (winds default to 10 m/s and 0°, P3's defaults)."""
    d = simulator_profile(**profile)
    n = len(d["heights_m"])
    seeing = P3_SEEING_COEF * d["wavelength_m"] / d["r0_m"] / prof.ARCSEC
    ws = d["wind_speed_m_s"] or [10.0] * n
    wd = d["wind_direction_deg"] or [0.0] * n
    fractions = np.asarray(d["fractions"])
    lines = [
        "[atmosphere]",
        f"; {d['name'] or 'profile'}: {n} layers, r0 = {d['r0_m']:.6g} m, "
        f"theta0 = {d['theta0_arcsec']:.4g} arcsec at {d['wavelength_m']:.4g} m (zenith)",
        "; Seeing is 0.976 lambda / r0 (P3's conversion), so P3 recovers this r0 exactly",
        f"Wavelength = {d['wavelength_m']!r}",
        f"Seeing = {seeing!r}",
        f"L0 = {d['outer_scale_m']!r}",
        f"Cn2Weights = {_list(list(fractions))}",
        f"Cn2Heights = {_list(d['heights_m'])}",
        f"WindSpeed = {_list(ws)}",
        f"WindDirection = {_list(wd)}",
    ]
    return "\n".join(lines) + "\n"


def fits_hdul(**profile: Any) -> Any:
    """The profile as an astropy ``HDUList`` (empty primary HDU + one binary table)."""
    from astropy.io import fits

    d = simulator_profile(**profile)
    n = len(d["heights_m"])
    cols = [
        fits.Column("HEIGHT", "D", unit="m", array=np.asarray(d["heights_m"])),
        fits.Column("CN2DH", "D", unit="m**(1/3)", array=np.asarray(d["cn2dh"])),
        fits.Column("FRACTION", "D", array=np.asarray(d["fractions"])),
    ]
    if d["wind_speed_m_s"] is not None:
        cols.append(fits.Column("WINDSPD", "D", unit="m/s", array=np.asarray(d["wind_speed_m_s"])))
    if d["wind_direction_deg"] is not None:
        cols.append(fits.Column("WINDDIR", "D", unit="deg",
                                array=np.asarray(d["wind_direction_deg"])))
    table = fits.BinTableHDU.from_columns(cols, name="PROFILE")
    hdr = table.header
    hdr["R0"] = (d["r0_m"], "Fried parameter [m] at WAVELEN, zenith")
    hdr["THETA0"] = (d["theta0_arcsec"], "isoplanatic angle [arcsec] at WAVELEN")
    hdr["WAVELEN"] = (d["wavelength_m"], "wavelength of R0 and THETA0 [m]")
    hdr["L0"] = (d["outer_scale_m"], "outer scale [m]")
    hdr["NLAYERS"] = (n, "number of layers")
    if d["name"]:
        hdr["PROFNAME"] = d["name"][:68]
    return fits.HDUList([fits.PrimaryHDU(), table])


def render(fmt: str, **profile: Any) -> bytes:
    """The profile's file content in ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "json":
        return format_json(**profile).encode()
    if fmt == "csv":
        return format_csv(**profile).encode()
    if fmt == "p3":
        return format_p3_ini(**profile).encode()
    if fmt == "fits":
        buf = io.BytesIO()
        fits_hdul(**profile).writeto(buf)
        return buf.getvalue()
    raise ValueError(f"fmt: must be one of {', '.join(FORMATS)}, got {fmt!r}")


def write_profile(path: str | os.PathLike[str], fmt: str | None = None, **profile: Any) -> Path:
    """Write one profile atomically; ``fmt`` defaults from the suffix (.json, .csv, .fits, .ini).

    ``profile`` are the arguments of :func:`simulator_profile`.
    """
    p = Path(path)
    if fmt is None:
        fmt = _SUFFIX.get(p.suffix.lower())
        if fmt is None:
            raise ValueError(f"fmt: cannot tell the format of {p.name!r}; give one of "
                             f"{', '.join(FORMATS)}")
    data = render(fmt, **profile)
    with atomic_write(p) as fh:
        fh.write(data)
    return p
