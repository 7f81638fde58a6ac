"""Which format a profile file is in, from its first bytes and its name."""

from __future__ import annotations

import os
from pathlib import Path

from astropy.io import fits

from tomoscope.atmosphere.formats.common import (
    _FITS_SUFFIXES,
    READ_FORMATS,
    TOMOSCOPE_FORMAT_NAME,
    ProfileFormatError,
)
from tomoscope.atmosphere.formats.fits_safety import open_fits
from tomoscope.atmosphere.formats.fits_table import _find
from tomoscope.atmosphere.formats.text import _looks_like_time

_COMPRESSED = (b"\x1f\x8b", b"BZh")


def detect_format(path: str | os.PathLike[str]) -> str:
    """Format of a file from its content and extension (one of :data:`READ_FORMATS`)."""
    p = Path(path)
    if p.is_dir():
        names = [f.suffix.lower() for f in p.iterdir() if f.is_file()]
        has_ini = ".ini" in names
        has_text = any(n in (".txt", ".dat") for n in names)
        if has_ini and has_text:
            raise ProfileFormatError("folder holds both *.ini and *.txt/*.dat files: give the "
                                     "format (tiptop-ini or scidar)", p)
        return "tiptop-ini" if has_ini else "scidar"
    if not p.exists():
        raise ProfileFormatError("no such file", p)
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise ProfileFormatError(f"cannot be read ({exc.strerror})", p) from exc
    name = p.name.lower()
    if (head.startswith(b"SIMPLE  =") or head.startswith(_COMPRESSED)
            or name.endswith(_FITS_SUFFIXES)):
        return _fits_kind(p)
    text = head.decode("utf-8", errors="replace").lstrip("\ufeff")
    lines = [ln.strip() for ln in text.splitlines()]
    first_line = next((ln for ln in lines if ln and not ln.startswith(("#", ";"))), "")
    if name.endswith(".json") or first_line.startswith("{"):
        return "json"
    if name.endswith(".ini") or first_line.startswith("["):
        return "tiptop-ini"
    fields = [f.strip().strip('"').lower() for f in first_line.split(",")]
    if "height_m" in fields and ("cn2dh" in fields or "cn2dh_m13" in fields):
        return "csv-long"
    if "id" in fields:
        return "csv-wide"
    if name.endswith(".csv") and fields and not _looks_like_time(fields[0]):
        return "csv-wide"
    return "scidar"


def _resolve_format(format: str, p: Path) -> str:
    f = format.lower()
    if f == "csv":
        kind = detect_format(p)
        return kind if kind.startswith("csv") else "csv-wide"
    if f == "fits":
        return _fits_kind(p)
    if f == "ini":
        return "tiptop-ini"
    if f not in READ_FORMATS:
        raise ValueError(f"format: unknown {format!r}; known: {', '.join(READ_FORMATS)}")
    return f


def _fits_kind(path: Path) -> str:
    """``tomoscope``, ``fits-table`` (a binary table with a CN2DH column) or ``fits-image``."""
    with open_fits(path) as (hdul, infos):
        if hdul[0].header.get("TOMOFMT") == TOMOSCOPE_FORMAT_NAME:
            return "tomoscope"
        tables = [h for h in hdul if isinstance(h, fits.BinTableHDU)]
        if any(_find(list(t.columns.names), "cn2dh", "j", "cn2_dh") for t in tables):
            return "fits-table"
        images = [i for i in infos if i.xtension in ("PRIMARY", "IMAGE")
                  and sum(1 for n in i.shape if n > 1) >= 1]
        if images or not tables:
            return "fits-image"
        return "fits-table"
