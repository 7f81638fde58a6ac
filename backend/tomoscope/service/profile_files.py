"""A profile file as tomography requests: its profiles, and the AO system it states.

The profiles are read by the importers (:func:`tomoscope.atmosphere.formats.read_profiles`, the code
path of ``tomoscope import``), so every format they read is taken, with their import report.
The system is what the file itself states, where a format has one:

- a TipTop/P3 parameter file (``.ini``): telescope, zenith angle, outer scale, science
  wavelength, guide stars, LGS altitude, subapertures, noise, DM pitch
  (:func:`tomoscope.atmosphere.formats.tiptop_ini.read_tiptop_system`); a folder of them, each
  file's own;
- a FITS profile table as the API's download writes it: the header cards ``TELDIAM``, ``SUBAP``,
  ``DMPITCH``, ``NGUIDE``, ``GSTYPE``/``LGSALT``, ``L0``, ``WFSNOISE``/``NOISEWL``, ``WAVELEN``,
  ``ZENITH``, and the asterism diameters of its errors ``AST<k>``;
- a JSON profile as the API's download writes it: its ``system`` object and the asterism
  diameters of its ``errors``.

Other files (CSV, Stereo-SCIDAR text, FITS images, the tool's own JSON and FITS profile sets)
state no system: the reference system is used. What was taken, and from where, is said in
:attr:`ProfileFile.taken`; what the file states that the model leaves out in
:attr:`ProfileFile.ignored`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.atmosphere.formats import read_profiles
from tomoscope.atmosphere.formats.common import ImportReport, ProfileFormatError
from tomoscope.atmosphere.formats.json_profiles import MAX_JSON_BYTES
from tomoscope.service.models import SystemIn

# FITS header card -> system field (the cards of the API's FITS download)
FITS_CARDS = {
    "TELDIAM": "telescope_diameter_m",
    "SUBAP": "subaperture_m",
    "DMPITCH": "dm_pitch_m",
    "NGUIDE": "n_lgs",
    "L0": "outer_scale_m",
    "WFSNOISE": "noise_rad2",
    "NOISEWL": "noise_wavelength_m",
    "WAVELEN": "wavelength_m",
    "ZENITH": "zenith_deg",
}
_AST_CARD = re.compile(r"^AST(\d+)$")
SYSTEM_FIELDS = tuple(SystemIn.model_fields)
"""The fields a stated system may carry: those of a request's ``system``."""


@dataclass
class ProfileFile:
    """The profiles of a file and the system overrides each is evaluated with.

    ``systems[i]`` holds the overrides of profile ``i`` (field -> value, ``lgs_altitude_m: None``
    meaning natural guide stars); ``sources`` names where each overridden field came from (a
    file's ``[section] Key`` or header card), for error messages; ``asterisms_arcmin`` are the
    diameters the file's own errors were given at (downloads), or None.
    """

    path: Path
    format: str
    ids: list[str]
    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    systems: list[dict[str, Any]]
    sources: dict[str, str] = field(default_factory=dict)
    asterisms_arcmin: list[float] | None = None
    taken: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    report: ImportReport | None = None


def read_profile_file(path: str | Path, format: str | None = None,
                      max_nan_fraction: float = 0.1) -> ProfileFile:
    """The profiles and the stated system of ``path`` (:class:`ProfileFormatError` or
    ``ValueError`` naming the file, row, column or keyword when it cannot be read)."""
    p = Path(path)
    ps, report = read_profiles(p, format, max_nan_fraction=max_nan_fraction)
    ids = [str(i) for i in ps.ids]
    out = ProfileFile(p, report.format, ids, np.asarray(ps.heights_m, dtype=float),
                      np.asarray(ps.cn2dh, dtype=float), [{} for _ in ids], report=report)
    if report.format == "tiptop-ini":
        _ini_systems(out)
    elif report.format == "fits-table":
        _fits_system(out)
    elif report.format == "json":
        _json_system(out)
    return out


def _same_for_all(out: ProfileFile, values: dict[str, Any]) -> None:
    out.systems = [dict(values) for _ in out.ids]


def _ini_systems(out: ProfileFile) -> None:
    from tomoscope.atmosphere.formats.tiptop_ini import read_tiptop_system

    files = [out.path]
    if out.path.is_dir():
        # the reader's profile ids are the file names without .ini
        by_stem = {f.stem: f for f in out.path.iterdir()
                   if f.is_file() and f.suffix.lower() == ".ini"}
        files = [by_stem[i] for i in out.ids]
    seen: dict[Path, Any] = {}
    for k, f in enumerate(files):
        s = seen.get(f) or read_tiptop_system(f)
        seen[f] = s
        out.systems[k] = dict(s.values)
        prefix = f"{f.name}: " if out.path.is_dir() else ""
        for name, where in s.sources.items():
            out.sources.setdefault(name, f"{prefix}{where}")
        if k == 0 or (out.path.is_dir() and s.values != out.systems[0]):
            out.taken.extend(prefix + t for t in s.taken)
            out.ignored.extend(prefix + t for t in s.ignored)


def _fits_system(out: ProfileFile) -> None:
    from tomoscope.atmosphere.formats.fits_safety import open_fits

    with open_fits(out.path) as (hdul, _):
        for index, hdu in enumerate(hdul):
            h = hdu.header
            if not any(card in h for card in (*FITS_CARDS, "GSTYPE", "LGSALT")):
                continue
            values: dict[str, Any] = {}
            for card, name in FITS_CARDS.items():
                if card in h:
                    values[name] = _card_number(h[card], card, out.path, index)
                    out.sources[name] = f"HDU {index} card {card}"
            if "GSTYPE" in h or "LGSALT" in h:
                kind = str(h.get("GSTYPE", "LGS")).strip().upper()
                alt = _card_number(h.get("LGSALT", 0.0), "LGSALT", out.path, index)
                values["lgs_altitude_m"] = None if kind == "NGS" or alt == 0 else alt
                out.sources["lgs_altitude_m"] = f"HDU {index} cards GSTYPE/LGSALT"
            if "NOISELD" in h:  # the loop delay of a closed-loop noise, -1 for open loop
                delay = _card_number(h["NOISELD"], "NOISELD", out.path, index)
                values["noise_loop_delay_frames"] = None if delay < 0 else delay
                out.sources["noise_loop_delay_frames"] = f"HDU {index} card NOISELD"
            if isinstance(values.get("n_lgs"), float) and values["n_lgs"].is_integer():
                values["n_lgs"] = int(values["n_lgs"])
            # AST<k> (the asterism diameters of the errors in the header), counted from 1, or
            # from 0 in files written before the count was documented
            ast = sorted((int(m.group(1)), _card_number(h[key], key, out.path, index))
                         for key in h if (m := _AST_CARD.match(key)))
            if ast:
                out.asterisms_arcmin = [a for _, a in ast]
            out.taken.extend(f"{name} = {_shown(v)} from {out.sources[name]}"
                             for name, v in values.items())
            if ast:
                out.taken.append(f"asterism diameters {', '.join(f'{a:g}' for _, a in ast)} "
                                 f"arcmin from HDU {index} cards AST<k> (the file's errors)")
            _same_for_all(out, values)
            return


def _card_number(value: Any, card: str, path: Path, hdu: int) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise ProfileFormatError(f"must be a finite number, got {value!r}", path,
                                 keyword=card, hdu=hdu)
    return float(value)


def _json_system(out: ProfileFile) -> None:
    if out.path.is_dir() or out.path.stat().st_size > MAX_JSON_BYTES:
        return  # the reader has refused it already
    doc = json.loads(out.path.read_bytes().decode("utf-8-sig"))
    if not isinstance(doc, dict):
        return
    system = doc.get("system")
    if isinstance(system, dict):
        unknown = sorted(str(k) for k in system if k not in SYSTEM_FIELDS)
        if unknown:
            raise ProfileFormatError(f"unknown system fields {', '.join(unknown)}", out.path,
                                     keyword="system")
        values = {k: v for k, v in system.items()
                  if v is not None or k == "lgs_altitude_m"}
        for name, v in values.items():
            out.sources[name] = f"key system.{name}"
            out.taken.append(f"{name} = {_shown(v)} from key system.{name}")
        _same_for_all(out, values)
    errors = doc.get("errors")
    if isinstance(errors, list):
        given = [e.get("asterism_arcmin") for e in errors if isinstance(e, dict)]
        ast = [float(a) for a in given
               if isinstance(a, int | float) and not isinstance(a, bool)]
        if ast:
            out.asterisms_arcmin = ast
            out.taken.append(f"asterism diameters {', '.join(f'{a:g}' for a in ast)} arcmin "
                             "from key errors[].asterism_arcmin (the file's errors)")


def _shown(v: Any) -> str:
    if v is None:
        return "NGS"
    return f"{v:g}" if isinstance(v, float) else str(v)
