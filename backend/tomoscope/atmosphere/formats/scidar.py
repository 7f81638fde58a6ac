"""Stereo-SCIDAR per-night text files (one profile per row), and directories of them."""

from __future__ import annotations

import io
import os
import re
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
from tomoscope.atmosphere.formats.text import _night_of, _parse_time, _read_text, _to_float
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


def _read_scidar_dir(path: Path, max_nan_fraction: float,
                     limits: ReadLimits = DEFAULT_READ_LIMITS) -> tuple[ProfileSet, ImportReport]:
    files = sorted(f for f in path.iterdir()
                   if f.is_file() and f.suffix.lower() in (".txt", ".dat"))
    if not files:
        raise ProfileFormatError("directory holds no Stereo-SCIDAR *.txt or *.dat file", path)
    report = ImportReport(file=str(path), format="scidar")
    sets: list[ProfileSet] = []
    n_read = 0
    for f in files:
        raw = _read_scidar(f, limits)
        n_read += raw.cn2dh.shape[0]
        limits.check_profiles(n_read, raw.heights_m.size, f)
        ps, rep = _apply_policy(raw, f, "scidar", max_nan_fraction)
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
