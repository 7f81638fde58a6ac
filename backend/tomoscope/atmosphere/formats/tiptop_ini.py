"""TipTop / P3 parameter files: the ``[atmosphere]`` section, one profile per file.

Keys read as P3 reads them (``p3/aoSystem/aoSystem.py``): ``Wavelength`` (default 500e-9 m),
``Seeing`` (arcsec at zenith, r0 = 0.976 lambda / seeing) or, without it, ``r0_Value`` (m at
``Wavelength``), ``Cn2Weights`` (relative weights; P3 wants them to sum to 1, any positive sum is
taken here and said in the report), ``Cn2Heights`` (m above the telescope, zenith), ``WindSpeed``
(m/s). ``L0`` and ``WindDirection`` are read and not kept (the outer scale belongs to the
system; directions do not enter the tomographic error); other sections are not read. Values are
Python literals (numbers, lists of numbers); expressions are not evaluated.

A folder of ``*.ini`` files is a profile set: one profile per file, its id the file name without
``.ini``, every file on the altitudes of the first.
"""

from __future__ import annotations

import ast
import configparser
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.export_sim import P3_SEEING_COEF, format_p3_ini
from tomoscope.atmosphere.formats.common import (
    DEFAULT_READ_LIMITS,
    ProfileFormatError,
    ReadLimits,
    _Raw,
    atomic_open,
)
from tomoscope.atmosphere.formats.text import _read_text
from tomoscope.atmosphere.profileset import ProfileSet

MAX_INI_BYTES = 4 * 2**20
MAX_INI_FILES = 100_000


def _literal(value: str, key: str, path: Path) -> Any:
    text = value.strip()
    if len(text) > MAX_INI_BYTES:
        raise ProfileFormatError("value too long", path, keyword=key)
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError, TypeError):
        raise ProfileFormatError(
            f"not a number or a list of numbers: {text[:60]!r} (expressions are not evaluated)",
            path, keyword=key) from None


def _number(value: str, key: str, path: Path) -> float:
    v = _literal(value, key, path)
    try:
        finite = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    except OverflowError:  # an integer too large for a float
        finite = False
    if not finite:
        raise ProfileFormatError(f"must be a finite number, got {value.strip()[:60]!r}", path,
                                 keyword=key)
    return float(v)


def _vector(value: str, key: str, path: Path) -> np.ndarray:
    v = _literal(value, key, path)
    if isinstance(v, int | float) and not isinstance(v, bool):
        v = [v]
    if not isinstance(v, list | tuple) or not v or not all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in v):
        raise ProfileFormatError(f"must be a list of numbers, got {value.strip()[:60]!r}", path,
                                 keyword=key)
    try:
        a = np.asarray(v, dtype=float)
    except OverflowError:
        raise ProfileFormatError("holds a number too large for a float", path,
                                 keyword=key) from None
    if not np.isfinite(a).all():
        k = int(np.flatnonzero(~np.isfinite(a))[0])
        raise ProfileFormatError(f"entry {k} is {a[k]}: values must be finite", path,
                                 keyword=key)
    return a


def _section(path: Path) -> tuple[dict[str, tuple[str, str]], list[str]]:
    text = _read_text(path, MAX_INI_BYTES)  # bounded while read (a device, a sparse file)
    cp = configparser.ConfigParser(interpolation=None, inline_comment_prefixes=(";", "#"),
                                   strict=True)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    try:
        cp.read_string(text, source=str(path))
    except configparser.Error as exc:
        line = getattr(exc, "lineno", None)
        msg = str(exc).splitlines()[0][:200]
        raise ProfileFormatError(f"not an ini file ({msg})", path, line) from None
    names = {s.lower(): s for s in cp.sections()}
    if "atmosphere" not in names:
        raise ProfileFormatError(f"no [atmosphere] section (sections: "
                                 f"{', '.join(cp.sections()) or 'none'})", path,
                                 keyword="[atmosphere]")
    sec = cp[names["atmosphere"]]
    keys: dict[str, tuple[str, str]] = {}
    for k, v in sec.items():
        low = k.lower()
        if low in keys:
            raise ProfileFormatError("given twice", path, keyword=k)
        keys[low] = (k, v)
    others = [s for s in cp.sections() if s.lower() != "atmosphere"]
    return keys, others


def _read_one(path: Path) -> tuple[dict[str, Any], list[str], list[str], list[str]]:
    keys, others = _section(path)
    read: list[str] = []
    guessed: list[str] = []
    ignored: list[str] = []

    def get(name: str) -> tuple[str, str] | None:
        return keys.get(name.lower())

    wl = get("Wavelength")
    wavelength = 500e-9 if wl is None else _number(wl[1], wl[0], path)
    if wl is None:
        guessed.append("Wavelength: 500e-9 m (P3's default; the file has none)")
    if not 1e-8 < wavelength < 1e-3:
        raise ProfileFormatError(f"{wavelength:g} m is not a wavelength", path,
                                 keyword=wl[0] if wl else "Wavelength")
    seeing_kv, r0_kv = get("Seeing"), get("r0_Value")
    r0_value = None if r0_kv is None else _number(r0_kv[1], r0_kv[0], path)
    if seeing_kv is not None:
        seeing = _number(seeing_kv[1], seeing_kv[0], path)
        if not 0 < seeing < 100:
            raise ProfileFormatError(f"must be > 0 and < 100 arcsec, got {seeing:g}", path,
                                     keyword=seeing_kv[0])
        r0 = P3_SEEING_COEF * wavelength / (seeing * prof.ARCSEC)
        read.append("r0 from Seeing (r0 = 0.976 Wavelength / Seeing, as P3)")
        if r0_value:
            ignored.append(f"{r0_kv[0] if r0_kv else 'r0_Value'}: Seeing takes precedence, "
                           "as in P3")
    elif r0_value is not None and r0_value > 0:
        r0 = r0_value
        read.append("r0 from r0_Value (no Seeing)")
    else:
        raise ProfileFormatError("no Seeing and no r0_Value > 0: r0 unknown", path,
                                 keyword="Seeing")
    if not 0 < r0 < 100:
        raise ProfileFormatError(f"r0 of {r0:g} m is not physical", path,
                                 keyword=seeing_kv[0] if seeing_kv else "r0_Value")
    hk, wk = get("Cn2Heights"), get("Cn2Weights")
    heights = np.array([0.0]) if hk is None else _vector(hk[1], hk[0], path)
    weights = np.array([1.0]) if wk is None else _vector(wk[1], wk[0], path)
    for name, kv in (("Cn2Heights", hk), ("Cn2Weights", wk)):
        if kv is None:
            guessed.append(f"{name}: {'[0.0]' if name == 'Cn2Heights' else '[1.0]'} "
                           "(P3's default; the file has none)")
    hname = hk[0] if hk else "Cn2Heights"
    wname = wk[0] if wk else "Cn2Weights"
    if weights.size != heights.size:
        raise ProfileFormatError(f"{weights.size} weights for {heights.size} Cn2Heights", path,
                                 keyword=wname)
    if (weights < 0).any():
        b = int(np.flatnonzero(weights < 0)[0])
        raise ProfileFormatError(f"entry {b} is negative ({weights[b]:g})", path,
                                 keyword=wname)
    total = float(weights.sum())
    if total <= 0:
        raise ProfileFormatError("weights sum to 0", path, keyword=wname)
    if abs(total - 1) > 1e-3:
        guessed.append(f"{wname} sum to {total:g}, not 1: taken as relative weights (P3 would "
                       "refuse them)")
    if (heights < 0).any():
        b = int(np.flatnonzero(heights < 0)[0])
        raise ProfileFormatError(f"entry {b} is negative ({heights[b]:g} m)", path,
                                 keyword=hname)
    order = np.argsort(heights, kind="stable")
    if (np.diff(heights[order]) == 0).any():
        b = int(order[1:][np.diff(heights[order]) == 0][0])
        raise ProfileFormatError(f"altitude {heights[b]:g} m given twice", path, keyword=hname)
    if not (order == np.arange(order.size)).all():
        guessed.append(f"{hname} not in increasing order: layers sorted by altitude")
    ws = get("WindSpeed")
    wind = None
    if ws is not None:
        wind = _vector(ws[1], ws[0], path)
        if wind.size != heights.size:
            raise ProfileFormatError(f"{wind.size} wind speeds for {heights.size} Cn2Heights",
                                     path, keyword=ws[0])
        wind = wind[order]
    for name, why in (("L0", "the outer scale is part of the system, not of the profile"),
                      ("WindDirection", "directions do not enter the tomographic error")):
        kv = get(name)
        if kv is not None:
            ignored.append(f"{kv[0]} = {kv[1].strip()[:40]}: read, not kept ({why})")
    known = {"wavelength", "seeing", "r0_value", "cn2heights", "cn2weights", "windspeed", "l0",
             "winddirection"}
    extra = [keys[k][0] for k in keys if k not in known]
    if extra:
        ignored.append(f"[atmosphere] keys {', '.join(extra)}: not profile data")
    if others:
        ignored.append(f"sections {', '.join(f'[{s}]' for s in others)}: not profile data")
    j = weights[order] / total * float(prof.cn2dh_total_from_r0(r0, wavelength))
    return {"heights": heights[order], "cn2dh": j, "wind": wind}, read, guessed, ignored


def read_tiptop_ini(path: Path, limits: ReadLimits = DEFAULT_READ_LIMITS) -> _Raw:
    """One ``.ini`` file, or every ``*.ini`` file of a folder (see the module docstring)."""
    files = [path]
    if path.is_dir():
        files = sorted(f for f in path.iterdir() if f.is_file() and f.suffix.lower() == ".ini")
        if not files:
            raise ProfileFormatError("folder holds no *.ini file", path)
        if len(files) > MAX_INI_FILES:
            raise ProfileFormatError(f"more than {MAX_INI_FILES} *.ini files", path)
        limits.check_profiles(len(files), 1, path)
    read: list[str] = []
    guessed: list[str] = []
    ignored: list[str] = []
    rows: list[dict[str, Any]] = []
    for f in files:
        one, r, g, i = _read_one(f)
        limits.check_layers(one["heights"].size, f, keyword="Cn2Heights")
        limits.check_profiles(len(files), one["heights"].size, path)
        if rows and (one["heights"].shape != rows[0]["heights"].shape
                     or not np.allclose(one["heights"], rows[0]["heights"], rtol=0,
                                        atol=1e-6)):
            raise ProfileFormatError(f"Cn2Heights differ from those of {files[0].name}", f,
                                     keyword="Cn2Heights")
        rows.append(one)
        for mine, theirs in ((read, r), (guessed, g), (ignored, i)):
            prefix = f"{f.name}: " if path.is_dir() else ""
            mine.extend(prefix + t for t in theirs)
    heights = rows[0]["heights"]
    j = np.vstack([r["cn2dh"] for r in rows])
    winds = [r["wind"] for r in rows]
    wind = None
    if any(w is not None for w in winds):
        wind = np.vstack([np.full(heights.size, np.nan) if w is None else w for w in winds])
    ids = [f.stem for f in files]
    meta = pd.DataFrame({"id": ids, "time": [""] * len(files), "night": [""] * len(files),
                         "source": [f.name for f in files]})
    return _Raw(heights, j, meta, np.ones(len(files), dtype=np.int64),
                [f"Cn2Weights[{b}]" for b in range(heights.size)], wind,
                read=read, guessed=guessed, ignored=ignored)


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def write_tiptop_ini(ps: ProfileSet, path: Path, outer_scale_m: float = 25.0) -> list[Path]:
    """One ``[atmosphere]`` file per profile: ``path`` itself for one profile (unless it is a
    folder), else ``<folder>/<id>.ini`` (characters other than letters, digits, ``._-`` in ids
    become ``_``)."""
    ids = [str(i) for i in ps.ids]
    if path.is_dir() or str(path).endswith(("/", "\\")):
        names = [_UNSAFE.sub("_", i) or "profile" for i in ids]
        if len(set(names)) != len(names):
            raise ValueError("path: two profile ids give the same file name")
        targets = [path / f"{n}.ini" for n in names]
    elif len(ps) == 1:
        targets = [path]
    else:
        raise ValueError(f"path: {len(ps)} profiles need a folder (one .ini file per profile), "
                         f"got the file {path}")
    texts = []
    for i, target in enumerate(targets):
        wind = None
        if ps.wind_speed_m_s is not None and np.isfinite(ps.wind_speed_m_s[i]).all():
            wind = ps.wind_speed_m_s[i]
        texts.append((target, format_p3_ini(heights_m=ps.heights_m, cn2dh=ps.cn2dh[i],
                                            wind_speed_m_s=wind, outer_scale_m=outer_scale_m,
                                            name=" ".join(ids[i].split()))))
    for target, text in texts:
        with atomic_open(target) as fh:
            fh.write(text.encode("utf-8"))
    return targets
