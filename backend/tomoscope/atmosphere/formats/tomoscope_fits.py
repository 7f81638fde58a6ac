"""tomoscope's own profile file: a FITS file with the format name and version in its header."""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd
from astropy.io import fits

from tomoscope.atmosphere.formats.common import (
    TOMOSCOPE_FORMAT_NAME,
    TOMOSCOPE_FORMAT_VERSION,
    ProfileFormatError,
    _Raw,
)
from tomoscope.atmosphere.formats.fits_safety import open_fits
from tomoscope.atmosphere.formats.fits_table import _meta_columns, _str_column
from tomoscope.atmosphere.profileset import ProfileSet


def _write_tomoscope(ps: ProfileSet, fh: IO[bytes]) -> None:
    primary = fits.PrimaryHDU()
    primary.header["TOMOFMT"] = (TOMOSCOPE_FORMAT_NAME, "tomoscope profile file")
    primary.header["FMTVER"] = (TOMOSCOPE_FORMAT_VERSION, "format version")
    primary.header["NPROF"] = (len(ps), "number of profiles")
    primary.header["NLAYER"] = (ps.heights_m.size, "number of altitude bins")
    hdus: list[Any] = [
        primary,
        fits.ImageHDU(ps.heights_m, name="HEIGHTS"),
        fits.ImageHDU(ps.cn2dh, name="CN2DH"),
    ]
    hdus[1].header["BUNIT"] = "m"
    hdus[2].header["BUNIT"] = "m**(1/3)"
    if ps.wind_speed_m_s is not None:
        hdus.append(fits.ImageHDU(ps.wind_speed_m_s, name="WIND"))
        hdus[-1].header["BUNIT"] = "m/s"
    hdus.append(fits.BinTableHDU.from_columns(_meta_columns(ps), name="META"))
    fits.HDUList(hdus).writeto(fh)


def _read_tomoscope(path: Path) -> _Raw:
    with open_fits(path) as (hdul, _):
        version = hdul[0].header.get("FMTVER")
        if hdul[0].header.get("TOMOFMT") != TOMOSCOPE_FORMAT_NAME:
            raise ProfileFormatError("not a tomoscope profile file (no TOMOFMT keyword)", path,
                                     None, "TOMOFMT")
        if version != TOMOSCOPE_FORMAT_VERSION:
            raise ProfileFormatError(
                f"format version {version!r} is not supported (this is version "
                f"{TOMOSCOPE_FORMAT_VERSION})", path, None, "FMTVER")
        try:
            heights = np.array(hdul["HEIGHTS"].data, dtype=float)
            j = np.array(hdul["CN2DH"].data, dtype=float, ndmin=2)
            wind = np.array(hdul["WIND"].data, dtype=float) if "WIND" in hdul else None
            meta_data = hdul["META"].data
        except KeyError as exc:
            raise ProfileFormatError(f"missing HDU {exc}", path) from exc
        n = j.shape[0]
        if heights.ndim != 1 or j.shape[1] != heights.size:
            raise ProfileFormatError(f"CN2DH has shape {j.shape} for {heights.size} altitudes",
                                     path, None, "CN2DH")
        if meta_data is None or len(meta_data) != n:
            raise ProfileFormatError(f"META has {0 if meta_data is None else len(meta_data)} rows "
                                     f"for {n} profiles", path, None, "META")
        meta = pd.DataFrame({name: _str_column(meta_data, name.upper(), n)
                             for name in ("id", "time", "night", "source")})
    return _Raw(heights, j, meta, np.arange(1, n + 1),
                [f"CN2DH[{b + 1}]" for b in range(heights.size)], wind)
