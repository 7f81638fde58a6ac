"""``tomoscope tiptop FILE``: TipTop's full error budget, Strehl and PSF for one profile.

Needs the ``tiptop`` extra (``pip install 'tomoscope[tiptop]'``). FILE is a complete TipTop
parameter file (run as it is), or any profile file tomoscope reads: its profile (``--id``, else
the first) is written as a TipTop file for the reference system (``--asterism``, ``--band``) and
run, and tomoscope's own tomography and noise are printed beside TipTop's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tomoscope.cli.errors import CLIError

BANDS = ("V", "J", "H", "K")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "tiptop",
        help="TipTop's full error budget, Strehl and PSF of a profile (the 'tiptop' extra)",
        description=(
            "Runs TipTop (pip install 'tomoscope[tiptop]') on a complete TipTop parameter file, "
            "or on the TipTop file tomoscope writes for a profile of any file it reads (the "
            "reference system), and prints TipTop's budget (fitting, aliasing, spatio-temporal, "
            "servo-lag, tomography, noise, total), Strehl and PSF metrics, with tomoscope's own "
            "tomography and noise for a profile."
        ),
    )
    p.add_argument("file", type=Path, help="TipTop .ini file, or a profile file")
    p.add_argument("--id", default=None, help="profile id within the file (default: the first)")
    p.add_argument("--asterism", type=float, default=None, metavar="ARCMIN",
                   help="asterism diameter Θ (default: the reference system's, 2)")
    p.add_argument("--band", choices=BANDS, default="K",
                   help="science band (V 500 nm, J, H, K; default K)")
    p.add_argument("--ini-out", type=Path, default=None, metavar="PATH",
                   help="also keep the TipTop parameter file written for the profile")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def _complete_tiptop_file(path: Path) -> bool:
    """True for a TipTop file with its sensors (not only an ``[atmosphere]`` section)."""
    if path.suffix.lower() != ".ini" or not path.is_file():
        return False
    import configparser

    cp = configparser.ConfigParser(interpolation=None, strict=False)
    try:
        cp.read_string(path.read_text(encoding="utf-8-sig"))
    except (configparser.Error, UnicodeDecodeError):
        return False
    return {s.lower() for s in cp.sections()} >= {"telescope", "sources_ho", "sensor_ho"}


def _progress(fraction: float) -> None:
    print(f"\rTipTop: {100 * fraction:3.0f} %", end="", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    from tomoscope.service import tiptop

    if not tiptop.available():
        raise CLIError(tiptop.EXTRA_MESSAGE)
    if not args.file.exists():
        raise CLIError(f"file: {args.file} does not exist")
    if args.asterism is not None and not 0 <= args.asterism <= 10:
        raise CLIError(f"--asterism: must be within [0, 10] arcmin, got {args.asterism:g}")
    if _complete_tiptop_file(args.file):
        budget = tiptop.run_ini(args.file, _progress)
        source = f"{args.file} (run as it is)"
    else:
        budget, source = _profile_budget(args, tiptop)
    print(file=sys.stderr)
    d = budget.model_dump()
    if args.json:
        print(json.dumps({"source": source, **d}, indent=1))
    else:
        print(_text(source, d))
    return 0


def _profile_budget(args: argparse.Namespace, tiptop: Any) -> tuple[Any, str]:
    from tomoscope.atmosphere.formats.common import ProfileFormatError
    from tomoscope.atmosphere.formats.readwrite import read_profiles
    from tomoscope.atmosphere.formats.tiptop_ini_write import SCIENCE_BANDS_M
    from tomoscope.fourier import SystemConfig

    try:
        ps, _report = read_profiles(args.file)
    except ProfileFormatError as exc:
        raise CLIError(str(exc)) from None
    ids = [str(i) for i in ps.ids]
    if not ids:
        raise CLIError(f"file: {args.file} holds no profile")
    if args.id is None:
        row = 0
    elif args.id in ids:
        row = ids.index(args.id)
    else:
        raise CLIError(f"--id: no profile {args.id!r} in {args.file} "
                       f"(ids: {', '.join(ids[:5])}{' …' if len(ids) > 5 else ''})")
    system = SystemConfig()
    wind = None if ps.wind_speed_m_s is None else ps.wind_speed_m_s[row]
    budget = tiptop.profile_budget(
        ps.heights_m, ps.cn2dh[row], system, asterism_arcmin=args.asterism,
        science_wavelength_m=SCIENCE_BANDS_M[args.band], wind_speed_m_s=wind,
        name=f"profile {ids[row]} of {args.file.name}", progress=_progress,
        ini_out=args.ini_out)
    return budget, f"profile {ids[row]} of {args.file}, reference system"


def _text(source: str, d: dict[str, Any]) -> str:
    def nm(v: float | None) -> str:
        return "n/a" if v is None else f"{v:8.1f} nm"

    lines = [f"TipTop {d['tiptop_version']} on {source}",
             f"science wavelength {d['science_wavelength_m'] * 1e9:g} nm, {d['seconds']:.0f} s",
             f"  fitting          {nm(d['fitting_nm'])}",
             f"  aliasing         {nm(d['aliasing_nm'])}",
             f"  spatio-temporal  {nm(d['spatio_temporal_nm'])}",
             f"    servo-lag      {nm(d['servo_lag_nm'])}",
             f"    tomography     {nm(d['tomography_nm'])}",
             f"  noise            {nm(d['noise_nm'])}",
             f"  total residual   {nm(d['total_nm'])}",
             f"Strehl (Maréchal, whole budget) {d['strehl_marechal']:.3f}"]
    if d.get("strehl_psf") is not None:
        lines.append(f"Strehl (PSF peak) {d['strehl_psf']:.3f}")
    if d.get("fwhm_mas") is not None:
        lines.append(f"PSF FWHM {d['fwhm_mas']:.1f} mas")
    if d.get("ee_fraction") is not None:
        lines.append(f"encircled energy within {d['ee_radius_mas']:g} mas "
                     f"{d['ee_fraction']:.3f}")
    t = d.get("tomoscope") or {}
    if t:
        lines += [f"tomoscope at {t['asterism_arcmin']:g} arcmin: tomography "
                  f"{t['tomography_nm']:.1f} nm, noise {t['noise_open_loop_nm']:.1f} nm open "
                  f"loop = {t['noise_closed_loop_nm']:.1f} nm in TipTop's closed-loop convention "
                  f"({t['loop_delay_frames']:g} frames)"]
    return "\n".join(lines)
