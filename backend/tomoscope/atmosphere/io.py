"""Reading and writing profile files: Stereo-SCIDAR nights, CSV (wide and long), FITS tables and
tomoscope's own profile file. The formats and the NaN/zero policy are described in
``docs/formats.md``.

Every reader returns a :class:`~tomoscope.atmosphere.profileset.ProfileSet` and an
:class:`ImportReport` that counts everything read, kept, changed and dropped; malformed input
raises :class:`ProfileFormatError` naming the file, row and column. Writers are atomic: the file
appears complete or not at all.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, BinaryIO

import numpy as np
import pandas as pd
from astropy.io import fits
from numpy.typing import NDArray

from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.atomic import atomic_write

FORMATS = ("scidar", "csv-wide", "csv-long", "fits-table", "tomoscope")
"""Format names accepted by :func:`read_profiles` and :func:`write_profiles`
(``csv`` and ``fits`` are accepted too and resolved from the content)."""

TOMOSCOPE_FORMAT_NAME = "tomoscope-profiles"
TOMOSCOPE_FORMAT_VERSION = 1
"""Version of tomoscope's own profile file (FITS keyword ``FMTVER``)."""

MAX_NAN_FRACTION = 0.1
"""Default share of NaN bins up to which a profile is kept with those bins set to 0."""

SCIDAR_LEADING = ("time", "r0", "seeing", "tau0", "theta0", "scintillation index")
SCIDAR_PER_BIN = ("altitude", "Cn2dh", "wind speed", "wind direction")

_FITS_SUFFIXES = (".fits", ".fit", ".fts", ".fits.gz")
_META = ("time", "night", "source")


class ProfileFormatError(ValueError):
    """A profile file that cannot be read: the message names the file, row and column.

    Attributes
    ----------
    file : str
        Path of the file.
    row : int or None
        1-based line number in text files (the header is line 1 in CSV), 1-based table row in
        FITS; None when the problem is not in one row.
    column : str or None
        Column name (CSV, FITS) or field description (Stereo-SCIDAR); None when not in one column.
    """

    def __init__(self, message: str, file: str | os.PathLike[str], row: int | None = None,
                 column: str | None = None) -> None:
        self.file = str(file)
        self.row = row
        self.column = column
        self.reason = message
        where = [self.file]
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column}")
        super().__init__(f"{', '.join(where)}: {message}")


@dataclass
class ImportReport:
    """What an import did with the data: nothing is dropped or changed without being counted.

    Attributes
    ----------
    file : path read.
    format : format name (one of :data:`FORMATS`).
    n_read : profiles found in the file.
    n_kept : profiles in the returned ProfileSet.
    dropped : reason -> number of profiles dropped for it.
    n_nan_bins_zeroed : NaN Cn²dh bins set to 0 in kept profiles.
    n_profiles_nan_zeroed : kept profiles that had at least one NaN bin zeroed.
    n_zero_bins : bins that are exactly 0 in the kept profiles (kept as they are).
    n_nan_wind : wind speeds that are NaN in kept profiles (kept as NaN: τ0 unknown there).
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


@dataclass
class _Raw:
    """Profiles as read, before the NaN/zero policy: rows are where each came from."""

    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    meta: pd.DataFrame
    rows: NDArray[np.int64]
    columns: list[str]
    wind_speed_m_s: NDArray[np.float64] | None = None


# --- public entry points ---------------------------------------------------------------------


def detect_format(path: str | os.PathLike[str]) -> str:
    """Format of a file from its extension and content (one of :data:`FORMATS`)."""
    p = Path(path)
    if p.is_dir():
        return "scidar"
    if not p.exists():
        raise ProfileFormatError("no such file", p)
    try:
        with open(p, "rb") as fh:
            head = fh.read(4096)
    except OSError as exc:
        raise ProfileFormatError(f"cannot be read ({exc.strerror})", p) from exc
    name = p.name.lower()
    if head.startswith(b"SIMPLE  =") or name.endswith(_FITS_SUFFIXES):
        return _fits_kind(p)
    first = head.decode("utf-8", errors="replace").lstrip("\ufeff").splitlines()
    first_line = next((ln for ln in first if ln.strip() and not ln.startswith("#")), "")
    fields = [f.strip().strip('"').lower() for f in first_line.split(",")]
    if "id" in fields:
        return "csv-long" if {"height_m", "cn2dh"} <= set(fields) else "csv-wide"
    if name.endswith(".csv") and fields and not _looks_like_time(fields[0]):
        return "csv-wide"
    return "scidar"


def read_profiles(
    path: str | os.PathLike[str],
    format: str | None = None,
    *,
    max_nan_fraction: float = MAX_NAN_FRACTION,
) -> tuple[ProfileSet, ImportReport]:
    """Read a profile file (or a directory of Stereo-SCIDAR nights).

    Parameters
    ----------
    path : path
        The file; a directory reads every ``*.txt``/``*.dat`` Stereo-SCIDAR night in it.
    format : str, optional
        One of :data:`FORMATS` (or ``csv``/``fits``); detected from extension and content if None.
    max_nan_fraction : float
        NaN policy: a profile with at most this share of NaN Cn²dh bins is kept with them set to
        0; with more it is dropped. A profile whose total is 0 is dropped. Both are counted.

    Returns
    -------
    (ProfileSet, ImportReport)

    Raises
    ------
    ProfileFormatError
        Malformed content (unparsable or negative values, inconsistent altitudes, duplicate ids,
        no usable profile), naming file, row and column.
    """
    p = Path(path)
    fmt = detect_format(p) if format is None else _resolve_format(format, p)
    if fmt == "scidar" and p.is_dir():
        return _read_scidar_dir(p, max_nan_fraction)
    readers: dict[str, Callable[[Path], _Raw]] = {
        "scidar": _read_scidar,
        "csv-wide": _read_csv_wide,
        "csv-long": _read_csv_long,
        "fits-table": _read_fits_table,
        "tomoscope": _read_tomoscope,
    }
    raw = readers[fmt](p)
    return _apply_policy(raw, p, fmt, max_nan_fraction)


def write_profiles(
    profiles: ProfileSet, path: str | os.PathLike[str], format: str | None = None
) -> list[Path]:
    """Write ``profiles`` atomically; returns the files written.

    ``format`` is one of :data:`FORMATS`; if None it follows the extension (``.csv`` -> wide CSV,
    FITS extensions -> tomoscope's own file, otherwise Stereo-SCIDAR text). For ``scidar`` a set
    with several nights needs ``path`` to be a directory (one file ``<night>.txt`` per night).
    """
    p = Path(path)
    if format is None:
        name = p.name.lower()
        fmt = ("csv-wide" if name.endswith(".csv")
               else "tomoscope" if name.endswith(_FITS_SUFFIXES) else "scidar")
    else:
        fmt = format.lower()
        fmt = {"csv": "csv-wide", "fits": "tomoscope"}.get(fmt, fmt)
        if fmt not in FORMATS:
            raise ValueError(f"format: unknown {format!r}; known: {', '.join(FORMATS)}")
    if fmt == "scidar":
        return _write_scidar(profiles, p)
    writers: dict[str, Callable[[ProfileSet, IO[bytes]], None]] = {
        "csv-wide": _write_csv_wide,
        "csv-long": _write_csv_long,
        "fits-table": _write_fits_table,
        "tomoscope": _write_tomoscope,
    }
    with atomic_open(p) as fh:
        writers[fmt](profiles, fh)
    return [p]


def atomic_open(path: Path) -> contextlib.AbstractContextManager[BinaryIO]:
    """Binary file handle on a temporary file next to ``path``, renamed over it on success
    (:func:`tomoscope.atomic.atomic_write`); missing parent directories are created first."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path)


# --- the NaN / zero policy -------------------------------------------------------------------


def _apply_policy(
    raw: _Raw, path: Path, fmt: str, max_nan_fraction: float
) -> tuple[ProfileSet, ImportReport]:
    report = ImportReport(file=str(path), format=fmt, n_read=int(raw.cn2dh.shape[0]))
    j = raw.cn2dh
    _check_heights(raw.heights_m, path, raw.columns)
    bad_inf = np.isinf(j)
    bad_neg = j < 0
    for mask, why in ((bad_inf, "infinite Cn2dh"), (bad_neg, "negative Cn2dh")):
        if mask.any():
            r, c = np.argwhere(mask)[0]
            raise ProfileFormatError(f"{why} ({j[r, c]:g})", path, int(raw.rows[r]),
                                     raw.columns[c])
    ids = raw.meta["id"].astype(str)
    dup = ids.duplicated()
    if dup.any():
        r = int(np.flatnonzero(dup.to_numpy())[0])
        raise ProfileFormatError(f"duplicate profile id {ids.iloc[r]!r}", path,
                                 int(raw.rows[r]), "id")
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


def _check_heights(h: NDArray[np.float64], path: Path, columns: list[str]) -> None:
    for i in range(h.size):
        if not np.isfinite(h[i]) or h[i] < 0:
            raise ProfileFormatError(f"altitude {h[i]:g} is not a finite value >= 0 m", path,
                                     None, columns[i])
    for i in range(1, h.size):
        if h[i] <= h[i - 1]:
            raise ProfileFormatError(
                f"altitudes must be strictly increasing ({h[i - 1]:g} then {h[i]:g} m)",
                path, None, columns[i])


# --- text helpers ----------------------------------------------------------------------------


def _resolve_format(format: str, p: Path) -> str:
    f = format.lower()
    if f == "csv":
        kind = detect_format(p)
        return kind if kind.startswith("csv") else "csv-wide"
    if f == "fits":
        return _fits_kind(p)
    if f not in FORMATS:
        raise ValueError(f"format: unknown {format!r}; known: {', '.join(FORMATS)}")
    return f


_TIME_RE = re.compile(
    r"^\d{4}-\d{2}-\d{2}([T ]\d{2}:\d{2}(:\d{2}(\.\d*)?)?)?(Z|[+-]\d{2}:?\d{2})?$"
)


def _looks_like_time(s: str) -> bool:
    return bool(_TIME_RE.match(s.strip()))


def _parse_time(s: str, path: Path, row: int, column: str) -> str:
    """ISO-8601 time to ``YYYY-MM-DDTHH:MM:SS[.fff]Z`` (UTC); empty stays empty."""
    s = s.strip()
    if not s:
        return ""
    if not _looks_like_time(s):
        raise ProfileFormatError(f"not an ISO-8601 time: {s[:40]!r}", path, row, column)
    try:
        t = pd.Timestamp(s)
    except (ValueError, OverflowError) as exc:
        raise ProfileFormatError(f"not a valid time: {s[:40]!r}", path, row, column) from exc
    if t.tzinfo is not None:
        t = t.tz_convert("UTC").tz_localize(None)
    text = t.isoformat()
    return text + "Z"


def _night_of(time_iso: str) -> str:
    """Night label of a UTC time at Paranal: the local (UTC-4) date of the evening, i.e. the
    date 16 h earlier, so a night's data before and after local midnight share a label."""
    if not time_iso:
        return ""
    t = pd.Timestamp(time_iso.rstrip("Z")) - pd.Timedelta(hours=16)
    return t.strftime("%Y-%m-%d")


def _to_float(s: str, path: Path, row: int, column: str) -> float:
    t = s.strip()
    try:
        return float(t)
    except ValueError:
        if t == "" or t.lower() in ("na", "n/a", "null", "none"):
            return float("nan")
        raise ProfileFormatError(f"not a number: {t[:40]!r}", path, row, column) from None


def _float_block(cells: list[list[str]], width: int, path: Path,
                 line_nums: NDArray[np.int64], columns: list[str]) -> NDArray[np.float64]:
    """Cells (rows x width strings) to floats; empty cells and NA words become NaN.

    numpy parses the whole block at once; only if that fails are the cells parsed one by one,
    to name the row and column of the first bad one.
    """
    if not cells:
        return np.empty((0, width))
    try:
        return np.array(cells, dtype=float).reshape(len(cells), width)
    except ValueError:
        pass
    out = np.empty((len(cells), width))
    for r, row in enumerate(cells):
        for c, v in enumerate(row):
            out[r, c] = _to_float(v, path, int(line_nums[r]), columns[c])
    return out


def _parse_times(values: list[str], path: Path, line_nums: NDArray[np.int64],
                 column: str) -> list[str]:
    """ISO-8601 times to canonical UTC strings, vectorised; per row only to locate an error."""
    if not values or all(v == "" for v in values):
        return list(values)
    ok = all(v == "" or _looks_like_time(v) for v in values)
    if ok:
        try:
            t = pd.to_datetime(pd.Series(values).replace("", None), utc=True, format="ISO8601")
        except (ValueError, OverflowError, TypeError):
            ok = False
    if not ok:
        return [_parse_time(v, path, int(line_nums[r]), column) for r, v in enumerate(values)]
    text = t.dt.tz_localize(None).map(lambda x: "" if pd.isna(x) else x.isoformat() + "Z")
    return [str(v) for v in text]


def _read_text(path: Path) -> str:
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            return fh.read()
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[: exc.start].count(b"\n") + 1
        raise ProfileFormatError("not UTF-8 text", path, line) from exc
    except OSError as exc:
        raise ProfileFormatError(f"cannot be read ({exc.strerror})", path) from exc


def _csv_rows(path: Path) -> list[tuple[int, list[str]]]:
    """Rows of a CSV file with their 1-based line numbers; comments (#) and blank lines skipped."""
    text = _read_text(path)
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise ProfileFormatError("contains a NUL byte: not a text file", path, line)
    reader = csv.reader(io.StringIO(text))
    out: list[tuple[int, list[str]]] = []
    try:
        for fields in reader:
            if not fields or all(not f.strip() for f in fields) or fields[0].startswith("#"):
                continue
            out.append((reader.line_num, fields))
    except csv.Error as exc:
        raise ProfileFormatError(f"malformed CSV ({exc})", path, reader.line_num) from exc
    return out


def _header(fields: list[str]) -> list[str]:
    return [f.strip() for f in fields]


# --- CSV wide --------------------------------------------------------------------------------


def _read_csv_wide(path: Path) -> _Raw:
    rows = _csv_rows(path)
    if not rows:
        raise ProfileFormatError("empty file: expected a header with id and altitudes", path, 1)
    hline, header = rows[0][0], _header(rows[0][1])
    names = [h.lower() for h in header]
    if "id" not in names:
        raise ProfileFormatError("header has no 'id' column", path, hline, header[0][:40])
    meta_cols = {n: i for i, n in enumerate(names) if n in ("id", *_META)}
    alt_idx = [i for i, n in enumerate(names) if n not in meta_cols]
    for i in alt_idx:
        if not header[i]:
            raise ProfileFormatError("empty column name", path, hline, f"{i + 1}")
    heights = np.array([_to_float(header[i], path, hline, header[i]) for i in alt_idx])
    if heights.size == 0:
        raise ProfileFormatError("no altitude columns (names must be altitudes in metres)",
                                 path, hline)
    if np.isnan(heights).any():
        i = alt_idx[int(np.flatnonzero(np.isnan(heights))[0])]
        raise ProfileFormatError("column name is not an altitude in metres", path, hline,
                                 header[i])
    dups = pd.Index(heights).duplicated()
    if dups.any():
        i = alt_idx[int(np.flatnonzero(dups)[0])]
        raise ProfileFormatError("duplicate altitude column", path, hline, header[i])
    order = np.argsort(heights, kind="stable")
    alt_idx = [alt_idx[k] for k in order]
    heights = heights[order]
    n_cols = len(header)
    body = rows[1:]
    meta: dict[str, list[str]] = {"id": [], "time": [], "night": [], "source": []}
    line_nums = np.empty(len(body), dtype=np.int64)
    cells: list[list[str]] = []
    for r, (line, fields) in enumerate(body):
        line_nums[r] = line
        if len(fields) != n_cols:
            raise ProfileFormatError(
                f"has {len(fields)} fields, the header has {n_cols}", path, line,
                header[min(len(fields), n_cols - 1)])
        pid = fields[meta_cols["id"]].strip()
        if not pid:
            raise ProfileFormatError("empty profile id", path, line, "id")
        meta["id"].append(pid)
        for name in _META:
            meta[name].append(fields[meta_cols[name]].strip() if name in meta_cols else "")
        cells.append([fields[i] for i in alt_idx])
    columns = [header[i] for i in alt_idx]
    j = _float_block(cells, len(alt_idx), path, line_nums, columns)
    meta["time"] = _parse_times(meta["time"], path, line_nums, "time")
    meta["night"] = [n or _night_of(t) for n, t in zip(meta["night"], meta["time"], strict=True)]
    meta["source"] = [s or path.name for s in meta["source"]]
    return _Raw(heights, j, pd.DataFrame(meta), line_nums, columns)


def csv_wide_text(profiles: ProfileSet) -> str:
    """The wide CSV of ``profiles`` as a string (``id,time,night`` then one column per altitude)."""
    buf = io.BytesIO()
    _write_csv_wide(profiles, buf)
    return buf.getvalue().decode("utf-8")


def _fmt_height(h: float) -> str:
    return f"{h:.0f}" if float(h).is_integer() else repr(float(h))


def _text_writer(fh: IO[bytes]) -> io.TextIOWrapper:
    return io.TextIOWrapper(fh, encoding="utf-8", newline="", write_through=True)


def _write_csv_wide(ps: ProfileSet, fh: IO[bytes]) -> None:
    out = _text_writer(fh)
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["id", "time", "night", *(_fmt_height(h) for h in ps.heights_m)])
    for i, row in enumerate(ps.meta.itertuples(index=False)):
        w.writerow([row.id, row.time, row.night, *map(repr, ps.cn2dh[i].tolist())])
    out.detach()


# --- CSV long --------------------------------------------------------------------------------


def _read_csv_long(path: Path) -> _Raw:
    rows = _csv_rows(path)
    if not rows:
        raise ProfileFormatError("empty file: expected a header id,height_m,cn2dh", path, 1)
    hline, header = rows[0][0], _header(rows[0][1])
    names = [h.lower() for h in header]
    for need in ("id", "height_m", "cn2dh"):
        if need not in names:
            raise ProfileFormatError(f"header has no {need!r} column", path, hline)
    col = {n: i for i, n in enumerate(names)}
    profiles: dict[str, dict[str, Any]] = {}
    for line, fields in rows[1:]:
        if len(fields) != len(header):
            raise ProfileFormatError(f"has {len(fields)} fields, the header has {len(header)}",
                                     path, line)
        pid = fields[col["id"]].strip()
        if not pid:
            raise ProfileFormatError("empty profile id", path, line, "id")
        h = _to_float(fields[col["height_m"]], path, line, "height_m")
        if not np.isfinite(h):
            raise ProfileFormatError("altitude is not a finite number", path, line, "height_m")
        v = _to_float(fields[col["cn2dh"]], path, line, "cn2dh")
        ws = (_to_float(fields[col["wind_speed_m_s"]], path, line, "wind_speed_m_s")
              if "wind_speed_m_s" in col else np.nan)
        entry = profiles.get(pid)
        if entry is None:
            time = _parse_time(fields[col["time"]], path, line, "time") if "time" in col else ""
            night = fields[col["night"]].strip() if "night" in col else ""
            entry = profiles[pid] = {"row": line, "time": time, "night": night or _night_of(time),
                                     "layers": {}}
        if h in entry["layers"]:
            raise ProfileFormatError(f"altitude {h:g} m repeated for profile {pid!r}", path,
                                     line, "height_m")
        entry["layers"][h] = (v, ws, line)
    if not profiles:
        raise ProfileFormatError("no profiles after the header", path, hline)
    first = next(iter(profiles.values()))
    heights = np.array(sorted(first["layers"]))
    grid = set(first["layers"])
    n = len(profiles)
    j = np.empty((n, heights.size))
    wind = np.full((n, heights.size), np.nan)
    meta: dict[str, list[str]] = {"id": [], "time": [], "night": [], "source": []}
    line_nums = np.empty(n, dtype=np.int64)
    for r, (pid, e) in enumerate(profiles.items()):
        if set(e["layers"]) != grid:
            extra = sorted(set(e["layers"]) - grid)
            missing = sorted(grid - set(e["layers"]))
            line = e["layers"][extra[0]][2] if extra else e["row"]
            what = (f"altitude {extra[0]:g} m is not on the grid of the first profile" if extra
                    else f"profile {pid!r} has no layer at {missing[0]:g} m")
            raise ProfileFormatError(what, path, line, "height_m")
        for c, h in enumerate(heights):
            j[r, c], wind[r, c], _ = e["layers"][h]
        line_nums[r] = e["row"]
        meta["id"].append(pid)
        meta["time"].append(e["time"])
        meta["night"].append(e["night"])
        meta["source"].append(path.name)
    columns = [f"cn2dh (height_m {h:g})" for h in heights]
    has_wind = "wind_speed_m_s" in col
    return _Raw(heights, j, pd.DataFrame(meta), line_nums, columns, wind if has_wind else None)


def _write_csv_long(ps: ProfileSet, fh: IO[bytes]) -> None:
    out = _text_writer(fh)
    w = csv.writer(out, lineterminator="\n")
    has_wind = ps.wind_speed_m_s is not None
    w.writerow(["id", "height_m", "cn2dh", "time", "night"]
               + (["wind_speed_m_s"] if has_wind else []))
    for i, row in enumerate(ps.meta.itertuples(index=False)):
        for c, h in enumerate(ps.heights_m):
            extra = [repr(float(ps.wind_speed_m_s[i, c]))] if ps.wind_speed_m_s is not None else []
            w.writerow([row.id, _fmt_height(h), repr(float(ps.cn2dh[i, c])), row.time, row.night,
                        *extra])
    out.detach()


# --- Stereo-SCIDAR per-night text files ------------------------------------------------------


def _scidar_column(k: int) -> str:
    """Human name of the 0-based field k of a Stereo-SCIDAR row."""
    if k < len(SCIDAR_LEADING):
        return f"{k + 1} ({SCIDAR_LEADING[k]})"
    b, q = divmod(k - len(SCIDAR_LEADING), len(SCIDAR_PER_BIN))
    return f"{k + 1} ({SCIDAR_PER_BIN[q]} of bin {b + 1})"


_NIGHT_IN_NAME = re.compile(r"(\d{4})-?(\d{2})-?(\d{2})")


def _read_scidar(path: Path) -> _Raw:
    text = _read_text(path)
    if "\x00" in text:
        raise ProfileFormatError("contains a NUL byte: not a text file", path,
                                 text[: text.index("\x00")].count("\n") + 1)
    lines = [(n + 1, ln) for n, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if lines and lines[0][1].strip().lower().startswith("time"):
        lines = lines[1:]  # a header line naming the columns
    if not lines:
        raise ProfileFormatError("no profile rows", path)
    m = _NIGHT_IN_NAME.search(path.stem)
    night_from_name = f"{m[1]}-{m[2]}-{m[3]}" if m else ""
    n_lead, n_bin = len(SCIDAR_LEADING), len(SCIDAR_PER_BIN)
    heights: NDArray[np.float64] | None = None
    j_rows: list[NDArray[np.float64]] = []
    w_rows: list[NDArray[np.float64]] = []
    meta: dict[str, list[str]] = {"id": [], "time": [], "night": [], "source": []}
    line_nums: list[int] = []
    for line, content in lines:
        fields = [f for f in re.split(r"[,\s]+", content.strip()) if f != ""]
        n_fields = len(fields)
        if n_fields <= n_lead or (n_fields - n_lead) % n_bin:
            raise ProfileFormatError(
                f"has {n_fields} fields; expected 6 leading fields then 4 per altitude bin "
                f"(altitude, Cn2dh, wind speed, wind direction), so the named column is missing",
                path, line, _scidar_column(n_fields))
        time = _parse_time(fields[0], path, line, _scidar_column(0))
        if not time:
            raise ProfileFormatError("missing time", path, line, _scidar_column(0))
        try:
            numbers = np.array(fields[1:], dtype=float)
        except ValueError:  # locate the bad field (slow path, only on a broken row)
            numbers = np.array([_to_float(fields[k], path, line, _scidar_column(k))
                                for k in range(1, n_fields)])
        vals = numbers[n_lead - 1:].reshape(-1, n_bin)
        if heights is None:
            heights = vals[:, 0]
        elif vals.shape[0] != heights.size:
            raise ProfileFormatError(
                f"has {vals.shape[0]} altitude bins, the first row has {heights.size}", path,
                line, _scidar_column(n_fields - 1))
        else:
            diff = np.flatnonzero(~np.isclose(vals[:, 0], heights, rtol=0, atol=1e-6))
            if diff.size:
                b = int(diff[0])
                raise ProfileFormatError(
                    f"altitude {vals[b, 0]:g} m differs from the first row's {heights[b]:g} m",
                    path, line, _scidar_column(n_lead + b * n_bin))
        j_rows.append(vals[:, 1])
        w_rows.append(vals[:, 2])
        night = night_from_name or _night_of(time)
        meta["id"].append(f"{night}-{len(line_nums) + 1:04d}")
        meta["time"].append(time)
        meta["night"].append(night)
        meta["source"].append(path.name)
        line_nums.append(line)
    assert heights is not None
    columns = [_scidar_column(n_lead + b * n_bin + 1) for b in range(heights.size)]
    return _Raw(heights, np.vstack(j_rows), pd.DataFrame(meta),
                np.asarray(line_nums, dtype=np.int64), columns, np.vstack(w_rows))


def _read_scidar_dir(path: Path, max_nan_fraction: float) -> tuple[ProfileSet, ImportReport]:
    files = sorted(f for f in path.iterdir()
                   if f.is_file() and f.suffix.lower() in (".txt", ".dat"))
    if not files:
        raise ProfileFormatError("directory holds no Stereo-SCIDAR *.txt or *.dat file", path)
    report = ImportReport(file=str(path), format="scidar")
    sets: list[ProfileSet] = []
    for f in files:
        ps, rep = _apply_policy(_read_scidar(f), f, "scidar", max_nan_fraction)
        if sets and not np.array_equal(ps.heights_m, sets[0].heights_m):
            raise ProfileFormatError(f"altitude grid differs from that of {files[0].name}", f)
        sets.append(ps)
        report.merge(rep)
    winds = [s.wind_speed_m_s for s in sets]
    wind = (None if any(w is None for w in winds)
            else np.vstack([w for w in winds if w is not None]))
    meta = pd.concat([s.meta for s in sets], ignore_index=True)
    return ProfileSet(sets[0].heights_m, np.vstack([s.cn2dh for s in sets]), meta, wind), report


def _scidar_lines(ps: ProfileSet, idx: NDArray[np.intp]) -> str:
    par = ps.subset(idx).parameters()
    wind = (np.full((idx.size, ps.heights_m.size), np.nan) if ps.wind_speed_m_s is None
            else ps.wind_speed_m_s[idx])
    out = io.StringIO()
    out.write("# time r0_m seeing_arcsec tau0_s theta0_arcsec scintillation_index"
              " then per bin: altitude_m cn2dh_m^(1/3) wind_speed_m_s wind_direction_deg\n")
    times = ps.meta["time"].to_numpy(dtype=str)[idx]
    ids = ps.meta["id"].to_numpy(dtype=str)[idx]
    lead_values = np.column_stack([par["r0_m"], par["seeing_arcsec"], par["tau0_ms"] / 1e3,
                                   par["theta0_arcsec"]]).tolist()
    heights = [repr(h) for h in ps.heights_m.tolist()]
    for n, i in enumerate(idx):
        if not times[n]:
            raise ValueError(f"time: profile {ids[n]!r} has no time; "
                             "the Stereo-SCIDAR format needs one per row")
        lead = [str(times[n]), *map(repr, lead_values[n]), "nan"]
        bins = [f"{h} {c!r} {v!r} nan"
                for h, c, v in zip(heights, ps.cn2dh[i].tolist(), wind[n].tolist(), strict=True)]
        out.write(" ".join(lead + bins) + "\n")
    return out.getvalue()


def _write_scidar(ps: ProfileSet, path: Path) -> list[Path]:
    nights = ps.meta["night"].to_numpy(dtype=str)
    labels = list(dict.fromkeys(nights))
    if path.is_dir() or str(path).endswith(os.sep):
        targets = [(path / f"{label or 'unknown'}.txt", np.flatnonzero(nights == label))
                   for label in labels]
    elif len(labels) == 1:
        targets = [(path, np.arange(len(ps)))]
    else:
        raise ValueError(f"path: {len(labels)} nights need a directory (one file per night), "
                         f"got the file {path}")
    texts = [(p, _scidar_lines(ps, idx)) for p, idx in targets]
    for p, text in texts:
        with atomic_open(p) as fh:
            fh.write(text.encode("utf-8"))
    return [p for p, _ in texts]


# --- FITS ------------------------------------------------------------------------------------


def _fits_kind(path: Path) -> str:
    try:
        with fits.open(path, memmap=False) as hdul:
            return "tomoscope" if hdul[0].header.get("TOMOFMT") == TOMOSCOPE_FORMAT_NAME \
                else "fits-table"
    except (OSError, ValueError, TypeError) as exc:
        raise ProfileFormatError(f"not a readable FITS file ({exc})", path) from exc


def _open_fits(path: Path) -> fits.HDUList:
    try:
        return fits.open(path, memmap=False)
    except (OSError, ValueError, TypeError) as exc:
        raise ProfileFormatError(f"not a readable FITS file ({exc})", path) from exc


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
    with _open_fits(path) as hdul:
        table = next((h for h in hdul if isinstance(h, fits.BinTableHDU)), None)
        if table is None:
            raise ProfileFormatError("no binary table HDU", path)
        names = list(table.columns.names)
        cname = _find(names, "cn2dh", "j", "cn2_dh")
        if cname is None:
            raise ProfileFormatError("no CN2DH column (vector of J per bin, m^(1/3))", path,
                                     None, "CN2DH")
        j = np.array(table.data[cname], dtype=float, ndmin=2)
        if j.shape[0] != len(table.data):
            j = j.reshape(len(table.data), -1)
        n, nbin = j.shape
        hname = _find(names, "heights_m", "height_m", "heights", "height", "altitude")
        hdr = table.header
        if hname is not None:
            hs = np.array(table.data[hname], dtype=float).reshape(n, -1)
            if hs.shape[1] != nbin:
                raise ProfileFormatError(f"{hs.shape[1]} altitudes for {nbin} CN2DH values",
                                         path, 1, hname)
            diff = np.flatnonzero(~np.all(np.isclose(hs, hs[0], rtol=0, atol=1e-6), axis=1))
            if diff.size:
                raise ProfileFormatError("altitudes differ from those of row 1", path,
                                         int(diff[0]) + 1, hname)
            heights = hs[0]
        elif all(f"HEIGHT{b + 1}" in hdr for b in range(nbin)):
            heights = np.array([float(hdr[f"HEIGHT{b + 1}"]) for b in range(nbin)])
        elif "HSTART" in hdr and "HSTEP" in hdr:
            heights = float(hdr["HSTART"]) + float(hdr["HSTEP"]) * np.arange(nbin)
        else:
            raise ProfileFormatError(
                "no altitudes: need a HEIGHTS_M column, HEIGHT1..HEIGHTn or HSTART/HSTEP keywords",
                path, None, "HEIGHTS_M")
        idname = _find(names, "id")
        ids = _str_column(table.data, idname, n) if idname else [f"{k + 1:05d}" for k in range(n)]
        tname = _find(names, "time")
        times = [_parse_time(t, path, k + 1, tname or "TIME")
                 for k, t in enumerate(_str_column(table.data, tname, n))]
        nname = _find(names, "night")
        nights = [v or _night_of(t) for v, t in zip(_str_column(table.data, nname, n), times,
                                                     strict=True)]
        sname = _find(names, "source")
        sources = [v or path.name for v in _str_column(table.data, sname, n)]
        wname = _find(names, "wind_speed_m_s", "wind_speed")
        wind = None if wname is None else np.array(table.data[wname], dtype=float).reshape(n, -1)
    meta = pd.DataFrame({"id": ids, "time": times, "night": nights, "source": sources})
    columns = [f"{cname}[{b + 1}]" for b in range(nbin)]
    return _Raw(heights, j, meta, np.arange(1, n + 1), columns, wind)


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
    with _open_fits(path) as hdul:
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
