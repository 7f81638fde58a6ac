"""Text helpers shared by the CSV and Stereo-SCIDAR readers: times, numbers, lines."""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path
from typing import IO

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope.atmosphere.formats.common import ProfileFormatError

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



def _fmt_height(h: float) -> str:
    return f"{h:.0f}" if float(h).is_integer() else repr(float(h))


def _text_writer(fh: IO[bytes]) -> io.TextIOWrapper:
    return io.TextIOWrapper(fh, encoding="utf-8", newline="", write_through=True)

