"""Stereo-SCIDAR per-night text files (one profile per row), and directories of them."""

from __future__ import annotations

import io
import multiprocessing
import os
import re
import threading
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope.atmosphere.formats.common import (
    DEFAULT_READ_LIMITS,
    SCIDAR_LEADING,
    SCIDAR_PER_BIN,
    ImportReport,
    ProfileFormatError,
    ReadLimits,
    _apply_policy,
    _Raw,
    atomic_open,
)
from tomoscope.atmosphere.formats.text import (
    _NAN_WORDS,
    _looks_like_time,
    _night_of,
    _nights_of,
    _parse_time,
    _parse_times,
    _read_text,
    _to_float,
)
from tomoscope.atmosphere.profileset import ProfileSet


def _scidar_column(k: int) -> str:
    """Human name of the 0-based field k of a Stereo-SCIDAR row."""
    if k < len(SCIDAR_LEADING):
        return f"{k + 1} ({SCIDAR_LEADING[k]})"
    b, q = divmod(k - len(SCIDAR_LEADING), len(SCIDAR_PER_BIN))
    return f"{k + 1} ({SCIDAR_PER_BIN[q]} of bin {b + 1})"


_NIGHT_IN_NAME = re.compile(r"(\d{4})-?(\d{2})-?(\d{2})")


def _read_scidar(path: Path, limits: ReadLimits = DEFAULT_READ_LIMITS) -> _Raw:
    text = _read_text(path, limits.max_bytes)
    lines = _profile_lines(text)
    if not lines:
        raise ProfileFormatError("no profile rows", path)
    raw = _read_scidar_vectorised(path, lines, limits)
    return raw if raw is not None else _read_scidar_rows(path, lines, limits)


def _profile_lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, line) of the rows holding profiles: comments (#), blank lines and
    a header line naming the columns left out."""
    lines = [(n + 1, ln) for n, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if lines and lines[0][1].strip().lower().startswith("time"):
        lines = lines[1:]
    return lines


_ONE_PER_LINE = bytes.maketrans(b" \t", b"\n\n")
_PRINTABLE = bytes(range(32, 127)) + b"\t\n"


def _read_scidar_vectorised(path: Path, lines: list[tuple[int, str]],
                            limits: ReadLimits) -> _Raw | None:
    """The rows parsed at once by pandas' C reader, or None when anything is off (a bound
    passed, a field count, a value, an altitude or a time that the per-row reader would
    refuse or read otherwise): :func:`_read_scidar_rows` then reads the file and names the row
    and the field. The bounds are checked from the count of rows and the fields of the first
    row before any array is made."""
    n_lead, n_bin = len(SCIDAR_LEADING), len(SCIDAR_PER_BIN)
    rows = [ln.replace(",", " ").strip() for _, ln in lines]
    n_fields = len(rows[0].split())
    n_rows = len(rows)
    if (n_fields <= n_lead or (n_fields - n_lead) % n_bin
            or n_fields > n_lead + n_bin * limits.max_layers or n_rows > limits.max_profiles
            or n_rows * ((n_fields - n_lead) // n_bin) > limits.max_values):
        return None
    split = [r.split(None, 1) for r in rows]
    if any(len(t) != 2 for t in split):
        return None
    body = "\n".join(t[1] for t in split)
    if not body.isascii():
        return None
    data = body.encode("ascii")
    if data.translate(None, _PRINTABLE):
        return None  # a control character: the per-row reader splits on more white space
    # every row must hold as many fields as the first: a short one would shift the others.
    # Without tabs, a row's spaces + 1 is at least its field count (more with runs of
    # spaces), so every row at n_fields - 1 and pandas finding n_rows (n_fields - 1) values
    # below mean every row holds exactly n_fields - 1; else the fields are counted
    per_row = None
    if b"\t" not in data:
        per_row = np.fromiter((t[1].count(" ") + 1 for t in split), dtype=np.int64,
                              count=n_rows)
    if per_row is None or (per_row != n_fields - 1).any():
        byte = np.frombuffer(data, dtype=np.uint8)
        newline = byte == 10
        gap = newline | (byte == 32) | (byte == 9)
        starts = ~gap
        starts[1:] &= gap[:-1]
        ends = np.searchsorted(np.flatnonzero(starts), np.flatnonzero(newline))
        per_row = np.diff(ends, prepend=0, append=int(starts.sum()))
    if per_row.size != n_rows or (per_row != n_fields - 1).any():
        return None
    try:
        # one value a line (blank lines, from runs of white space, skipped): one column for
        # pandas to parse, not one per field
        numbers = pd.read_csv(io.BytesIO(data.translate(_ONE_PER_LINE)), header=None,
                              names=["v"], dtype=np.float64, keep_default_na=False,
                              na_values=_NAN_WORDS, engine="c").to_numpy()
    except (ValueError, pd.errors.ParserError):
        return None  # a field that is not a number (or not as Python reads numbers)
    if numbers.size != n_rows * (n_fields - 1):
        return None
    numbers = numbers.reshape(n_rows, n_fields - 1)
    vals = numbers[:, n_lead - 1:].reshape(n_rows, -1, n_bin)
    heights = vals[0, :, 0].copy()
    if not np.isclose(vals[:, :, 0], heights, rtol=0, atol=1e-6).all():
        return None
    line_nums = np.fromiter((n for n, _ in lines), dtype=np.int64, count=n_rows)
    times = [t[0] for t in split]
    if not all(_looks_like_time(t) for t in times):
        return None
    try:
        times = _parse_times(times, path, line_nums, _scidar_column(0))
    except ProfileFormatError:
        return None
    m = _NIGHT_IN_NAME.search(path.stem)
    if m:
        nights = [f"{m[1]}-{m[2]}-{m[3]}"] * n_rows
    else:
        nights = _nights_of(times)
    meta = pd.DataFrame({"id": [f"{night}-{k + 1:04d}" for k, night in enumerate(nights)],
                         "time": times, "night": nights, "source": [path.name] * n_rows})
    columns = [_scidar_column(n_lead + b * n_bin + 1) for b in range(heights.size)]
    return _Raw(heights, np.ascontiguousarray(vals[:, :, 1]), meta, line_nums, columns,
                np.ascontiguousarray(vals[:, :, 2]))


def _read_scidar_rows(path: Path, lines: list[tuple[int, str]], limits: ReadLimits) -> _Raw:
    """The rows one by one, each checked as it comes: the reader that names the row and the
    field where a file is wrong."""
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
        if n_fields > n_lead + n_bin * limits.max_layers:
            limits.check_layers((n_fields - n_lead) // n_bin, path, line,
                                _scidar_column(n_lead + n_bin * limits.max_layers))
        limits.check_profiles(len(line_nums) + 1, (n_fields - n_lead) // n_bin, path, line)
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


_Night = tuple[int, int, "tuple[ProfileSet, ImportReport] | ProfileFormatError"]


def _read_night(f: Path, limits: ReadLimits, max_nan_fraction: float) -> _Night:
    """(rows read, altitude bins, the night's profiles and report or the policy's error): the
    error is raised by the caller after the running total is checked against the limits."""
    raw = _read_scidar(f, limits)
    try:
        return (raw.cn2dh.shape[0], raw.heights_m.size,
                _apply_policy(raw, f, "scidar", max_nan_fraction))
    except ProfileFormatError as exc:
        return raw.cn2dh.shape[0], raw.heights_m.size, exc


POOL_MIN_BYTES = 32 * 2**20
"""A folder of at least this many bytes of nights is read by a pool of processes; a smaller one
in this process (starting a process costs more than it would save)."""


def read_workers(files: list[Path]) -> int:
    """Processes that read the nights of a folder: one per core this process may run on, no
    more than there are files; 0 (read here) for a folder under :data:`POOL_MIN_BYTES`."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    if cores < 2 or len(files) < 2 or sum(f.stat().st_size for f in files) < POOL_MIN_BYTES:
        return 0
    return min(cores, len(files))


def _start_method() -> str:
    """``fork`` from a process running one thread (the command line: nothing is imported
    again), else ``spawn`` (forking a process that runs threads, a web server, can deadlock the
    child)."""
    return "fork" if threading.active_count() == 1 else "spawn"


def _read_scidar_dir(path: Path, max_nan_fraction: float,
                     limits: ReadLimits = DEFAULT_READ_LIMITS) -> tuple[ProfileSet, ImportReport]:
    files = sorted(f for f in path.iterdir()
                   if f.is_file() and f.suffix.lower() in (".txt", ".dat"))
    if not files:
        raise ProfileFormatError("directory holds no Stereo-SCIDAR *.txt or *.dat file", path)
    report = ImportReport(file=str(path), format="scidar")
    sets: list[ProfileSet] = []
    n_read = 0
    workers = read_workers(files)
    # the nights are parsed by processes (the parser holds Python's lock: threads would take
    # turns) a few files ahead of the one taken in order: the running total is checked
    # against the limits file by file, as a sequential read does, and the first error in the
    # order of the files is the one raised
    pool = (ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context(_start_method()))
            if workers else None)
    ahead: deque[Future[_Night]] = deque()
    queue = iter(files)
    try:
        for f in files:
            if pool is None:
                n_rows, n_layers, night = _read_night(f, limits, max_nan_fraction)
            else:
                while len(ahead) < 2 * workers:
                    nxt = next(queue, None)
                    if nxt is None:
                        break
                    ahead.append(pool.submit(_read_night, nxt, limits, max_nan_fraction))
                n_rows, n_layers, night = ahead.popleft().result()
            n_read += n_rows
            limits.check_profiles(n_read, n_layers, f)
            if isinstance(night, ProfileFormatError):
                raise night
            ps, rep = night
            if sets and not np.array_equal(ps.heights_m, sets[0].heights_m):
                raise ProfileFormatError(f"altitude grid differs from that of {files[0].name}",
                                         f)
            sets.append(ps)
            report.merge(rep)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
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
