"""What every profile-file reader shares: the error naming where a file is wrong, the import
report, the profiles as read before the NaN/zero policy, and that policy."""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.atomic import atomic_write

FORMATS = ("scidar", "csv-wide", "csv-long", "fits-table", "tomoscope", "tiptop-ini", "json")
"""Format names that :func:`read_profiles` reads and :func:`write_profiles` writes."""

READ_FORMATS = (*FORMATS, "fits-image")
"""Format names :func:`read_profiles` accepts (``csv``, ``fits``, ``ini`` are accepted too and
resolved from the content); ``fits-image`` (ESO-style profile images) is read only."""

FORMAT_ALIASES = ("csv", "fits", "ini")

TOMOSCOPE_FORMAT_NAME = "tomoscope-profiles"
TOMOSCOPE_FORMAT_VERSION = 1
"""Version of tomoscope's own profile file (FITS keyword ``FMTVER``)."""

MAX_NAN_FRACTION = 0.1
"""Default share of NaN bins up to which a profile is kept with those bins set to 0."""

SCIDAR_LEADING = ("time", "r0", "seeing", "tau0", "theta0", "scintillation index")
SCIDAR_PER_BIN = ("altitude", "Cn2dh", "wind speed", "wind direction")

MAX_PROFILE_FILE_BYTES = 256 * 2**20
"""Largest profile text file (CSV, Stereo-SCIDAR, JSON) read: 256 MiB, as for FITS content."""


@dataclass(frozen=True)
class ReadLimits:
    """How much one read may hold, checked while reading (each row, each header) before the
    arrays are allocated: a file over a bound is refused with an error naming the file, the row
    and the column where the bound was passed.

    The defaults are the library's and the command line's (far above any real profile
    database; they stop a hostile or mistaken file before it fills the memory); the web
    service passes its own, smaller ones.
    """

    max_bytes: int = MAX_PROFILE_FILE_BYTES
    max_profiles: int = 1_000_000
    max_layers: int = 10_000
    max_values: int = 50_000_000
    """Profiles × layers (400 MB of J values)."""

    def check_layers(self, n: int, path: Path, row: int | None = None,
                     column: str | None = None, *, keyword: str | None = None,
                     hdu: int | None = None) -> None:
        if n > self.max_layers:
            raise ProfileFormatError(f"{n} altitude bins, more than the limit of "
                                     f"{self.max_layers}", path, row, column, keyword=keyword,
                                     hdu=hdu)

    def check_profiles(self, n: int, n_layers: int, path: Path, row: int | None = None,
                       *, keyword: str | None = None, hdu: int | None = None) -> None:
        if n > self.max_profiles:
            raise ProfileFormatError(f"more than the limit of {self.max_profiles} profiles",
                                     path, row, keyword=keyword, hdu=hdu)
        if n * max(n_layers, 1) > self.max_values:
            raise ProfileFormatError(
                f"{n} profiles × {n_layers} altitude bins, more than the limit of "
                f"{self.max_values} values", path, row, keyword=keyword, hdu=hdu)


DEFAULT_READ_LIMITS = ReadLimits()

_FITS_SUFFIXES = (".fits", ".fit", ".fts", ".fits.gz", ".fit.gz", ".fts.gz", ".fits.bz2")
_META = ("time", "night", "source")


class ProfileFormatError(ValueError):
    """A profile file that cannot be read: the message names the file, HDU, row, column, keyword.

    Attributes
    ----------
    file : str
        Path of the file.
    row : int or None
        1-based line number in text files (the header is line 1 in CSV), 1-based table row in
        FITS tables, 0-based image row in FITS images (row 0 is the first row, as in numpy);
        None when the problem is not in one row.
    column : str or None
        Column name (CSV, FITS) or field description (Stereo-SCIDAR); None when not in one column.
    hdu : int or None
        0-based HDU number in FITS files (0 is the primary HDU).
    keyword : str or None
        FITS header keyword, or ini/JSON key, that is wrong.
    """

    def __init__(self, message: str, file: str | os.PathLike[str], row: int | None = None,
                 column: str | None = None, *, hdu: int | None = None,
                 keyword: str | None = None) -> None:
        self.file = str(file)
        self.row = row
        self.column = column
        self.hdu = hdu
        self.keyword = keyword
        self.reason = message
        where = [self.file]
        if hdu is not None:
            where.append(f"HDU {hdu}")
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column}")
        if keyword is not None:
            where.append(f"keyword {keyword}")
        super().__init__(f"{', '.join(where)}: {message}")

    def __reduce__(self) -> tuple[Any, ...]:
        # rebuilt from its parts when it crosses to another process (a folder read by a pool)
        return (_rebuild_format_error,
                (self.reason, self.file, self.row, self.column, self.hdu, self.keyword))


def _rebuild_format_error(reason: str, file: str, row: int | None, column: str | None,
                          hdu: int | None, keyword: str | None) -> ProfileFormatError:
    return ProfileFormatError(reason, file, row, column, hdu=hdu, keyword=keyword)


@dataclass
class ImportReport:
    """What an import did with the data: nothing is dropped, changed or guessed without saying so.

    Attributes
    ----------
    file : path read.
    format : format name (one of :data:`READ_FORMATS`).
    n_read : profiles found in the file.
    n_kept : profiles in the returned ProfileSet.
    dropped : reason -> number of profiles dropped for it.
    n_nan_bins_zeroed : NaN Cn²dh bins set to 0 in kept profiles.
    n_profiles_nan_zeroed : kept profiles that had at least one NaN bin zeroed.
    n_zero_bins : bins that are exactly 0 in the kept profiles (kept as they are).
    n_nan_wind : wind speeds that are NaN in kept profiles (kept as NaN: τ0 unknown there).
    read : what was read from where (layout, keywords used), one sentence each.
    guessed : what the file did not say and was inferred (units, value kinds), and from what.
    ignored : what the file holds and was not read (rows, keywords), and why.
    """

    file: str
    format: str
    n_read: int = 0
    n_kept: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    n_nan_bins_zeroed: int = 0
    n_profiles_nan_zeroed: int = 0
    n_zero_bins: int = 0
    n_nan_wind: int = 0
    read: list[str] = field(default_factory=list)
    guessed: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)

    @property
    def n_dropped(self) -> int:
        return int(sum(self.dropped.values()))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields, with ``n_dropped``."""
        return {
            "file": self.file,
            "format": self.format,
            "n_read": self.n_read,
            "n_kept": self.n_kept,
            "n_dropped": self.n_dropped,
            "dropped": dict(self.dropped),
            "n_nan_bins_zeroed": self.n_nan_bins_zeroed,
            "n_profiles_nan_zeroed": self.n_profiles_nan_zeroed,
            "n_zero_bins": self.n_zero_bins,
            "n_nan_wind": self.n_nan_wind,
            "read": list(self.read),
            "guessed": list(self.guessed),
            "ignored": list(self.ignored),
        }

    def summary(self) -> str:
        """Human-readable multi-line account of the import."""
        lines = [
            f"file: {self.file} ({self.format})",
            f"profiles read: {self.n_read}, kept: {self.n_kept}, dropped: {self.n_dropped}",
        ]
        lines += [f"  dropped, {reason}: {n}" for reason, n in self.dropped.items()]
        lines.append(
            f"NaN bins set to 0: {self.n_nan_bins_zeroed} "
            f"(in {self.n_profiles_nan_zeroed} profiles)"
        )
        lines.append(f"zero bins (kept): {self.n_zero_bins}")
        if self.n_nan_wind:
            lines.append(f"NaN wind speeds (kept, no tau0 there): {self.n_nan_wind}")
        for title, items in (("read", self.read), ("guessed", self.guessed),
                             ("not read", self.ignored)):
            lines += [f"{title}: {item}" for item in items]
        return "\n".join(lines)

    def merge(self, other: ImportReport) -> None:
        self.n_read += other.n_read
        self.n_kept += other.n_kept
        for k, v in other.dropped.items():
            self.dropped[k] = self.dropped.get(k, 0) + v
        self.n_nan_bins_zeroed += other.n_nan_bins_zeroed
        self.n_profiles_nan_zeroed += other.n_profiles_nan_zeroed
        self.n_zero_bins += other.n_zero_bins
        self.n_nan_wind += other.n_nan_wind
        for mine, theirs in ((self.read, other.read), (self.guessed, other.guessed),
                             (self.ignored, other.ignored)):
            mine.extend(t for t in theirs if t not in mine)


@dataclass
class _Raw:
    """Profiles as read, before the NaN/zero policy: rows are where each came from."""

    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    meta: pd.DataFrame
    rows: NDArray[np.int64]
    columns: list[str]
    wind_speed_m_s: NDArray[np.float64] | None = None
    read: list[str] = field(default_factory=list)
    guessed: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    hdu: int | None = None



def atomic_open(path: Path) -> contextlib.AbstractContextManager[BinaryIO]:
    """Binary file handle on a temporary file next to ``path``, renamed over it on success
    (:func:`tomoscope.atomic.atomic_write`); missing parent directories are created first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path)


# --- the NaN / zero policy -------------------------------------------------------------------


def _apply_policy(
    raw: _Raw, path: Path, fmt: str, max_nan_fraction: float
) -> tuple[ProfileSet, ImportReport]:
    report = ImportReport(file=str(path), format=fmt, n_read=int(raw.cn2dh.shape[0]),
                          read=list(raw.read), guessed=list(raw.guessed),
                          ignored=list(raw.ignored))
    j = raw.cn2dh
    _check_heights(raw.heights_m, path, raw.columns, raw.hdu)
    bad_inf = np.isinf(j)
    bad_neg = j < 0
    for mask, why in ((bad_inf, "infinite Cn2dh"), (bad_neg, "negative Cn2dh")):
        if mask.any():
            r, c = np.argwhere(mask)[0]
            raise ProfileFormatError(f"{why} ({j[r, c]:g})", path, int(raw.rows[r]),
                                     raw.columns[c], hdu=raw.hdu)
    ids = raw.meta["id"].astype(str)
    dup = ids.duplicated()
    if dup.any():
        r = int(np.flatnonzero(dup.to_numpy())[0])
        raise ProfileFormatError(f"duplicate profile id {ids.iloc[r]!r}", path,
                                 int(raw.rows[r]), "id", hdu=raw.hdu)
    nan = np.isnan(j)
    n_nan = nan.sum(axis=1)
    too_many = n_nan > max_nan_fraction * j.shape[1]
    j = np.where(nan, 0.0, j)
    zero_total = ~too_many & (j.sum(axis=1) <= 0)
    keep = ~too_many & ~zero_total
    if too_many.any():
        report.dropped[f"more than {max_nan_fraction:.0%} of bins NaN"] = int(too_many.sum())
    if zero_total.any():
        report.dropped["zero total turbulence"] = int(zero_total.sum())
    if not keep.any():
        raise ProfileFormatError(
            f"no usable profile among {report.n_read} read "
            f"({'; '.join(f'{k}: {v}' for k, v in report.dropped.items()) or 'file is empty'})",
            path,
        )
    report.n_kept = int(keep.sum())
    report.n_nan_bins_zeroed = int(n_nan[keep].sum())
    report.n_profiles_nan_zeroed = int((n_nan[keep] > 0).sum())
    report.n_zero_bins = int(((raw.cn2dh == 0) & keep[:, None]).sum())
    wind = None
    if raw.wind_speed_m_s is not None:
        wind = raw.wind_speed_m_s[keep]
        report.n_nan_wind = int(np.isnan(wind).sum())
        if np.isnan(wind).all():
            wind = None
    meta = raw.meta[keep].reset_index(drop=True)
    try:
        return ProfileSet(raw.heights_m, j[keep], meta, wind), report
    except ValueError as exc:  # the checks above should leave nothing for ProfileSet to refuse
        raise ProfileFormatError(str(exc), path) from exc


def _check_heights(h: NDArray[np.float64], path: Path, columns: list[str],
                   hdu: int | None = None) -> None:
    for i in range(h.size):
        if not np.isfinite(h[i]) or h[i] < 0:
            raise ProfileFormatError(f"altitude {h[i]:g} is not a finite value >= 0 m", path,
                                     None, columns[i], hdu=hdu)
    for i in range(1, h.size):
        if h[i] <= h[i - 1]:
            raise ProfileFormatError(
                f"altitudes must be strictly increasing ({h[i - 1]:g} then {h[i]:g} m)",
                path, None, columns[i], hdu=hdu)

