"""CSV profile files: wide (one row per profile) and long (one row per layer)."""

from __future__ import annotations

import csv
import io
import operator
from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd

from tomoscope.atmosphere.formats.common import (
    _META,
    DEFAULT_READ_LIMITS,
    ProfileFormatError,
    ReadLimits,
    _Raw,
)
from tomoscope.atmosphere.formats.text import (
    _csv_rows,
    _float_row,
    _floats_at_once,
    _fmt_height,
    _header,
    _night_of,
    _nights_of,
    _parse_time,
    _parse_times,
    _text_writer,
    _to_float,
)
from tomoscope.atmosphere.profileset import ProfileSet

_BLOCK_VALUES = 1 << 18
"""Values of a wide CSV converted to floats at once."""


def _read_csv_wide(path: Path, limits: ReadLimits = DEFAULT_READ_LIMITS) -> _Raw:
    # more columns than id, time, night, source and the altitude bins allowed: refused from
    # the header line's length, before a million names are made
    rows = _csv_rows(path, limits.max_bytes, max_fields=limits.max_layers + 1 + len(_META),
                     fields_note=f" (id, {', '.join(_META)} and at most {limits.max_layers} "
                     "altitude bins)")
    first = next(rows, None)
    if first is None:
        raise ProfileFormatError("empty file: expected a header with id and altitudes", path, 1)
    hline, header = first[0], _header(first[1])
    names = [h.lower() for h in header]
    if "id" not in names:
        raise ProfileFormatError("header has no 'id' column", path, hline, header[0][:40])
    meta_cols = {n: i for i, n in enumerate(names) if n in ("id", *_META)}
    alt_idx = [i for i, n in enumerate(names) if n not in meta_cols]
    if len(alt_idx) > limits.max_layers:
        limits.check_layers(len(alt_idx), path, hline,
                            header[alt_idx[limits.max_layers]][:40])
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
    columns = [header[i] for i in alt_idx]
    meta: dict[str, list[str]] = {"id": [], "time": [], "night": [], "source": []}
    lines: list[int] = []
    values: list[np.ndarray] = []
    cells: list[str] = []
    pick = operator.itemgetter(*alt_idx)
    n_alt = len(alt_idx)

    def convert() -> None:
        # a block of rows to floats at once (8 bytes a value are kept, not a string object);
        # row by row only when a cell is not a number, to name it
        n = len(cells) // n_alt
        block = _floats_at_once(cells, n)
        if block is None:
            first = len(lines) - n
            block = np.vstack([_float_row(cells[r * n_alt:(r + 1) * n_alt], path,
                                          lines[first + r], columns) for r in range(n)])
        values.append(block)
        cells.clear()

    try:
        for line, fields in rows:
            if len(fields) != n_cols:
                raise ProfileFormatError(
                    f"has {len(fields)} fields, the header has {n_cols}", path, line,
                    header[min(len(fields), n_cols - 1)])
            limits.check_profiles(len(lines) + 1, heights.size, path, line)
            pid = fields[meta_cols["id"]].strip()
            if not pid:
                raise ProfileFormatError("empty profile id", path, line, "id")
            meta["id"].append(pid)
            for name in _META:
                meta[name].append(fields[meta_cols[name]].strip() if name in meta_cols else "")
            picked = pick(fields)
            if n_alt == 1:
                cells.append(picked)
            else:
                cells.extend(picked)
            lines.append(line)
            if len(cells) >= _BLOCK_VALUES:
                convert()
    except ProfileFormatError:
        if cells:
            convert()  # a bad number in an earlier row is the first error, as read row by row
        raise
    if cells:
        convert()
    line_nums = np.asarray(lines, dtype=np.int64)
    j = np.vstack(values) if values else np.empty((0, len(alt_idx)))
    meta["time"] = _parse_times(meta["time"], path, line_nums, "time")
    fill = iter(_nights_of([t for n, t in zip(meta["night"], meta["time"], strict=True)
                            if not n]))
    meta["night"] = [n or next(fill) for n in meta["night"]]
    meta["source"] = [s or path.name for s in meta["source"]]
    return _Raw(heights, j, pd.DataFrame(meta), line_nums, columns)


def csv_wide_text(profiles: ProfileSet) -> str:
    """The wide CSV of ``profiles`` as a string (``id,time,night`` then one column per altitude)."""
    buf = io.BytesIO()
    _write_csv_wide(profiles, buf)
    return buf.getvalue().decode("utf-8")



def _write_csv_wide(ps: ProfileSet, fh: IO[bytes]) -> None:
    out = _text_writer(fh)
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["id", "time", "night", *(_fmt_height(h) for h in ps.heights_m)])
    for i, row in enumerate(ps.meta.itertuples(index=False)):
        w.writerow([row.id, row.time, row.night, *map(repr, ps.cn2dh[i].tolist())])
    out.detach()


# --- CSV long --------------------------------------------------------------------------------


def _read_csv_long(path: Path, limits: ReadLimits = DEFAULT_READ_LIMITS) -> _Raw:
    rows = _csv_rows(path, limits.max_bytes)
    head_row = next(rows, None)
    if head_row is None:
        raise ProfileFormatError("empty file: expected a header id,height_m,cn2dh", path, 1)
    hline, header = head_row[0], _header(head_row[1])
    names = [h.lower() for h in header]
    if "cn2dh" not in names and "cn2dh_m13" in names:
        names[names.index("cn2dh_m13")] = "cn2dh"  # the one-profile simulator export
    for need in ("height_m", "cn2dh"):
        if need not in names:
            raise ProfileFormatError(f"header has no {need!r} column", path, hline)
    col = {n: i for i, n in enumerate(names)}
    single = "id" not in col  # one profile, one row per layer, named by the file
    profiles: dict[str, dict[str, Any]] = {}
    n_rows = 0
    for line, fields in rows:
        n_rows += 1
        if n_rows > limits.max_values:
            raise ProfileFormatError(f"more than the limit of {limits.max_values} values "
                                     "(rows)", path, line)
        if len(fields) != len(header):
            raise ProfileFormatError(f"has {len(fields)} fields, the header has {len(header)}",
                                     path, line)
        pid = path.stem if single else fields[col["id"]].strip()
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
            limits.check_profiles(len(profiles) + 1, 1, path, line)
            time = _parse_time(fields[col["time"]], path, line, "time") if "time" in col else ""
            night = fields[col["night"]].strip() if "night" in col else ""
            entry = profiles[pid] = {"row": line, "time": time, "night": night or _night_of(time),
                                     "layers": {}}
        if h in entry["layers"]:
            raise ProfileFormatError(f"altitude {h:g} m repeated for profile {pid!r}", path,
                                     line, "height_m")
        entry["layers"][h] = (v, ws, line)
        if len(entry["layers"]) > limits.max_layers:
            limits.check_layers(len(entry["layers"]), path, line, "height_m")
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
    raw = _Raw(heights, j, pd.DataFrame(meta), line_nums, columns, wind if has_wind else None)
    if single:
        raw.read.append(f"one profile (no id column): its id is the file name {path.stem!r}")
    skipped = [header[i] for i, n in enumerate(names)
               if n not in ("id", "height_m", "cn2dh", "time", "night", "wind_speed_m_s")]
    if skipped:
        raw.ignored.append(f"columns {', '.join(skipped)}: derived or not used")
    return raw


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

