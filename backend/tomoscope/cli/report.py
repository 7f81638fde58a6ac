"""``tomoscope report [--db PATH] --out report.html``: one self-contained offline HTML report
of every analysis of an error database (tables and plotly figures, plotly.js inlined)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from tomoscope.atomic import atomic_write
from tomoscope.cli import limits as cli_limits
from tomoscope.cli.errors import CLIError
from tomoscope.cli.files import add_database_option, check_out, load_database_option


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "report", help="write a self-contained HTML report of all analyses",
        description="Write one offline HTML file with the tables and figures of every analysis "
                    "of an error database.")
    add_database_option(p)
    p.add_argument("--out", metavar="FILE", required=True, help="HTML file to write")
    p.add_argument("--no-engine", action="store_true",
                   help="leave out the analyses that need new engine evaluations "
                        "(scaling, averaging, compression)")
    p.add_argument("--compression-sample", type=int, default=20, metavar="N",
                   help="profiles in the compression sweep (default 20; 0 leaves it out)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random choice")
    cli_limits.add_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tomoscope.api.report import ReportOptions, build_report

    out = Path(args.out)
    if not out.parent.is_dir():
        raise CLIError(f"--out: directory {str(out.parent)!r} does not exist")
    check_out(out, {"--db": args.db})
    if args.compression_sample < 0:
        raise CLIError("--compression-sample: must be >= 0")
    db = load_database_option(args.db, "report")
    if not args.no_engine:
        _admit(db, args)
    opts = ReportOptions(engine=not args.no_engine, compression_sample=args.compression_sample,
                         seed=args.seed)
    try:
        text = build_report(db, opts, log=lambda m: print(f"tomoscope report: {m}",
                                                           file=sys.stderr))
    except ValueError as exc:
        raise CLIError(str(exc)) from exc
    with atomic_write(out) as fh:
        fh.write(text.encode("utf-8"))
    print(f"tomoscope report: wrote {out} ({len(text) / 1e6:.1f} MB)", file=sys.stderr)
    return 0


def _admit(db: Any, args: argparse.Namespace) -> None:
    """The report's engine analyses bounded before they run, by the engine's plans and the
    machine's limits: the scaling study (a few profiles at 17 diameters to 4′), the averaging
    study and the compression sweep at the database's widest asterism."""
    import numpy as np

    from tomoscope.analysis.scaling import DEFAULT_DIAMETERS_ARCMIN
    from tomoscope.service import work
    from tomoscope.service.errors import InvalidRequest

    limits = cli_limits.machine_limits(args)
    h, system = db.profiles.heights_m, db.system
    widest = float(np.max(db.asterisms_arcmin)) if len(db.asterisms_arcmin) else 1.0
    checks = [(DEFAULT_DIAMETERS_ARCMIN, 8, ("--db",), "the scaling study"),
              ([widest], min(len(db), 200), ("--db",), "the averaging study")]
    if args.compression_sample > 0:
        checks.append(([widest], args.compression_sample, ("--compression-sample",),
                       "the compression sweep"))
    try:
        for ast, n, loc, what in checks:
            work.study_check(h, system, ast, n, limits, loc, what)
    except InvalidRequest as exc:
        raise CLIError(f"{exc} (--max-memory or --max-seconds raise the limits; --no-engine "
                       "leaves these analyses out)") from None
