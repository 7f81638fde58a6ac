"""Text helpers shared by the CSV and Stereo-SCIDAR readers: times, numbers, lines."""

from __future__ import annotations

import codecs
import csv
import io
import itertools
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope.atmosphere.formats.common import MAX_PROFILE_FILE_BYTES, ProfileFormatError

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


def _nights_of(times: list[str]) -> list[str]:
    """:func:`_night_of` of many canonical times at once ("" stays "")."""
    if not times:
        return []
    t = pd.to_datetime(pd.Series(times).str.rstrip("Z").replace("", None), format="ISO8601")
    night = (t - pd.Timedelta(hours=16)).dt.strftime("%Y-%m-%d")
    return ["" if pd.isna(v) else str(v) for v in night]


def _to_float(s: str, path: Path, row: int, column: str) -> float:
    t = s.strip()
    try:
        return float(t)
    except ValueError:
        if t == "" or t.lower() in ("na", "n/a", "null", "none"):
            return float("nan")
        raise ProfileFormatError(f"not a number: {t[:40]!r}", path, row, column) from None


def _spellings(*words: str) -> list[str]:
    """Every upper/lower-case spelling of ``words``."""
    out: list[str] = []
    for w in words:
        out += ["".join(c) for c in itertools.product(*({ch.lower(), ch.upper()} for ch in w))]
    return out


_NAN_WORDS = [s + w for w in _spellings("nan") for s in ("", "+", "-")] + _spellings(
    "na", "n/a", "null", "none")
"""What :func:`_to_float` reads as NaN (Python's float and the NA words), for pandas."""


def _floats_at_once(cells: list[str], n_rows: int) -> NDArray[np.float64] | None:
    """``cells`` (n_rows × columns, row after row) parsed by pandas' C reader, one value a
    line; None when one of them is not read there as :func:`_to_float` reads it (a cell with a
    line break or a word pandas does not know): the caller then parses row by row, which names
    the cell."""
    if not cells:
        return np.empty((n_rows, 0))
    text = "\n".join(cells)
    if "\r" in text or not text.isascii():
        return None
    try:
        v = pd.read_csv(io.BytesIO(text.encode("ascii")), header=None, names=["v"],
                        dtype=np.float64, keep_default_na=False, na_values=["", *_NAN_WORDS],
                        skip_blank_lines=False, quoting=csv.QUOTE_NONE, engine="c").to_numpy()
    except (ValueError, pd.errors.ParserError):
        return None
    if v.size != len(cells):
        return None
    return v.reshape(n_rows, -1)


def _float_row(cells: list[str], path: Path, line: int, columns: list[str]
               ) -> NDArray[np.float64]:
    """One row of cells to floats; empty cells and NA words become NaN.

    numpy parses the row at once; only if that fails are the cells parsed one by one, to name
    the column of the first bad one.
    """
    try:
        return np.array(cells, dtype=float)
    except ValueError:
        return np.array([_to_float(v, path, line, columns[c]) for c, v in enumerate(cells)])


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


_CHUNK = 1 << 20


def _read_text(path: Path, max_bytes: int = MAX_PROFILE_FILE_BYTES) -> str:
    """The UTF-8 text of a profile file, read in chunks: a file larger than ``max_bytes`` (by
    its size, or while reading a device or a pipe), not UTF-8 or holding a NUL byte is refused
    at the chunk where that shows, before the rest is read."""
    try:
        with open(path, "rb") as fh:
            st = os.fstat(fh.fileno())
            if stat.S_ISREG(st.st_mode) and st.st_size > max_bytes:
                raise ProfileFormatError(f"{st.st_size} bytes: larger than the {max_bytes} "
                                         "bytes a profile file may have", path)
            decoder = codecs.getincrementaldecoder("utf-8-sig")()
            parts: list[str] = []
            size = 0
            lines = 1
            while True:
                chunk = fh.read(_CHUNK)
                size += len(chunk)
                if size > max_bytes:
                    raise ProfileFormatError(f"larger than the {max_bytes} bytes a profile "
                                             "file may have", path)
                nul = chunk.find(b"\x00")
                if nul >= 0:
                    raise ProfileFormatError("contains a NUL byte: not a text file", path,
                                             lines + chunk[:nul].count(b"\n"))
                try:
                    parts.append(decoder.decode(chunk, final=not chunk))
                except UnicodeDecodeError as exc:
                    raise ProfileFormatError("not UTF-8 text", path,
                                             lines + chunk[: max(exc.start, 0)].count(b"\n")
                                             ) from None
                if not chunk:
                    break
                lines += chunk.count(b"\n")
    except OSError as exc:
        raise ProfileFormatError(f"cannot be read ({exc.strerror})", path) from exc
    # universal newlines, as text mode would read them (csv and splitlines need no more)
    return "".join(parts)


def _csv_rows(path: Path, max_bytes: int = MAX_PROFILE_FILE_BYTES,
              max_fields: int | None = None, fields_note: str = ""
              ) -> Iterator[tuple[int, list[str]]]:
    """Rows of a CSV file with their 1-based line numbers; comments (#) and blank lines
    skipped. A generator: the caller checks the header and each row as they come.

    With ``max_fields``, a first line of more separators than that is refused from the
    count of its commas, before a field of it is made (a quoted comma counts too: it would
    only make a header of names that are not altitudes look longer).
    """
    text = _read_text(path, max_bytes)
    if max_fields is not None:
        start, line = 0, 1
        while start < len(text):
            end = text.find("\n", start)
            end = len(text) if end < 0 else end
            first = text[start:end].strip()
            if first and not first.startswith("#"):
                n = text.count(",", start, end) + 1
                if n > max_fields:
                    raise ProfileFormatError(f"{n} columns, more than the {max_fields} a "
                                             f"header may have{fields_note}", path, line)
                break
            start, line = end + 1, line + 1
    reader = csv.reader(io.StringIO(text))
    try:
        for fields in reader:
            if not fields or all(not f.strip() for f in fields) or fields[0].startswith("#"):
                continue
            yield reader.line_num, fields
    except csv.Error as exc:
        raise ProfileFormatError(f"malformed CSV ({exc})", path, reader.line_num) from exc


def _header(fields: list[str]) -> list[str]:
    return [f.strip() for f in fields]



def _fmt_height(h: float) -> str:
    return f"{h:.0f}" if float(h).is_integer() else repr(float(h))


def _text_writer(fh: IO[bytes]) -> io.TextIOWrapper:
    return io.TextIOWrapper(fh, encoding="utf-8", newline="", write_through=True)

