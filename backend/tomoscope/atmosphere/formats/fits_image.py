"""Profile sets as FITS images, the layout ESO and instrument consortia pass around.

ESO-258292's ``cn2_eso_258292_2.fits`` is an 11 x 35 primary image: row 0 the 35 altitudes in m,
rows 1-5 the median and Q1-Q4 profiles as fractions in percent, rows 6-10 their wind speeds, r0
per profile in the header (``R0MEDIAN``, ``R0Q1`` ...). Other files are 6 x 35 with the altitudes
in km in row 0 and Cn2dh per layer in the further rows, their meaning in header keywords.

What the reader decides, and how (each said in the import report, each overridable):

- the altitudes: row 0 if strictly increasing, else column 0 (a transposed image);
- their unit: from the header (``ALTUNIT``/``HUNIT`` = 'm' or 'km', or a card describing the
  altitude vector, e.g. ``1STVEC = 'altitude in km (zenith)'``), otherwise from the values: a
  highest altitude of at most :data:`KM_MAX` is km; a header saying km over altitudes above
  1000 is an error (1000 km is above any turbulence);
- the kind of values: Cn2dh when every value is below :data:`CN2DH_MAX` m^(1/3), percent when
  a row sums to 100, fractions when it sums to 1 (each within :data:`SUM_TOLERANCE`);
- which rows are profiles: the rows after the altitudes of the first row's kind; when the
  image has as many further rows as profiles, holding values in 0-200, they are the profiles'
  wind speeds in m/s; other rows are reported as not read;
- r0 (500 nm, zenith) of fractions and percent: header keywords ``R0<name>`` (one per profile,
  in card order; their names become the profile ids), a single ``R0``, or seeing keywords
  ``<name>SEE`` (r0 = 0.98 lambda / seeing), else an error asking for it.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.formats.common import ProfileFormatError, _Raw
from tomoscope.atmosphere.formats.fits_safety import HduInfo, open_fits, safe_header

MAX_IMAGE_VALUES = 2**23
"""Largest profile image read (8 388 608 values, 64 MiB as float64): checked from the header."""
VALUE_KINDS = ("fractions", "percent", "cn2dh")
ALTITUDE_UNITS = ("m", "km")
CN2DH_MAX = 1e-6
"""m^(1/3): a layer stronger than this would make r0 below a millimetre; larger values are
relative weights (or not profiles at all)."""
SUM_TOLERANCE = 0.05
"""Relative tolerance on a row sum of 100 (percent) or 1 (fractions)."""
KM_MAX = 100.0
"""Altitudes whose highest value is at most this, with no unit in the header, are km."""
WIND_MAX = 200.0
_SEEING_COEF = 0.98  # tomoscope's seeing = 0.98 lambda / r0 (atmosphere.profile.seeing_arcsec)
_UNIT_KEYS = ("ALTUNIT", "ALTUNITS", "HUNIT", "HGTUNIT", "HEIGHTU", "ALT_UNIT", "H_UNIT")
_ORDINAL = {1: "1ST", 2: "2ND", 3: "3RD"}


@dataclass(frozen=True)
class ImageOptions:
    """Overrides of what the image reader would detect (None: detect).

    altitude_row / altitude_column : 0-based row (or column) of the image holding the altitudes.
    altitude_unit : ``m`` or ``km``.
    values : ``fractions``, ``percent`` or ``cn2dh``.
    r0_m : r0 at 500 nm, zenith: one value for every profile or one per profile; with Cn2dh
        values the profiles are rescaled to it.
    """

    altitude_row: int | None = None
    altitude_column: int | None = None
    altitude_unit: str | None = None
    values: str | None = None
    r0_m: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.altitude_row is not None and self.altitude_column is not None:
            raise ValueError("altitude_row, altitude_column: give one or the other")
        for name in ("altitude_row", "altitude_column"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 0):
                raise ValueError(f"{name}: must be an integer >= 0, got {v!r}")
        if self.altitude_unit is not None and self.altitude_unit not in ALTITUDE_UNITS:
            raise ValueError(f"altitude_unit: must be one of {', '.join(ALTITUDE_UNITS)}, "
                             f"got {self.altitude_unit!r}")
        if self.values is not None and self.values not in VALUE_KINDS:
            raise ValueError(f"values: must be one of {', '.join(VALUE_KINDS)}, "
                             f"got {self.values!r}")
        if self.r0_m is not None:
            if not self.r0_m or not all(math.isfinite(v) and 0 < v < 100 for v in self.r0_m):
                raise ValueError(f"r0_m: values must be finite, > 0 and < 100 m, "
                                 f"got {list(self.r0_m)}")

    @property
    def given(self) -> bool:
        return any(v is not None for v in (self.altitude_row, self.altitude_column,
                                           self.altitude_unit, self.values, self.r0_m))


def _pick_hdu(infos: list[HduInfo], path: Path) -> int:
    images = [i for i in infos if i.xtension in ("PRIMARY", "IMAGE")]
    for i in images:
        if sum(1 for n in i.shape if n > 1) == 2:
            return i.index
    for i in images:
        big = [n for n in i.shape if n > 1]
        if len(big) > 2:
            raise ProfileFormatError(
                f"a {len(big)}-dimensional image ({' x '.join(map(str, i.shape))}): a profile "
                "image has 2 (altitudes and profiles)", path, hdu=i.index, keyword="NAXIS")
        if len(big) == 1:
            raise ProfileFormatError(
                f"a 1-dimensional image of {big[0]} values: a profile image needs a row of "
                "altitudes and at least one profile row (2 dimensions)", path, hdu=i.index,
                keyword="NAXIS")
    raise ProfileFormatError("no 2-dimensional image HDU and no binary table", path)


def _first_problem(a: NDArray[np.float64]) -> str | None:
    """Why ``a`` is not a vector of altitudes (finite, >= 0, strictly increasing), or None."""
    for k in range(a.size):
        if not np.isfinite(a[k]):
            return f"entry {k} is {a[k]}"
        if a[k] < 0:
            return f"entry {k} is negative ({a[k]:g})"
        if k and a[k] <= a[k - 1]:
            return f"entry {k} ({a[k]:g}) does not exceed entry {k - 1} ({a[k - 1]:g})"
    return None


def _header_unit(header: dict[str, Any], alt_index: int) -> tuple[str | None, str | None]:
    """Altitude unit stated in the header and the keyword saying it."""
    for key in _UNIT_KEYS:
        if key in header:
            v = str(header[key]).strip().lower()
            if v in ("m", "km", "meter", "meters", "metre", "metres", "kilometer", "kilometers"):
                return ("km" if v.startswith("k") else "m"), key
    n = alt_index + 1
    ordinal = _ORDINAL.get(n, f"{n}TH")
    candidates = [f"{ordinal}VEC", f"ROW{alt_index}", f"ROW{n}"]
    described = [k for k in candidates if k in header]
    described += [k for k in header if isinstance(header[k], str) and k not in described
                  and re.search(r"altitude|height", str(header[k]), re.I)]
    for key in described:
        text = str(header[key]).lower()
        if not re.search(r"altitude|height|alt\b", text):
            continue
        if re.search(r"\bkm\b|kilomet", text):
            return "km", key
        if re.search(r"\[m\]|\(m\)|\bin m\b|\bmet(er|re)s?\b|\bm\b", text):
            return "m", key
    return None, None


def _kind(row: NDArray[np.float64]) -> tuple[str, float]:
    f = row[np.isfinite(row)]
    if f.size == 0:
        return "nan", math.nan
    s = float(f.sum())
    if (f < 0).any():
        return "other", s
    if s == 0:
        return "nan", s
    if f.max() <= CN2DH_MAX:
        return "cn2dh", s
    if abs(s - 100.0) <= 100.0 * SUM_TOLERANCE:
        return "percent", s
    if abs(s - 1.0) <= SUM_TOLERANCE:
        return "fractions", s
    return "other", s


_KIND_TEXT = {
    "cn2dh": f"Cn2dh in m^(1/3) (every value below {CN2DH_MAX:g})",
    "percent": "fractions in percent (each row sums to 100)",
    "fractions": "fractions (each row sums to 1)",
}


def _wind_like(row: NDArray[np.float64]) -> bool:
    f = row[np.isfinite(row)]
    return bool(f.size and (f >= 0).all() and (f <= WIND_MAX).all())


def _float_key(header: dict[str, Any], key: str, path: Path, hdu: int) -> float:
    try:
        v = float(str(header[key]).strip())
    except ValueError:
        raise ProfileFormatError(f"{header[key]!r} is not a number", path, hdu=hdu,
                                 keyword=key) from None
    if not (math.isfinite(v) and 0 < v < 100):
        raise ProfileFormatError(f"{v:g} is not a value in (0, 100)", path, hdu=hdu,
                                 keyword=key)
    return v


def _spans(idx: list[int]) -> str:
    if not idx:
        return ""
    if len(idx) == 1:
        return f"{idx[0]}"
    if idx == list(range(idx[0], idx[-1] + 1)):
        return f"{idx[0]}-{idx[-1]}"
    return ", ".join(map(str, idx))


def _compare_header(header: dict[str, Any], j: NDArray[np.float64], r0_keys: list[str],
                    see_keys: list[str], n_prof: int, path: Path, hdu: int, read: list[str],
                    ignored: list[str]) -> None:
    """Cn2dh values fix r0 themselves: header r0 or seeing keywords are checked against them."""
    with np.errstate(invalid="ignore", divide="ignore"):
        r0 = prof.r0_from_cn2dh(np.nan_to_num(j))
    for keys, what, ours in ((r0_keys, "r0", r0), (see_keys, "seeing",
                                                   prof.seeing_arcsec(r0))):
        if not keys:
            continue
        if len(keys) != n_prof:
            ignored.append(f"header keywords {', '.join(keys)}: not one per profile, not used")
            continue
        try:
            theirs = np.array([float(str(header[k]).strip()) for k in keys])
        except ValueError:
            ignored.append(f"header keywords {', '.join(keys)}: not numbers, not used")
            continue
        with np.errstate(invalid="ignore", divide="ignore"):
            d = float(np.nanmax(np.abs(theirs / ours - 1)))
        if d <= 0.02:
            read.append(f"header {what} keywords {', '.join(keys)} agree with the {what} of the "
                        f"Cn2dh values (within {d:.1%})")
        else:
            ignored.append(f"header {what} keywords {', '.join(keys)} differ from the {what} of "
                           f"the Cn2dh values by up to {d:.0%}: the values are used")


def read_fits_image(path: Path, options: ImageOptions | None = None) -> _Raw:
    """Profiles of the first 2-dimensional image HDU of a FITS file (see the module docstring)."""
    opt = options or ImageOptions()
    notes: list[str] = []
    with open_fits(path, notes) as (hdul, infos):
        index = _pick_hdu(infos, path)
        info = infos[index]
        n_values = math.prod(info.shape)
        if n_values > MAX_IMAGE_VALUES:
            raise ProfileFormatError(
                f"image of {' x '.join(map(str, reversed(info.shape)))} values (rows x columns) "
                f"is larger than the {MAX_IMAGE_VALUES} values a profile image may hold", path,
                hdu=index, keyword=f"NAXIS{int(np.argmax(info.shape)) + 1}")
        big = [n for n in reversed(info.shape) if n > 1]
        bad_cards: list[str] = []
        header = safe_header(hdul[index].header, bad_cards)
        data = np.asarray(hdul[index].data, dtype=float).reshape(big)
    raw = _from_image(data, header, path, index, opt)
    raw.ignored.extend(bad_cards)
    raw.read.insert(0, f"HDU {index}: image of {big[0]} rows x {big[1]} columns")
    raw.ignored.extend(n for n in notes if n.startswith("content after"))
    raw.read.extend(n for n in notes if not n.startswith("content after"))
    return raw


def _from_image(data: NDArray[np.float64], header: dict[str, Any], path: Path, hdu: int,
                opt: ImageOptions) -> _Raw:
    read: list[str] = []
    guessed: list[str] = []
    ignored: list[str] = []
    word = "row"
    if opt.altitude_column is not None:
        if opt.altitude_column >= data.shape[1]:
            raise ProfileFormatError(f"altitude column {opt.altitude_column} does not exist: "
                                     f"the image has {data.shape[1]} columns", path, hdu=hdu)
        data, word, alt = data.T, "column", opt.altitude_column
        read.append(f"altitudes: column {alt} (given)")
    elif opt.altitude_row is not None:
        alt = opt.altitude_row
        if alt >= data.shape[0]:
            raise ProfileFormatError(f"altitude row {alt} does not exist: the image has "
                                     f"{data.shape[0]} rows (0-{data.shape[0] - 1})", path,
                                     hdu=hdu)
        read.append(f"altitudes: row {alt} (given)")
    else:
        alt = 0
        row_problem = _first_problem(data[0])
        if row_problem is None:
            guessed.append("altitudes: row 0 (strictly increasing)")
        elif _first_problem(data[:, 0]) is None:
            data, word = data.T, "column"
            guessed.append(f"altitudes: column 0 (strictly increasing; row 0 is not: "
                           f"{row_problem})")
        else:
            raise ProfileFormatError(
                f"neither row 0 nor column 0 holds altitudes (finite, >= 0, strictly "
                f"increasing): in row 0 {row_problem}; give the altitude row or column",
                path, 0, hdu=hdu)
    a = data[alt]
    problem = _first_problem(a)
    if problem is not None:
        raise ProfileFormatError(f"not altitudes (finite, >= 0, strictly increasing): "
                                 f"{problem}", path, alt if word == "row" else None,
                                 None if word == "row" else str(alt), hdu=hdu)
    # --- unit
    hmax = float(a.max())
    stated, key = _header_unit(header, alt)
    if opt.altitude_unit is not None:
        unit = opt.altitude_unit
        if unit == "km" and hmax > 1000:
            raise ProfileFormatError(f"altitude unit km given, but the altitudes reach {hmax:g}: "
                                     "that many km is above any turbulence", path, hdu=hdu)
        read.append(f"altitude unit: {unit} (given)")
        if stated and stated != unit:
            ignored.append(f"header keyword {key} says {stated}: overridden")
    elif stated is not None:
        if stated == "km" and hmax > 1000:
            raise ProfileFormatError(
                f"says the altitudes are in km, but they reach {hmax:g}: that many km is above "
                "any turbulence; if they are metres, give the altitude unit m", path, hdu=hdu,
                keyword=key)
        unit = stated
        read.append(f"altitude unit: {unit} (header keyword {key})")
        if stated == "m" and hmax <= KM_MAX:
            guessed.append(f"header keyword {key} says m, though the highest altitude is "
                           f"only {hmax:g} m: kept as m")
    else:
        unit = "km" if hmax <= KM_MAX else "m"
        guessed.append(f"altitude unit: {unit}, from the values (the header does not say; the "
                       f"highest altitude is {hmax:g}, and at most {KM_MAX:g} is taken as km)")
    heights = a * (1000.0 if unit == "km" else 1.0)
    # --- which rows are profiles, which winds
    others = [r for r in range(data.shape[0]) if r != alt]
    if not others:
        raise ProfileFormatError(f"only the altitude {word}: no profile {word}s", path,
                                 hdu=hdu)
    kinds = [_kind(data[r]) for r in others]
    first = next(((r, k, s) for r, (k, s) in zip(others, kinds, strict=True) if k != "nan"),
                 None)
    if opt.values is not None:
        main = opt.values
        read.append(f"values: {main} (given)")
    elif first is None:
        raise ProfileFormatError(f"every {word} but the altitudes is NaN or zero", path,
                                 hdu=hdu)
    elif first[1] == "other":
        raise ProfileFormatError(
            f"values are neither Cn2dh (every value below {CN2DH_MAX:g}), percent (summing to "
            f"100) nor fractions (summing to 1): they sum to {first[2]:g}; give the kind of "
            "values", path, first[0] if word == "row" else None,
            None if word == "row" else str(first[0]), hdu=hdu)
    else:
        main = first[1]
    target = {"percent": 100.0, "fractions": 1.0}.get(main)

    def like(k: str, s: float, r: int) -> bool:
        if k == main or k == "nan":
            return True
        if opt.values is not None and k != "other":
            return True
        # a row of weights with NaN bins sums to less than 100 (or 1)
        return (k == "other" and target is not None and bool(np.isnan(data[r]).any())
                and 0 <= s <= target * (1 + SUM_TOLERANCE)
                and bool((data[r][np.isfinite(data[r])] >= 0).all()))

    flags = [like(k, s, r) for r, (k, s) in zip(others, kinds, strict=True)]
    p_max = next((i for i, f in enumerate(flags) if not f), len(flags))
    n = len(others)
    wind_rows: list[int] = []
    if p_max == n:
        n_prof = n
    elif (n % 2 == 0 and p_max >= n // 2
          and all(_wind_like(data[r]) or np.isnan(data[r]).all() for r in others[n // 2:])):
        n_prof = n // 2
        wind_rows = others[n_prof:]
    else:
        n_prof = p_max
    prof_rows = others[:n_prof]
    if not prof_rows:
        raise ProfileFormatError(f"no profile {word}s", path, hdu=hdu)
    if opt.values is None:
        guessed.append(f"values: {_KIND_TEXT[main]}, from {word}s {_spans(prof_rows)}")
    read.append(f"profiles: {word}s {_spans(prof_rows)}")
    if wind_rows:
        read.append(f"wind speeds (m/s): {word}s {_spans(wind_rows)}, one per profile in order")
    rest = [r for r in others if r not in prof_rows and r not in wind_rows]
    for r in rest[:10]:
        k, s = _kind(data[r])
        what = ("NaN" if k == "nan" else f"{k}" if k != "other" else
                f"sum {s:g}, not {main}")
        ignored.append(f"{word} {r}: {what}; not a profile of the kind of {word} "
                       f"{prof_rows[0]} ({main}) nor one wind {word} per profile")
    if len(rest) > 10:
        ignored.append(f"{len(rest) - 10} further {word}s ({_spans(rest[10:])}): likewise")
    w = data[prof_rows]
    # --- ids and r0
    cards = list(header.keys())
    r0_keys = [k for k in cards if re.fullmatch(r"R0[-_]?[A-Z0-9][A-Z0-9_-]*", k)]
    see_keys = [k for k in cards if re.fullmatch(r"[A-Z0-9_-]+?SEE(ING)?", k)
                and k not in ("SEEING",)]
    if len(r0_keys) == n_prof:
        ids = [re.sub(r"^R0[-_]?", "", k) for k in r0_keys]
        read.append(f"profile ids from header keywords {', '.join(r0_keys)}")
    elif len(see_keys) == n_prof:
        ids = [re.sub(r"SEE(ING)?$", "", k).rstrip("_-") for k in see_keys]
        read.append(f"profile ids from header keywords {', '.join(see_keys)}")
    else:
        ids = [f"{word}{r}" for r in prof_rows]
    r0: NDArray[np.float64] | None = None
    if opt.r0_m is not None:
        if len(opt.r0_m) not in (1, n_prof):
            raise ProfileFormatError(f"{len(opt.r0_m)} r0 values given for {n_prof} profiles "
                                     "(give one, or one per profile)", path, hdu=hdu)
        r0 = np.broadcast_to(np.asarray(opt.r0_m, dtype=float), (n_prof,)).copy()
        read.append("r0: given" + (" (rescaling the Cn2dh)" if main == "cn2dh" else ""))
    elif main != "cn2dh":
        if len(r0_keys) == n_prof:
            r0 = np.array([_float_key(header, k, path, hdu) for k in r0_keys])
            read.append(f"r0 (m, 500 nm, zenith): header keywords {', '.join(r0_keys)}")
        elif "R0" in header:
            r0 = np.full(n_prof, _float_key(header, "R0", path, hdu))
            guessed.append("r0: header keyword R0 taken for every profile")
        elif len(see_keys) == n_prof:
            seeing = np.array([_float_key(header, k, path, hdu) for k in see_keys])
            r0 = _SEEING_COEF * prof.WAVELENGTH_REF_M / (seeing * prof.ARCSEC)
            guessed.append(f"r0 from the seeing keywords {', '.join(see_keys)} "
                           "(r0 = 0.98 x 500 nm / seeing)")
        else:
            raise ProfileFormatError(
                f"values are {main}: each profile needs r0 (header keywords R0<name>, one per "
                f"profile, or r0 given); the header has {len(r0_keys)} R0 keywords for "
                f"{n_prof} profiles", path, hdu=hdu, keyword="R0")
    else:
        _compare_header(header, w, r0_keys, see_keys, n_prof, path, hdu, read, ignored)
    if r0 is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            total = np.nansum(w, axis=1, keepdims=True)
            j = np.where(total > 0, w / np.where(total > 0, total, 1.0), w) \
                * prof.cn2dh_total_from_r0(r0)[:, None]
    else:
        j = w
    wind = data[wind_rows] if wind_rows else None
    meta = pd.DataFrame({"id": ids, "time": [""] * n_prof, "night": [""] * n_prof,
                         "source": [path.name] * n_prof})
    columns = [f"{b} ({h:g} m)" for b, h in enumerate(heights)]
    if word == "column":
        columns = [f"row {b} ({h:g} m)" for b, h in enumerate(heights)]
    return _Raw(heights, j, meta, np.asarray(prof_rows, dtype=np.int64), columns, wind,
                read=read, guessed=guessed, ignored=ignored, hdu=hdu)
