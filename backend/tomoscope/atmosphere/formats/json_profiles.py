"""Profiles as JSON.

Written (``json``)::

    {"format": "tomoscope-profiles", "version": 1, "heights_m": [...],
     "profiles": [{"id": ..., "time": ..., "night": ..., "source": ...,
                   "cn2dh": [...], "wind_speed_m_s": [...] or null}, ...]}

Read, besides that: one profile as an object with ``heights_m`` and ``cn2dh`` (the simulator
export and the dashboard's download; ``id`` or ``name``, ``time``, ``night`` and
``wind_speed_m_s`` optional), and a set like ``data/eso35.json``: ``heights_m`` and an object
``profiles`` of name -> ``{"r0_m", "fractions_percent" (or "fractions" or "cn2dh"),
"wind_speed_m_s"}``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import IO, Any

import numpy as np
import pandas as pd

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.formats.common import (
    DEFAULT_READ_LIMITS,
    TOMOSCOPE_FORMAT_NAME,
    ProfileFormatError,
    ReadLimits,
    _Raw,
)
from tomoscope.atmosphere.formats.text import _night_of, _parse_time, _read_text
from tomoscope.atmosphere.profileset import ProfileSet

MAX_JSON_BYTES = 256 * 2**20
JSON_VERSION = 1


def _vec(v: Any, key: str, path: Path, n: int | None = None, nan_ok: bool = False
         ) -> np.ndarray:
    if not isinstance(v, list) or not v or not all(
            (isinstance(x, int | float) and not isinstance(x, bool)) or (nan_ok and x is None)
            for x in v):
        raise ProfileFormatError("must be a non-empty list of numbers", path, keyword=key)
    try:
        a = np.array([np.nan if x is None else x for x in v], dtype=float)
    except OverflowError:
        raise ProfileFormatError("holds a number too large for a float", path,
                                 keyword=key) from None
    if n is not None and a.size != n:
        raise ProfileFormatError(f"{a.size} values for {n} altitudes", path, keyword=key)
    return a


def _text(d: dict[str, Any], key: str) -> str:
    v = d.get(key, "")
    return "" if v is None else str(v)


def read_json(path: Path, limits: ReadLimits = DEFAULT_READ_LIMITS) -> _Raw:
    # read within the bound (a device or a sparse file is refused at its first chunk)
    text = _read_text(path, min(limits.max_bytes, MAX_JSON_BYTES))
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ProfileFormatError(f"not valid JSON ({exc.msg})", path, exc.lineno) from None
    except RecursionError:
        raise ProfileFormatError("not valid JSON (nested too deeply)", path) from None
    except OSError as exc:
        raise ProfileFormatError(f"cannot be read ({exc.strerror})", path) from exc
    if not isinstance(doc, dict):
        raise ProfileFormatError("must be a JSON object with heights_m", path)
    if "heights_m" not in doc:
        raise ProfileFormatError("no heights_m", path, keyword="heights_m")
    if isinstance(doc["heights_m"], list):
        limits.check_layers(len(doc["heights_m"]), path, keyword="heights_m")
    heights = _vec(doc["heights_m"], "heights_m", path)
    n = heights.size
    read: list[str] = []
    ignored: list[str] = []
    ids: list[str] = []
    times: list[str] = []
    nights: list[str] = []
    sources: list[str] = []
    rows: list[np.ndarray] = []
    winds: list[np.ndarray | None] = []
    profiles = doc.get("profiles")
    if isinstance(profiles, list | dict):
        limits.check_profiles(len(profiles), n, path, keyword="profiles")
    if "cn2dh" in doc and profiles is None:
        pid = _text(doc, "id") or _text(doc, "name") or path.stem
        ids.append(pid)
        rows.append(_vec(doc["cn2dh"], "cn2dh", path, n, nan_ok=True))
        times.append(_parse_time(_text(doc, "time"), path, 1, "time"))
        nights.append(_text(doc, "night"))
        sources.append(_text(doc, "source") or path.name)
        w = doc.get("wind_speed_m_s")
        winds.append(None if w is None else _vec(w, "wind_speed_m_s", path, n, nan_ok=True))
        read.append("one profile: heights_m, cn2dh")
        skipped = sorted(k for k in doc if k not in ("id", "name", "time", "night", "source",
                                                     "heights_m", "cn2dh", "wind_speed_m_s"))
        if skipped:
            ignored.append(f"keys {', '.join(skipped)}: derived or not profile data")
    elif isinstance(profiles, list):
        if doc.get("format") not in (None, TOMOSCOPE_FORMAT_NAME):
            raise ProfileFormatError(f"format {doc.get('format')!r} is not "
                                     f"{TOMOSCOPE_FORMAT_NAME!r}", path, keyword="format")
        if doc.get("version", JSON_VERSION) != JSON_VERSION:
            raise ProfileFormatError(f"version {doc.get('version')!r} is not supported (this "
                                     f"is version {JSON_VERSION})", path, keyword="version")
        for k, p in enumerate(profiles):
            key = f"profiles[{k}]"
            if not isinstance(p, dict) or "cn2dh" not in p:
                raise ProfileFormatError("must be an object with cn2dh", path, keyword=key)
            ids.append(_text(p, "id") or f"{k + 1:05d}")
            rows.append(_vec(p["cn2dh"], f"{key}.cn2dh", path, n, nan_ok=True))
            times.append(_parse_time(_text(p, "time"), path, k + 1, f"{key}.time"))
            nights.append(_text(p, "night"))
            sources.append(_text(p, "source") or path.name)
            w = p.get("wind_speed_m_s")
            winds.append(None if w is None
                         else _vec(w, f"{key}.wind_speed_m_s", path, n, nan_ok=True))
        read.append(f"{len(profiles)} profiles: heights_m, profiles[].cn2dh")
    elif isinstance(profiles, dict):
        for name, p in profiles.items():
            key = f"profiles.{name}"
            if not isinstance(p, dict):
                raise ProfileFormatError("must be an object", path, keyword=key)
            if "cn2dh" in p:
                rows.append(_vec(p["cn2dh"], f"{key}.cn2dh", path, n, nan_ok=True))
            else:
                wkey = next((k for k in ("fractions_percent", "fractions") if k in p), None)
                if wkey is None:
                    raise ProfileFormatError("needs cn2dh, or fractions_percent / fractions "
                                             "with r0_m", path, keyword=key)
                r0 = p.get("r0_m")
                if (isinstance(r0, bool) or not isinstance(r0, int | float)
                        or not 0 < r0 < 100):
                    raise ProfileFormatError("r0_m must be a number in (0, 100) m", path,
                                             keyword=f"{key}.r0_m")
                w = _vec(p[wkey], f"{key}.{wkey}", path, n)
                if (w < 0).any() or w.sum() <= 0:
                    raise ProfileFormatError("must be >= 0 with a positive sum", path,
                                             keyword=f"{key}.{wkey}")
                rows.append(prof.cn2dh_from_fractions(w, float(r0)))
            ids.append(str(name))
            times.append("")
            nights.append("")
            sources.append(path.name)
            wv = p.get("wind_speed_m_s")
            winds.append(None if wv is None
                         else _vec(wv, f"{key}.wind_speed_m_s", path, n, nan_ok=True))
        read.append(f"{len(profiles)} named profiles (r0_m with fractions, or cn2dh)")
        skipped = sorted(k for k in doc if k not in ("heights_m", "profiles"))
        if skipped:
            ignored.append(f"keys {', '.join(skipped)}: descriptions, not read")
    else:
        raise ProfileFormatError("needs cn2dh (one profile) or profiles (a list or an object)",
                                 path, keyword="profiles")
    if not rows:
        raise ProfileFormatError("no profiles", path, keyword="profiles")
    wind = None
    if any(w is not None for w in winds):
        wind = np.vstack([np.full(n, np.nan) if w is None else w for w in winds])
    nights = [v or _night_of(t) for v, t in zip(nights, times, strict=True)]
    meta = pd.DataFrame({"id": ids, "time": times, "night": nights, "source": sources})
    order = np.argsort(heights, kind="stable")
    if not (order == np.arange(n)).all():
        heights = heights[order]
        rows = [r[order] for r in rows]
        wind = None if wind is None else wind[:, order]
        read.append("heights_m sorted into increasing order")
    return _Raw(heights, np.vstack(rows), meta, np.arange(1, len(rows) + 1),
                [f"cn2dh[{b}]" for b in range(n)], wind, read=read, ignored=ignored)


def _floats(a: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(x) else x for x in a.tolist()]


def json_document(ps: ProfileSet) -> dict[str, Any]:
    """The ``json`` file's content as a JSON-native object (NaN winds become null)."""
    profiles = []
    for i, row in enumerate(ps.meta.itertuples(index=False)):
        profiles.append({
            "id": str(row.id), "time": str(row.time), "night": str(row.night),
            "source": str(row.source), "cn2dh": ps.cn2dh[i].tolist(),
            "wind_speed_m_s": (None if ps.wind_speed_m_s is None
                               else _floats(ps.wind_speed_m_s[i])),
        })
    return {"format": TOMOSCOPE_FORMAT_NAME, "version": JSON_VERSION,
            "units": {"heights_m": "m above the telescope, zenith", "cn2dh": "m^(1/3)",
                      "wind_speed_m_s": "m/s"},
            "heights_m": ps.heights_m.tolist(), "profiles": profiles}


def _write_json(ps: ProfileSet, fh: IO[bytes]) -> None:
    fh.write(json.dumps(json_document(ps), allow_nan=False).encode("utf-8"))
