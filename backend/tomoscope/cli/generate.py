"""``tomoscope generate`` (synthetic Paranal-like profiles) and ``tomoscope import`` (convert and
check a profile file)."""

from __future__ import annotations

import argparse
import io
import os
import sys
import warnings
from pathlib import Path
from typing import Any

from tomoscope.atmosphere import generator, paranal_report
from tomoscope.atmosphere.formats import (
    FORMATS,
    READ_FORMATS,
    ImageOptions,
    ProfileFormatError,
    csv_wide_text,
    read_profiles,
    write_profiles,
)
from tomoscope.cli.errors import CLIError
from tomoscope.cli.files import check_out

_OUT_FORMATS = ("csv", *FORMATS)
MODELS = ("paranal", "tiptop")
REPORT_ASTERISMS_ARCMIN = (1.0, 2.0, 4.0)


def register(subparsers: Any) -> None:
    gen = subparsers.add_parser(
        "generate",
        help="generate a synthetic Paranal-like profile database",
        description="Generate nights of synthetic Paranal-like Cn2(h) profiles (100 bins of "
        "250 m) and write them to a profile file, or CSV on stdout without --out.",
    )
    gen.add_argument("--nights", type=int, default=generator.DEFAULT_N_NIGHTS,
                     help="number of nights (default %(default)s)")
    gen.add_argument("--profiles", type=int, default=None,
                     help=f"total number of profiles (default {generator.DEFAULT_N_PROFILES})")
    gen.add_argument("--profiles-per-night", type=int, default=None,
                     help="the same number of profiles in every night (instead of --profiles)")
    gen.add_argument("--seed", type=int, default=generator.DEFAULT_SEED,
                     help="random seed (default %(default)s, the shipped database's)")
    gen.add_argument("--out", default=None, help="output file (directory for scidar)")
    gen.add_argument("--format", choices=_OUT_FORMATS, default=None,
                     help="output format (default: from the extension of --out)")
    gen.add_argument("--model", choices=MODELS, default="paranal",
                     help="generator: 'paranal' (the default database's) or 'tiptop' (TipTop's "
                     "parametric Stereo-SCIDAR model fed with a joint r0, theta0 law)")
    gen.add_argument("--report", action="store_true",
                     help="print the calibration: published targets beside generated values, the "
                     "seeing-quartile structure beside ESO-258292 Q1-Q4, and what decides the "
                     "tomographic error (reference system, 1/2/4 arcmin)")
    gen.add_argument("--no-errors", action="store_true",
                     help="with --report: leave out the tomographic-error part (no engine run)")
    gen.add_argument("--calibrate", action="store_true",
                     help="re-derive every fitted constant of the generators from its published "
                     "targets and print them beside the shipped values (about a minute)")
    gen.set_defaults(func=_generate)

    imp = subparsers.add_parser(
        "import",
        help="read a profile file, print the import report, optionally convert it",
        description="Read a profile file (Stereo-SCIDAR night text file or folder, CSV wide "
        "or long, FITS table, FITS profile image as ESO publishes them, TipTop/P3 ini file or "
        "folder, JSON, tomoscope profile file), print what was read, guessed, kept, changed and "
        "dropped, and optionally write it in another format. The options on FITS images "
        "override what the reader would detect.",
    )
    imp.add_argument("file", help="profile file (or a folder of Stereo-SCIDAR nights or of "
                     "TipTop ini files)")
    imp.add_argument("--out", default=None, help="output file (its folder must exist)")
    imp.add_argument("--input-format", choices=("csv", "fits", "ini", *READ_FORMATS),
                     default=None, help="format of FILE (default: detected)")
    imp.add_argument("--format", choices=_OUT_FORMATS, default=None,
                     help="output format (default: from the extension of --out)")
    imp.add_argument("--max-nan-fraction", type=float, default=0.1,
                     help="keep a profile with up to this share of NaN bins, zeroed "
                     "(default %(default)s)")
    img = imp.add_argument_group("FITS profile images")
    alt = img.add_mutually_exclusive_group()
    alt.add_argument("--altitude-row", type=int, default=None, metavar="N",
                     help="0-based image row holding the altitudes (default: row 0, or "
                     "column 0 of a transposed image)")
    alt.add_argument("--altitude-column", type=int, default=None, metavar="N",
                     help="0-based image column holding the altitudes (a transposed image)")
    img.add_argument("--altitude-unit", choices=("m", "km"), default=None,
                     help="unit of the altitudes (default: from the header, else from the "
                     "values: at most 100 is km)")
    img.add_argument("--values", choices=("fractions", "percent", "cn2dh"), default=None,
                     help="what the profile rows hold (default: detected from the values)")
    img.add_argument("--r0", default=None, metavar="R0[,R0...]",
                     help="r0 in m at 500 nm, zenith: one for every profile or one per "
                     "profile, comma-separated (default: header keywords R0<name>)")
    imp.set_defaults(func=_import)


def _write(profiles: Any, out: str | None, fmt: str | None) -> None:
    try:
        if out is None:
            sys.stdout.write(csv_wide_text(profiles))
            return
        written = write_profiles(profiles, out, fmt)
    except (ValueError, OSError) as exc:
        raise CLIError(str(exc)) from exc
    print(f"wrote {len(profiles)} profiles to {', '.join(str(p) for p in written)}",
          file=sys.stderr)


def _check_out_kind(args: argparse.Namespace) -> None:
    """Refuse, before anything is generated, an ``--out`` file where the format writes one
    file per night (Stereo-SCIDAR) or per profile (TipTop ini) and there are several."""
    from tomoscope.atmosphere.formats.readwrite import write_format

    out = str(args.out)
    if out.endswith(("/", os.sep)) or Path(out).is_dir():
        return
    fmt = write_format(out, args.format)
    if fmt == "scidar" and args.nights > 1 and (args.profiles is None or args.profiles > 1):
        raise CLIError(f"--out: {args.nights} nights need a directory (one Stereo-SCIDAR file "
                       f"per night), got the file {out}")
    if fmt == "tiptop-ini":
        n = (args.profiles if args.profiles is not None
             else args.nights * args.profiles_per_night if args.profiles_per_night is not None
             else generator.DEFAULT_N_PROFILES)
        if n > 1:
            raise CLIError(f"--out: {n} profiles need a directory (one TipTop ini file per "
                           f"profile), got the file {out}")


def _sample(args: argparse.Namespace) -> tuple[Any, Any, str]:
    """(profiles, thin layers or None, description line) of the chosen model."""
    kwargs = {"n_nights": args.nights, "profiles_per_night": args.profiles_per_night,
              "n_profiles": args.profiles, "seed": args.seed}
    try:
        if args.model == "tiptop":
            from tomoscope.atmosphere import tiptop_model

            tip = tiptop_model.tiptop_sample(**kwargs)
            note = (f", TipTop model ({tip.n_condition_redraws} (r0, theta0) pairs out of the "
                    "model's reach drawn again)")
            return tip.profiles, None, note
        sample = generator.paranal_sample(**kwargs)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    return sample.profiles, sample.layers, f", generator v{generator.GENERATOR_VERSION}"


def _errors(profiles: Any) -> tuple[Any, Any]:
    """Total tomographic error (P, 3) of the profiles and (5, 3) of the ESO 35-layer profiles."""
    import numpy as np

    from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
    from tomoscope.cli.limits import admit_build
    from tomoscope.database.build import terminal_progress
    from tomoscope.fourier import SystemConfig, tomographic_error
    from tomoscope.fourier.sizing import PROFILE_CHUNK

    system = SystemConfig()
    ast = np.asarray(REPORT_ASTERISMS_ARCMIN)
    n = len(profiles)
    # the machine's limits
    admit_build(profiles.heights_m, n, system, ast, chunk_size=PROFILE_CHUNK)
    out = np.empty((n, ast.size))
    with terminal_progress(desc="tomographic error") as bar:
        for start in range(0, n, PROFILE_CHUNK):  # the engine's chunk: progress after each
            stop = min(n, start + PROFILE_CHUNK)
            out[start:stop] = tomographic_error(profiles.heights_m, profiles.cn2dh[start:stop],
                                                system, ast).total_nm
            if bar is not None:
                bar(stop, n)
    eso = np.stack([tomographic_error(reference_profile(name).heights_m,
                                      reference_profile(name).cn2dh, system, ast).total_nm
                    for name in ESO35_NAMES])
    return out, eso


def _generate(args: argparse.Namespace) -> int:
    if args.no_errors and not args.report:
        raise CLIError("--no-errors: only goes with --report")
    if args.calibrate:
        return print_calibration()
    if args.out is not None:
        check_out(args.out, {}, folder_ok=True)
        _check_out_kind(args)
    if args.model == "paranal" and not args.report:
        return _generate_in_blocks(args)
    profiles, layers, note = _sample(args)
    if args.report:
        from tomoscope.atmosphere import calibration

        rows = paranal_report.calibration_report(profiles, layers)
        nights = profiles.meta["night"].nunique()
        print(f"{len(profiles)} profiles, {nights} nights, seed {args.seed}{note}")
        print(paranal_report.format_calibration_report(rows))
        print()
        print(calibration.format_seeing_quartiles(calibration.seeing_quartiles(profiles)))
        structure = None
        if not args.no_errors:
            errors, eso = _errors(profiles)
            structure = calibration.error_structure(profiles, errors, REPORT_ASTERISMS_ARCMIN,
                                                    eso35_errors_nm=eso)
            print()
            print(calibration.format_error_structure(structure))
        if args.model == "paranal":
            print()
            print(_side_by_side(args, profiles, structure))
        if args.out is None:
            return 0
    _write(profiles, args.out, args.format)
    return 0


def _generate_in_blocks(args: argparse.Namespace) -> int:
    """The Paranal generator's profiles computed a block at a time (the same profiles as in
    one go): a wide CSV (stdout or file) is written as the blocks come, any other format from
    the whole database's arrays, filled block by block."""
    import numpy as np
    import pandas as pd

    from tomoscope.atmosphere.formats.csv_tables import _write_csv_wide
    from tomoscope.atmosphere.formats.readwrite import write_format
    from tomoscope.atmosphere.profileset import ProfileSet
    from tomoscope.atomic import atomic_write
    from tomoscope.database.build import terminal_progress

    try:
        n, blocks = generator.paranal_blocks(n_nights=args.nights,
                                             profiles_per_night=args.profiles_per_night,
                                             n_profiles=args.profiles, seed=args.seed,
                                             block=generator.GENERATE_BLOCK)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    fmt = None if args.out is None else write_format(args.out, args.format)

    def csv_blocks(write: Any) -> None:
        with terminal_progress(desc="generate") as bar:
            done = 0
            for k, block in enumerate(blocks):
                buf = io.BytesIO()
                _write_csv_wide(block, buf)
                text = buf.getvalue()
                write(text if k == 0 else text[text.index(b"\n") + 1:])  # one header
                done += len(block)
                if bar is not None:
                    bar(done, n)

    if fmt is None:
        csv_blocks(lambda b: sys.stdout.write(b.decode("utf-8")))
        return 0
    if fmt == "csv-wide" and not str(args.out).endswith(("/", os.sep)):
        try:
            with atomic_write(args.out) as fh:
                csv_blocks(fh.write)
        except (ValueError, OSError) as exc:
            raise CLIError(str(exc)) from exc
        print(f"wrote {n} profiles to {args.out}", file=sys.stderr)
        return 0
    cn2dh: Any = None
    wind: Any = None
    heights: Any = None
    metas = []
    with terminal_progress(desc="generate") as bar:
        start = 0
        for block in blocks:
            if cn2dh is None:
                heights = block.heights_m
                cn2dh = np.empty((n, heights.size))
                wind = np.empty((n, heights.size))
            stop = start + len(block)
            cn2dh[start:stop] = block.cn2dh
            wind[start:stop] = block.wind_speed_m_s
            metas.append(block.meta)
            start = stop
            if bar is not None:
                bar(stop, n)
    _write(ProfileSet(heights, cn2dh, pd.concat(metas, ignore_index=True), wind), args.out,
           args.format)
    return 0


def _summary(profiles: Any, structure: Any) -> dict[str, float]:
    """The statistics the side-by-side comparison of the two generators shows."""
    import numpy as np

    from tomoscope.atmosphere import calibration
    from tomoscope.atmosphere import profile as prof

    par = profiles.parameters()
    h, j = profiles.heights_m, profiles.cn2dh
    med = np.median(j, axis=0)
    th = par["theta0_arcsec"].to_numpy()
    quart = {r.quantity: r for r in calibration.seeing_quartiles(profiles)}
    out = {
        "median r0 [m]": float(np.median(par["r0_m"])),
        "median theta0 [arcsec]": float(np.median(th)),
        "theta0 95th percentile [arcsec]": float(np.percentile(th, 95)),
        "median tau0 [ms]": float(np.nanmedian(par["tau0_ms"])),
        "median profile: fraction below 600 m": float(prof.ground_fraction(med, h, 600.0)),
        "median profile: fraction below 2 km": float(prof.ground_fraction(med, h, 2000.0)),
        "fraction below 1 km: per-profile median": float(np.median(
            prof.ground_fraction(j, h, 1000.0))),
        "seeing Q4/Q1: share below 1 km": quart["share below 1 km"].generated_ratio,
        "seeing Q4/Q1: free-atmosphere J": quart["free-atmosphere J [1e-13 m^1/3]"]
        .generated_ratio,
        "seeing Q4/Q1: J above 10 km": quart["J above 10 km [1e-13 m^1/3]"].generated_ratio,
    }
    if structure is not None:
        k = structure.asterisms_arcmin.index(structure.asterism_arcmin)
        q = structure.quartiles_nm[:, k]
        sp = structure.near_median_spread
        out.update({
            f"{structure.asterism_arcmin:g}' error median [nm]": float(q[1]),
            f"{structure.asterism_arcmin:g}' error IQR / median": float((q[2] - q[0]) / q[1]),
            "fit ln error: a (ln theta0)": structure.log_fit["a_theta0"],
            "fit ln error: b (ln r0)": structure.log_fit["b_r0"],
            "fit ln error: R^2": structure.log_fit["r2"],
            "Spearman(error, r0)": structure.spearman["r0_m"],
            "Spearman(error, theta0)": structure.spearman["theta0_arcsec"],
            "r0, theta0 within ±2 %: profiles": sp["n"],
            "r0, theta0 within ±2 %: range / median": sp.get("range_over_median", float("nan")),
        })
    return out


def _side_by_side(args: argparse.Namespace, profiles: Any, structure: Any) -> str:
    """The Paranal generator beside TipTop's parametric model, same nights and seed."""
    from tomoscope.atmosphere import calibration, tiptop_model

    try:
        tip = tiptop_model.tiptop_sample(n_nights=args.nights,
                                         profiles_per_night=args.profiles_per_night,
                                         n_profiles=args.profiles, seed=args.seed)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    tip_structure = None
    if structure is not None:
        errors, eso = _errors(tip.profiles)
        tip_structure = calibration.error_structure(tip.profiles, errors,
                                                    REPORT_ASTERISMS_ARCMIN,
                                                    eso35_errors_nm=eso)
    a, b = _summary(profiles, structure), _summary(tip.profiles, tip_structure)
    width = max(len(k) for k in a)
    head = f"{'generators side by side':<{width}}  {'Paranal':>9}  {'TipTop':>9}"
    lines = [head, "-" * len(head)]
    lines += [f"{k:<{width}}  {a[k]:>9.4g}  {b[k]:>9.4g}" for k in a]
    return "\n".join(lines)


def _image_options(args: argparse.Namespace) -> ImageOptions:
    r0: tuple[float, ...] | None = None
    if args.r0 is not None:
        try:
            r0 = tuple(float(v) for v in args.r0.split(","))
        except ValueError:
            raise CLIError(f"--r0: not a number or comma-separated numbers: {args.r0!r}") from None
    for name in ("altitude_row", "altitude_column"):
        v = getattr(args, name)
        if v is not None and v < 0:
            raise CLIError(f"--{name.replace('_', '-')}: must be >= 0, got {v}")
    try:
        return ImageOptions(altitude_row=args.altitude_row, altitude_column=args.altitude_column,
                            altitude_unit=args.altitude_unit, values=args.values, r0_m=r0)
    except ValueError as exc:
        raise CLIError(f"--{str(exc).replace('_m:', ':').replace('_', '-')}") from None


def _check_out(out: str) -> None:
    """``--out`` must name a file in an existing folder (or an existing folder): a mistyped path
    is an error, not a folder created on the way."""
    target = Path(out)
    if out.endswith(("/", os.sep)) or target.is_dir():
        if not target.is_dir():
            raise CLIError(f"--out: folder {target} does not exist")
        return
    parent = target.parent
    if not parent.is_dir():
        raise CLIError(f"--out: folder {parent} does not exist")


def _import(args: argparse.Namespace) -> int:
    if not 0.0 <= args.max_nan_fraction <= 1.0:
        raise CLIError(f"--max-nan-fraction: must be in [0, 1], got {args.max_nan_fraction}")
    if args.out is not None:
        _check_out(args.out)
        check_out(args.out, {"FILE": args.file}, folder_ok=True)
    options = _image_options(args)
    with warnings.catch_warnings():
        # every problem of the file is in the report or in the one error line
        warnings.simplefilter("ignore")
        try:
            profiles, report = read_profiles(args.file, args.input_format,
                                             max_nan_fraction=args.max_nan_fraction,
                                             image=options)
        except (ProfileFormatError, ValueError, OSError) as exc:
            raise CLIError(str(exc)) from exc
    print(report.summary())
    if args.out is not None:
        _write(profiles, args.out, args.format)
    return 0


def print_calibration(start: Any = None) -> int:
    """Re-derive the generators' fitted constants and print them beside the shipped ones."""
    from tomoscope.atmosphere import calibration, tiptop_model

    def progress(i: int, misfit: float) -> None:
        print(f"  sample {i}: largest misfit {misfit:.2f} tolerances", file=sys.stderr)

    print(f"Paranal generator v{generator.GENERATOR_VERSION}: fixed-point iteration on "
          f"{calibration.CAL_NIGHTS} nights x {calibration.CAL_PROFILES_PER_NIGHT} profiles, "
          f"seed {calibration.CAL_SEED}", file=sys.stderr)
    fitted, iterations, misfit = calibration.fit_generator(start, progress)
    shipped = generator.FITTED
    print(f"every target met after {iterations} calibration samples (largest misfit "
          f"{misfit:.2f} of its tolerance)" if misfit <= 1.0 else
          f"NOT converged after {iterations} samples (largest misfit {misfit:.2f})")
    print(f"J_TOTAL_MEDIAN = {generator.J_TOTAL_MEDIAN:.6e}  "
          f"(cn2dh_total_from_r0({generator.R0_MEDIAN_M}))")
    print(f"J_FA_MEDIAN = {fitted.j_fa_median:.6e}  (quadrature; shipped "
          f"{generator.J_FA_MEDIAN:.6e})")
    names = {"f1_median": "F1_MEDIAN", "ln_j_gl_sigma": "LN_J_GL_SIGMA",
             "ln_j_fa_sigma": "LN_J_FA_SIGMA", "upper_share_median": "UPPER_SHARE_MEDIAN",
"layer_logw_mu": "LAYER_LOGW_MU", "layer_logw_sigma": "LAYER_LOGW_SIGMA",
             "wind_jet_median_m_s": "WIND_JET_MEDIAN_M_S"}
    for field, name in names.items():
        print(f"{name} = {_fmt(getattr(fitted, field))}  (shipped "
              f"{_fmt(getattr(shipped, field))})")
    print("TipTop model:")
    for name, value in calibration.tiptop_constants().items():
        print(f"{name} = {value:.4g}  (shipped {getattr(tiptop_model, name):.4g})")
    return 0


def _fmt(v: Any) -> str:
    if isinstance(v, tuple):
        return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"
    return f"{v:.4g}"
