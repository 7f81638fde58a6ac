"""``tomoscope generate`` (synthetic Paranal-like profiles) and ``tomoscope import`` (convert and
check a profile file)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from tomoscope.atmosphere import generator
from tomoscope.atmosphere.io import (
    FORMATS,
    ProfileFormatError,
    csv_wide_text,
    read_profiles,
    write_profiles,
)
from tomoscope.cli.errors import CLIError

_OUT_FORMATS = ("csv", *FORMATS)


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
    gen.add_argument("--report", action="store_true",
                     help="print the calibration table: published targets beside generated values")
    gen.set_defaults(func=_generate)

    imp = subparsers.add_parser(
        "import",
        help="read a profile file, print the import report, optionally convert it",
        description="Read a profile file (Stereo-SCIDAR night text file or directory, CSV wide "
        "or long, FITS table, tomoscope profile file), print what was kept, changed and "
        "dropped, and optionally write it in another format.",
    )
    imp.add_argument("file", help="profile file (or a directory of Stereo-SCIDAR nights)")
    imp.add_argument("--out", default=None, help="output file")
    imp.add_argument("--input-format", choices=("csv", "fits", *FORMATS), default=None,
                     help="format of FILE (default: detected)")
    imp.add_argument("--format", choices=_OUT_FORMATS, default=None,
                     help="output format (default: from the extension of --out)")
    imp.add_argument("--max-nan-fraction", type=float, default=0.1,
                     help="keep a profile with up to this share of NaN bins, zeroed "
                     "(default %(default)s)")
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


def _generate(args: argparse.Namespace) -> int:
    try:
        sample = generator.paranal_sample(
            n_nights=args.nights,
            profiles_per_night=args.profiles_per_night,
            n_profiles=args.profiles,
            seed=args.seed,
        )
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    if args.report:
        rows = generator.calibration_report(sample.profiles, sample.layers)
        print(f"{len(sample.profiles)} profiles, {args.nights} nights, seed {args.seed}")
        print(generator.format_calibration_report(rows))
        if args.out is None:
            return 0
    _write(sample.profiles, args.out, args.format)
    return 0


def _import(args: argparse.Namespace) -> int:
    if not 0.0 <= args.max_nan_fraction <= 1.0:
        raise CLIError(f"--max-nan-fraction: must be in [0, 1], got {args.max_nan_fraction}")
    try:
        profiles, report = read_profiles(args.file, args.input_format,
                                         max_nan_fraction=args.max_nan_fraction)
    except (ProfileFormatError, ValueError) as exc:
        raise CLIError(str(exc)) from exc
    print(report.summary())
    if args.out is not None:
        _write(profiles, args.out, args.format)
    return 0
