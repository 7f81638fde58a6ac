"""TipTop / P3 parameter files: the ``[atmosphere]`` section, one profile per file.

Keys read as P3 reads them (``p3/aoSystem/aoSystem.py``): ``Wavelength`` (default 500e-9 m),
``Seeing`` (arcsec at zenith, r0 = 0.976 lambda / seeing) or, without it, ``r0_Value`` (m at
``Wavelength``), ``Cn2Weights`` (relative weights; P3 wants them to sum to 1, any positive sum is
taken here and said in the report), ``Cn2Heights`` (m above the telescope, zenith), ``WindSpeed``
(m/s). ``L0`` and ``WindDirection`` are read and not kept (the outer scale belongs to the
system; directions do not enter the tomographic error); other sections are not read. Values are
Python literals (numbers, lists of numbers); expressions are not evaluated.

A folder of ``*.ini`` files is a profile set: one profile per file, its id the file name without
``.ini``, every file on the altitudes of the first. :func:`read_tiptop_system` reads the AO
system a complete parameter file states. Writing them:
:mod:`tomoscope.atmosphere.formats.tiptop_ini_write`.
"""

from __future__ import annotations

import ast
import configparser
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.export_sim import P3_SEEING_COEF
from tomoscope.atmosphere.formats.common import (
    DEFAULT_READ_LIMITS,
    ProfileFormatError,
    ReadLimits,
    _Raw,
)
from tomoscope.atmosphere.formats.text import _read_text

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


def _config(path: Path) -> configparser.ConfigParser:
    """The whole file, parsed (keys keep their case; no interpolation)."""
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
    return cp


def _keys(cp: configparser.ConfigParser, section: str, path: Path
          ) -> dict[str, tuple[str, str]] | None:
    """``lower-case key -> (key as written, value)`` of a section (any case), None if absent."""
    names = {s.lower(): s for s in cp.sections()}
    if section.lower() not in names:
        return None
    keys: dict[str, tuple[str, str]] = {}
    for k, v in cp[names[section.lower()]].items():
        low = k.lower()
        if low in keys:
            raise ProfileFormatError("given twice", path, keyword=k)
        keys[low] = (k, v)
    return keys


def _section(path: Path) -> tuple[dict[str, tuple[str, str]], list[str]]:
    cp = _config(path)
    keys = _keys(cp, "atmosphere", path)
    if keys is None:
        raise ProfileFormatError(f"no [atmosphere] section (sections: "
                                 f"{', '.join(cp.sections()) or 'none'})", path,
                                 keyword="[atmosphere]")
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


@dataclass
class IniSystem:
    """The AO system an ini file states, as overrides of the reference system.

    ``values`` are fields of the system (``telescope_diameter_m``, ``n_lgs``...), ``sources`` the
    ``[section] Key`` each was taken from, ``taken`` and ``ignored`` one line each, for the
    report: what the Fourier model of the tomographic error represents is taken, the rest
    (obscuration, the LO loop, temporal and detector terms, DMs above the ground) is named.
    """

    values: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    taken: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)


# Sections whose keys do not enter the tomographic error at all (named once in the report).
_OTHER_SECTIONS = {"sources_lo": "the low-order loop", "sensor_lo": "the low-order loop",
                   "sensor_science": "the science detector", "rtc": "the temporal terms"}
# Keys of the sections read that the model has no place for, and why.
_NOT_MODELLED = {
    ("telescope", "obscurationratio"): "the model's pupil has no central obscuration",
    ("atmosphere", "winddirection"): "directions do not enter the tomographic error",
    ("sources_ho", "azimuth"): None,  # checked: the model spaces the stars evenly
    ("dm", "dmheights"): None,  # checked: the model's one DM is at the ground
}


def _optional_vector(kv: tuple[str, str], path: Path) -> np.ndarray | None:
    """A list of numbers, or None for ``None`` / ``[None]`` (TipTop's "compute it")."""
    v = _literal(kv[1], kv[0], path)
    if v is None or (isinstance(v, list | tuple) and v and all(x is None for x in v)):
        return None
    return _vector(kv[1], kv[0], path)


RAD2ARCSEC = 180 / math.pi * 3600


def _p3_photon_noise(cp: configparser.ConfigParser, key: Any, path: Path,
                     lam_wfs: float | None, out: IniSystem) -> tuple[float, str] | None:
    """The WFS noise (rad² at the sensing wavelength) P3 computes from ``[sensor_HO]``'s photons,
    where it does not depend on the seeing: a centre of gravity (``Algorithm`` 'cog' or 'tcog')
    without read-out noise, on pixels at least as wide as the spot (P3's N_T = N_D = 1), where
    P3's noise is ExcessNoiseFactor · π² / (2 ln 2 NumberPhotons) (Thomas et al. 2006). None
    otherwise (P3's noise then depends on the seeing and the detector: not taken)."""
    nph_kv = key("sensor_HO", "NumberPhotons")
    ps_kv = key("sensor_HO", "PixelScale")
    if nph_kv is None or ps_kv is None or lam_wfs is None:
        return None
    algo_kv = key("sensor_HO", "Algorithm")
    algo = "wcog" if algo_kv is None else _literal(algo_kv[1], algo_kv[0], path)
    ron_kv = key("sensor_HO", "SigmaRON")
    ron = 0.0 if ron_kv is None else _number(ron_kv[1], ron_kv[0], path)
    ex_kv = key("sensor_HO", "ExcessNoiseFactor")
    excess = 1.0 if ex_kv is None else _number(ex_kv[1], ex_kv[0], path)
    if algo not in ("cog", "tcog") or ron != 0:
        return None
    nph = _vector(nph_kv[1], nph_kv[0], path)
    if (nph <= 0).any():
        return None
    pixel = _number(ps_kv[1], ps_kv[0], path) / 1e3  # mas -> arcsec
    size_kv = key("sensor_HO", "SizeLenslets")
    diameter = key("telescope", "TelescopeDiameter")
    lenslets = key("sensor_HO", "NumberLenslets")
    if size_kv is not None:
        dsub = float(_vector(size_kv[1], size_kv[0], path)[0])
    elif diameter is not None and lenslets is not None:
        dsub = (_number(diameter[1], diameter[0], path)
                / float(_vector(lenslets[1], lenslets[0], path)[0]))
    else:
        return None
    spot_kv = key("sensor_HO", "SpotFWHM")
    spot = 0.0
    if spot_kv is not None:
        v = _literal(spot_kv[1], spot_kv[0], path)
        flat = np.ravel(np.asarray(v, dtype=float)) if v is not None else np.zeros(1)
        spot = float(np.max(flat[:2])) / 1e3 if flat.size else 0.0
    one, _, _, _ = _read_one(path)
    r0 = float(prof.r0_from_cn2dh(one["cn2dh"]))  # 500 nm, zenith
    zen_kv = key("telescope", "ZenithAngle")
    zenith = 0.0 if zen_kv is None else _number(zen_kv[1], zen_kv[0], path)
    # the spot along the line of sight at the sensing wavelength, tip-tilt removed (P3's
    # 0.98 λ / r0 / √2), and the diffraction of a subaperture, both in pixels
    r0_wfs = r0 * math.cos(math.radians(zenith)) ** 0.6 * (lam_wfs / 500e-9) ** 1.2
    n_t = math.hypot(spot, 0.98 * RAD2ARCSEC * lam_wfs / r0_wfs / math.sqrt(2)) / pixel
    n_d = RAD2ARCSEC * lam_wfs / dsub / pixel
    if n_t > 1 or n_d > 1:
        return None
    if nph.size > 1 and not np.allclose(nph, nph[0], rtol=1e-9, atol=0):
        out.ignored.append(f"[sensor_HO] {nph_kv[0]}: one value per star; the mean noise taken")
    noise = float(np.mean(excess * math.pi**2 / (2 * math.log(2) * nph)))
    return noise, (f"P3's photon noise of a centre of gravity, ExcessNoiseFactor × π²/(2 ln2 "
                   f"NumberPhotons), rad² at {lam_wfs * 1e9:g} nm")


def read_tiptop_system(path: Path) -> IniSystem:
    """The system of one TipTop/P3 parameter file (see :class:`IniSystem`).

    As P3 reads them: ``[telescope] TelescopeDiameter`` (m) and ``ZenithAngle`` (degrees);
    ``[atmosphere] L0`` (m); ``[sources_science] Wavelength`` (m, the first if several);
    ``[sources_HO] Zenith`` (arcsec from the axis: one entry per guide star, the asterism
    diameter twice the radius), ``Wavelength`` and ``Height`` (m, 0 for natural guide stars);
    ``[sensor_HO] SizeLenslets`` (m, else TelescopeDiameter / NumberLenslets) and
    ``NoiseVariance`` (rad² at the science wavelength, P3's convention; ``[None]``, TipTop's
    "compute it from the photons", leaves the reference noise); ``[DM] DmPitchs`` (m).
    """
    cp = _config(path)
    out = IniSystem()

    def key(section: str, name: str) -> tuple[str, str] | None:
        keys = _keys(cp, section, path)
        return None if keys is None else keys.get(name.lower())

    def take(field_name: str, value: Any, section: str, kv: tuple[str, str], how: str = ""
             ) -> None:
        out.values[field_name] = value
        out.sources[field_name] = f"[{section}] {kv[0]}"
        shown = "NGS" if value is None else f"{value:g}" if isinstance(value, float) else value
        out.taken.append(f"{field_name} = {shown} from [{section}] {kv[0]}{how}")

    def first(kv: tuple[str, str], section: str, what: str) -> float:
        v = _vector(kv[1], kv[0], path)
        if v.size > 1 and not np.allclose(v, v[0], rtol=1e-9, atol=0):
            out.ignored.append(f"[{section}] {kv[0]}: {v.size} values, the first taken ({what})")
        return float(v[0])

    if (kv := key("telescope", "TelescopeDiameter")) is not None:
        take("telescope_diameter_m", _number(kv[1], kv[0], path), "telescope", kv)
    if (kv := key("telescope", "ZenithAngle")) is not None:
        take("zenith_deg", _number(kv[1], kv[0], path), "telescope", kv)
    if (kv := key("atmosphere", "L0")) is not None:
        take("outer_scale_m", _number(kv[1], kv[0], path), "atmosphere", kv)
    lam_sci = 500e-9
    if (kv := key("sources_science", "Wavelength")) is not None:
        lam_sci = first(kv, "sources_science", "errors are given at one wavelength")
        take("wavelength_m", lam_sci, "sources_science", kv)
    for name in ("Zenith", "Azimuth"):
        kv = key("sources_science", name)
        if kv is not None and np.any(_vector(kv[1], kv[0], path) != 0):
            out.ignored.append(f"[sources_science] {kv[0]}: off-axis science directions; "
                               "the error is the on-axis one")
    if (kv := key("sources_HO", "Zenith")) is not None:
        zen = _vector(kv[1], kv[0], path)
        if (zen < 0).any():
            raise ProfileFormatError("a zenith distance is negative", path, keyword=kv[0])
        take("n_lgs", int(zen.size), "sources_HO", kv, " (one guide star per entry)")
        radius = float(zen.mean())
        if not np.allclose(zen, radius, rtol=1e-6, atol=1e-9):
            out.ignored.append(f"[sources_HO] {kv[0]}: the stars are at different distances "
                               f"from the axis; their mean, {radius:g} arcsec, taken")
        take("asterism_diameter_arcmin", 2 * radius / 60.0, "sources_HO", kv,
             " (twice the radius, arcsec to arcmin)")
        az = key("sources_HO", "Azimuth")
        if az is not None and zen.size > 1:
            a = np.sort(np.mod(_vector(az[1], az[0], path), 360.0))
            steps = np.diff(np.append(a, a[0] + 360.0))
            if a.size != zen.size or not np.allclose(steps, 360.0 / zen.size, atol=1e-6):
                out.ignored.append(f"[sources_HO] {az[0]}: not evenly spaced; the model places "
                                   "the stars evenly on the circle")
    lam_wfs = None
    if (kv := key("sources_HO", "Wavelength")) is not None:
        lam_wfs = first(kv, "sources_HO", "one sensing wavelength")
    if (kv := key("sources_HO", "Height")) is not None:
        height = _number(kv[1], kv[0], path)
        take("lgs_altitude_m", None if height == 0 else height, "sources_HO", kv,
             " (0: natural guide stars)" if height == 0 else "")
    if (kv := key("sensor_HO", "SizeLenslets")) is not None:
        take("subaperture_m", first(kv, "sensor_HO", "one subaperture size"), "sensor_HO", kv)
    elif (kv := key("sensor_HO", "NumberLenslets")) is not None:
        diameter = out.values.get("telescope_diameter_m")
        if diameter is not None:
            n = first(kv, "sensor_HO", "one lenslet array")
            if n >= 1:
                take("subaperture_m", float(diameter) / n, "sensor_HO", kv,
                     " (TelescopeDiameter / NumberLenslets)")
    if (kv := key("sensor_HO", "NoiseVariance")) is not None:
        nv = _optional_vector(kv, path)
        if nv is None:
            photon = _p3_photon_noise(cp, key, path, lam_wfs, out)
            if photon is None:
                out.ignored.append(f"[sensor_HO] {kv[0]} = None: TipTop computes the noise from "
                                   "the photons, the detector and the seeing; the reference "
                                   "noise is used")
            else:
                noise, how = photon
                lam = lam_wfs if lam_wfs is not None else 500e-9
                take("noise_rad2", noise, "sensor_HO", key("sensor_HO", "NumberPhotons")
                     or kv, f" ({how})")
                wl = key("sources_HO", "Wavelength") or ("Wavelength", repr(lam))
                take("noise_wavelength_m", lam, "sources_HO", wl)
        else:
            if (nv < 0).any():
                raise ProfileFormatError("a noise variance is negative", path, keyword=kv[0])
            if nv.size > 1 and not np.allclose(nv, nv[0], rtol=1e-9, atol=0):
                out.ignored.append(f"[sensor_HO] {kv[0]}: one value per star; their mean taken")
            # P3 takes NoiseVariance in rad² at the science wavelength: kept as the same
            # variance stated at the sensing wavelength (the model scales it back as λ⁻²)
            lam = lam_wfs if lam_wfs is not None else lam_sci
            take("noise_rad2", float(nv.mean()) * (lam_sci / lam) ** 2, "sensor_HO", kv,
                 f" (rad² at {lam_sci * 1e9:g} nm, stated at {lam * 1e9:g} nm)")
            wl = key("sources_HO", "Wavelength") or ("Wavelength", repr(lam))
            take("noise_wavelength_m", lam, "sources_HO" if lam_wfs else "sources_science", wl)
    elif key("sensor_HO", "NumberPhotons") is not None:
        photon = _p3_photon_noise(cp, key, path, lam_wfs, out)
        kv = key("sensor_HO", "NumberPhotons")
        assert kv is not None
        if photon is None:
            out.ignored.append(f"[sensor_HO] {kv[0]}: TipTop computes the noise from the photons, "
                               "the detector and the seeing; the reference noise is used")
        else:
            lam = lam_wfs if lam_wfs is not None else 500e-9
            take("noise_rad2", photon[0], "sensor_HO", kv, f" ({photon[1]})")
            wl = key("sources_HO", "Wavelength") or ("Wavelength", repr(lam))
            take("noise_wavelength_m", lam, "sources_HO", wl)
    if (kv := key("DM", "DmPitchs")) is not None:
        take("dm_pitch_m", first(kv, "DM", "one DM at the ground"), "DM", kv)
    if (kv := key("DM", "DmHeights")) is not None:
        dh = _vector(kv[1], kv[0], path)
        if np.any(dh != 0):
            out.ignored.append(f"[DM] {kv[0]} = {kv[1].strip()[:40]}: the model's one DM is at "
                               "the ground")
    for (section, name), why in _NOT_MODELLED.items():
        kv = key(section, name)
        if why is not None and kv is not None:
            v = _literal(kv[1], kv[0], path)
            if v not in (0, 0.0, [0], [0.0]) and not (
                    isinstance(v, list | tuple) and all(x == 0 for x in v)):
                out.ignored.append(f"[{section}] {kv[0]} = {kv[1].strip()[:40]}: {why}")
    present = {s.lower(): s for s in cp.sections()}
    for low, what in _OTHER_SECTIONS.items():
        if low in present:
            out.ignored.append(f"[{present[low]}]: {what}, not in the tomographic error")
    return out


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
