"""The entry points: read any profile file, write a profile set in any written format."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import IO

from tomoscope.atmosphere.formats.common import (
    _FITS_SUFFIXES,
    FORMATS,
    MAX_NAN_FRACTION,
    ImportReport,
    ProfileFormatError,
    ReadLimits,
    _apply_policy,
    _Raw,
    atomic_open,
)
from tomoscope.atmosphere.formats.csv_tables import (
    _read_csv_long,
    _read_csv_wide,
    _write_csv_long,
    _write_csv_wide,
)
from tomoscope.atmosphere.formats.detection import _resolve_format, detect_format
from tomoscope.atmosphere.formats.fits_image import ImageOptions, read_fits_image
from tomoscope.atmosphere.formats.fits_safety import WARNINGS_LOCK
from tomoscope.atmosphere.formats.fits_table import _read_fits_table, _write_fits_table
from tomoscope.atmosphere.formats.json_profiles import _write_json, read_json
from tomoscope.atmosphere.formats.scidar import _read_scidar, _read_scidar_dir, _write_scidar
from tomoscope.atmosphere.formats.tiptop_ini import read_tiptop_ini
from tomoscope.atmosphere.formats.tiptop_ini_write import write_tiptop_ini
from tomoscope.atmosphere.formats.tomoscope_fits import _read_tomoscope, _write_tomoscope
from tomoscope.atmosphere.profileset import ProfileSet

_FITS_FORMATS = ("fits-table", "fits-image", "tomoscope")


def read_profiles(
    path: str | os.PathLike[str],
    format: str | None = None,
    *,
    max_nan_fraction: float = MAX_NAN_FRACTION,
    image: ImageOptions | None = None,
    limits: ReadLimits | None = None,
) -> tuple[ProfileSet, ImportReport]:
    """Read a profile file (or a folder of Stereo-SCIDAR nights or of TipTop ini files).

    Parameters
    ----------
    path : path
        The file; a folder reads every ``*.txt``/``*.dat`` Stereo-SCIDAR night, or every
        ``*.ini`` TipTop/P3 file, in it.
    format : str, optional
        One of :data:`READ_FORMATS` (or ``csv``/``fits``/``ini``); detected from content and
        extension if None.
    max_nan_fraction : float
        NaN policy: a profile with at most this share of NaN Cn²dh bins is kept with them set to
        0; with more it is dropped. A profile whose total is 0 is dropped. Both are counted.
    image : ImageOptions, optional
        Overrides of what the FITS image reader detects (altitude row or column and unit, kind
        of values, r0); only for ``fits-image`` files.
    limits : ReadLimits, optional
        Bounds of the file's size, profiles, altitude bins and values, checked while the text
        formats are read (each header and row, before the arrays are made) and from the
        declared sizes of FITS data; the defaults are :class:`ReadLimits`'.

    Returns
    -------
    (ProfileSet, ImportReport)

    Raises
    ------
    ProfileFormatError
        Malformed content (unparsable or negative values, inconsistent altitudes, duplicate ids,
        no usable profile, FITS headers declaring more data than allowed, more profiles or
        bins than ``limits``), naming file, HDU, row, column and keyword.
    """
    p = Path(path)
    fmt = detect_format(p) if format is None else _resolve_format(format, p)
    if image is not None and image.given and fmt != "fits-image":
        raise ValueError(f"image options (altitude row, column or unit, values, r0) apply to "
                         f"FITS images only; {p} is {fmt}")
    lim = ReadLimits() if limits is None else limits
    if fmt == "scidar" and p.is_dir():
        return _read_scidar_dir(p, max_nan_fraction, lim)
    readers: dict[str, Callable[[Path], _Raw]] = {
        "scidar": lambda q: _read_scidar(q, lim),
        "csv-wide": lambda q: _read_csv_wide(q, lim),
        "csv-long": lambda q: _read_csv_long(q, lim),
        "fits-table": _read_fits_table,
        "fits-image": lambda q: read_fits_image(q, image),
        "tomoscope": _read_tomoscope,
        "tiptop-ini": lambda q: read_tiptop_ini(q, lim),
        "json": lambda q: read_json(q, lim),
    }
    if fmt not in _FITS_FORMATS:
        return _apply_policy(readers[fmt](p), p, fmt, max_nan_fraction)
    # astropy's warnings are caught (catch_warnings swaps process-wide state: under a lock)
    with WARNINGS_LOCK, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            raw = readers[fmt](p)
        except ProfileFormatError:
            raise
        except Exception as exc:
            # astropy's own checks (VerifyError and others) on what the size scan let through:
            # a hostile file gets one line naming it, whatever astropy raises
            raise ProfileFormatError(f"not a readable FITS file ({type(exc).__name__}: "
                                     f"{str(exc)[:200]})", p) from exc
        # FITS data is bounded in bytes before it is read (fits_safety); its counts here
        lim.check_layers(raw.heights_m.size, p, hdu=raw.hdu)
        lim.check_profiles(raw.cn2dh.shape[0], raw.heights_m.size, p, hdu=raw.hdu)
        ps, report = _apply_policy(raw, p, fmt, max_nan_fraction)
    for w in caught:
        text = f"warning while reading: {str(w.message).strip()[:200]}"
        if text not in report.read:
            report.read.append(text)
    return ps, report


def write_format(path: str | os.PathLike[str], format: str | None = None) -> str:
    """The format :func:`write_profiles` writes ``path`` in: ``format`` (one of
    :data:`FORMATS`, or its short name ``csv``, ``fits``, ``ini``), or else the one the
    extension names."""
    if format is None:
        return _default_write_format(Path(path))
    fmt = format.lower()
    fmt = {"csv": "csv-wide", "fits": "tomoscope", "ini": "tiptop-ini"}.get(fmt, fmt)
    if fmt not in FORMATS:
        raise ValueError(f"format: unknown {format!r}; known: {', '.join(FORMATS)}")
    return fmt


def _default_write_format(p: Path) -> str:
    name = p.name.lower()
    if name.endswith(".csv"):
        return "csv-wide"
    if name.endswith(_FITS_SUFFIXES):
        return "tomoscope"
    if name.endswith(".json"):
        return "json"
    if name.endswith(".ini"):
        return "tiptop-ini"
    return "scidar"


def write_profiles(
    profiles: ProfileSet, path: str | os.PathLike[str], format: str | None = None
) -> list[Path]:
    """Write ``profiles`` atomically; returns the files written.

    ``format`` is one of :data:`FORMATS`; if None it follows the extension (``.csv`` -> wide CSV,
    FITS extensions -> tomoscope's own file, ``.json`` -> JSON, ``.ini`` -> TipTop ini,
    otherwise Stereo-SCIDAR text). For ``scidar`` a set with several nights needs ``path`` to be
    a folder (one file ``<night>.txt`` per night), for ``tiptop-ini`` a set of several profiles
    (one file ``<id>.ini`` per profile); a path ending in a separator is such a folder, created
    if missing.
    """
    p = Path(path)
    fmt = write_format(p, format)
    if fmt in ("scidar", "tiptop-ini") and str(path).endswith(("/", os.sep)):
        p.mkdir(parents=True, exist_ok=True)  # Path drops the trailing separator that says so
    if fmt == "scidar":
        return _write_scidar(profiles, p)
    if fmt == "tiptop-ini":
        return write_tiptop_ini(profiles, p)
    writers: dict[str, Callable[[ProfileSet, IO[bytes]], None]] = {
        "csv-wide": _write_csv_wide,
        "csv-long": _write_csv_long,
        "fits-table": _write_fits_table,
        "tomoscope": _write_tomoscope,
        "json": _write_json,
    }
    with atomic_open(p) as fh:
        writers[fmt](profiles, fh)
    return [p]
