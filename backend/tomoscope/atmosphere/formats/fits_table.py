"""FITS binary tables of profiles: one row per profile with vector columns (written and read),
or one row per layer (the single-profile tables of the simulator exports and downloads)."""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd
from astropy.io import fits

from tomoscope.atmosphere.formats.common import ProfileFormatError, _Raw
from tomoscope.atmosphere.formats.fits_safety import open_fits
from tomoscope.atmosphere.formats.text import _night_of, _nights_of, _parse_time, _parse_times
from tomoscope.atmosphere.profileset import ProfileSet


def _find(names: list[str], *candidates: str) -> str | None:
    low = {n.lower(): n for n in names}
    for c in candidates:
        if c in low:
            return low[c]
    return None


def _str_column(data: Any, name: str | None, n: int) -> list[str]:
    if name is None:
        return [""] * n
    return [v.decode() if isinstance(v, bytes) else str(v).strip() for v in data[name]]


def _read_fits_table(path: Path) -> _Raw:
    notes: list[str] = []
    with open_fits(path, notes) as (hdul, _):
        index = next((k for k, h in enumerate(hdul) if isinstance(h, fits.BinTableHDU)), None)
        if index is None:
            raise ProfileFormatError("no binary table HDU", path)
        table = hdul[index]
        names = list(table.columns.names)
        cname = _find(names, "cn2dh", "j", "cn2_dh")
        if cname is None:
            raise ProfileFormatError("no CN2DH column (vector of J per bin, m^(1/3))", path,
                                     None, "CN2DH", hdu=index)
        hname = _find(names, "heights_m", "height_m", "heights", "height", "altitude")
        if _is_scalar(table, cname) and hname is not None and _is_scalar(table, hname):
            raw = _read_layer_table(path, table, index, cname, hname, names)
        else:
            raw = _read_profile_table(path, table, index, cname, hname, names)
    raw.read.insert(0, f"HDU {index}: binary table {table.name or ''} of {len(table.data)} "
                       "rows".replace("  ", " "))
    raw.ignored.extend(n for n in notes if n.startswith("content after"))
    raw.read.extend(n for n in notes if not n.startswith("content after"))
    return raw


def _is_scalar(table: Any, name: str) -> bool:
    col = table.columns[name]
    fmt = col.format
    return getattr(fmt, "repeat", 1) == 1 and not col.dim


def _read_layer_table(path: Path, table: Any, index: int, cname: str, hname: str,
                      names: list[str]) -> _Raw:
    """One profile, one row per layer (``HEIGHT``, ``CN2DH``, optional ``WINDSPD``)."""
    hdr = table.header
    heights = np.array(table.data[hname], dtype=float)
    j = np.array(table.data[cname], dtype=float)[None, :]
    order = np.argsort(heights, kind="stable")
    heights, j = heights[order], j[:, order]
    wname = _find(names, "windspd", "wind_speed_m_s", "wind_speed")
    wind = None if wname is None else np.array(table.data[wname], dtype=float)[None, order]
    pid = str(hdr.get("PROF_ID", hdr.get("PROFNAME", "")) or path.stem).strip()
    time = _parse_time(str(hdr.get("DATE-OBS", "") or ""), path, 1, "DATE-OBS")
    night = str(hdr.get("NIGHT", "") or "").strip() or _night_of(time)
    meta = pd.DataFrame({"id": [pid], "time": [time], "night": [night], "source": [path.name]})
    raw = _Raw(heights, j, meta, np.array([1]), [f"{cname} (row {k + 1})" for k in order],
               wind, hdu=index)
    raw.read.append(f"one profile, one row per layer: altitudes from {hname}, J from {cname}"
                    + (f", wind speeds from {wname}" if wname else ""))
    skipped = [n for n in names if n not in (cname, hname, wname)]
    if skipped:
        raw.ignored.append(f"columns {', '.join(skipped)}: derived or not used")
    return raw


def _read_profile_table(path: Path, table: Any, index: int, cname: str, hname: str | None,
                        names: list[str]) -> _Raw:
    j = np.array(table.data[cname], dtype=float, ndmin=2)
    if j.shape[0] != len(table.data):
        j = j.reshape(len(table.data), -1)
    n, nbin = j.shape
    hdr = table.header
    if hname is not None:
        hs = np.array(table.data[hname], dtype=float).reshape(n, -1)
        if hs.shape[1] != nbin:
            raise ProfileFormatError(f"{hs.shape[1]} altitudes for {nbin} CN2DH values",
                                     path, 1, hname, hdu=index)
        diff = np.flatnonzero(~np.all(np.isclose(hs, hs[0], rtol=0, atol=1e-6), axis=1))
        if diff.size:
            raise ProfileFormatError("altitudes differ from those of row 1", path,
                                     int(diff[0]) + 1, hname, hdu=index)
        heights = hs[0]
    elif all(f"HEIGHT{b + 1}" in hdr for b in range(nbin)):
        heights = np.array([float(hdr[f"HEIGHT{b + 1}"]) for b in range(nbin)])
    elif "HSTART" in hdr and "HSTEP" in hdr:
        heights = float(hdr["HSTART"]) + float(hdr["HSTEP"]) * np.arange(nbin)
    else:
        raise ProfileFormatError(
            "no altitudes: need a HEIGHTS_M column, HEIGHT1..HEIGHTn or HSTART/HSTEP keywords",
            path, None, "HEIGHTS_M", hdu=index)
    idname = _find(names, "id")
    ids = _str_column(table.data, idname, n) if idname else [f"{k + 1:05d}" for k in range(n)]
    tname = _find(names, "time")
    # the times and nights of every row at once; row by row only to name a bad time
    times = _parse_times(_str_column(table.data, tname, n), path, np.arange(1, n + 1),
                         tname or "TIME")
    nname = _find(names, "night")
    given = _str_column(table.data, nname, n)
    derived = _nights_of([t for v, t in zip(given, times, strict=True) if not v])
    fill = iter(derived)
    nights = [v or next(fill) for v in given]
    sname = _find(names, "source")
    sources = [v or path.name for v in _str_column(table.data, sname, n)]
    wname = _find(names, "wind_speed_m_s", "wind_speed")
    wind = None if wname is None else np.array(table.data[wname], dtype=float).reshape(n, -1)
    meta = pd.DataFrame({"id": ids, "time": times, "night": nights, "source": sources})
    columns = [f"{cname}[{b + 1}]" for b in range(nbin)]
    return _Raw(heights, j, meta, np.arange(1, n + 1), columns, wind, hdu=index)


def _meta_columns(ps: ProfileSet) -> list[fits.Column]:
    cols = []
    for name in ("id", "time", "night", "source"):
        values = ps.meta[name].astype(str).to_numpy()
        width = max(1, max((len(v.encode()) for v in values), default=1))
        cols.append(fits.Column(name=name.upper(), format=f"{width}A",
                                array=np.char.encode(values.astype(str), "utf-8")))
    return cols


def _write_fits_table(ps: ProfileSet, fh: IO[bytes]) -> None:
    nbin = ps.heights_m.size
    cols = _meta_columns(ps) + [
        fits.Column(name="HEIGHTS_M", format=f"{nbin}D", unit="m",
                    array=np.broadcast_to(ps.heights_m, ps.cn2dh.shape)),
        fits.Column(name="CN2DH", format=f"{nbin}D", unit="m**(1/3)", array=ps.cn2dh),
    ]
    if ps.wind_speed_m_s is not None:
        cols.append(fits.Column(name="WIND_SPEED_M_S", format=f"{nbin}D", unit="m/s",
                                array=ps.wind_speed_m_s))
    hdu = fits.BinTableHDU.from_columns(cols, name="PROFILES")
    fits.HDUList([fits.PrimaryHDU(), hdu]).writeto(fh)

