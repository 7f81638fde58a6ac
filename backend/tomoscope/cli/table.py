"""``tomoscope table [--db PATH] [--format text|csv|json] [--kind total|tomography|noise]``.

The comparison table of an error database (Farley et al. 2019, Table 2): the database's
Q1/median/Q3 per asterism, then each comparison profile's error and its percentile in the
database, then the quartiles over each comparison group (categories, cluster means, medoids).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from tomoscope.analysis.comparison import ComparisonTable, comparison_table
from tomoscope.cli.errors import CLIError
from tomoscope.cli.files import add_database_option, load_database_option
from tomoscope.database.model import ErrorDatabase


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "table", help="print the comparison table (database quartiles and comparison sets)",
        description="Print the database's error quartiles per asterism and the error of each "
                    "comparison profile (ESO 35-layer, category means, shape clusters).")
    add_database_option(p)
    p.add_argument("--format", choices=("text", "csv", "json"), default="text")
    p.add_argument("--kind", choices=("total", "tomography", "noise"), default="total",
                   help="which error (default: total)")
    p.set_defaults(func=run)


def database_table(db: ErrorDatabase, kind: str = "total") -> ComparisonTable:
    """The comparison table of a loaded database."""
    errors = db.errors.of_kind(kind)
    try:
        return comparison_table(errors, db.asterisms_arcmin, db.comparisons, kind)
    except ValueError as exc:
        raise CLIError(str(exc)) from exc


def format_text(t: ComparisonTable) -> str:
    """Fixed-width text: a ``Q1 / median / Q3`` column per asterism, or a single value and its
    percentile in the database for single profiles."""
    heads = [f"{a:g}' ({t.kind_of_error}, nm)" for a in t.asterisms_arcmin]
    cells = []
    for r in t.rows:
        row = [r.name, r.kind]
        for i in range(t.asterisms_arcmin.size):
            if r.kind in ("database", "group"):
                row.append(f"{r.q1_nm[i]:6.1f} / {r.median_nm[i]:6.1f} / {r.q3_nm[i]:6.1f}")
            else:
                row.append(f"{r.median_nm[i]:6.1f}  (p{r.percentile[i]:4.1f})")
        cells.append(row)
    header = ["profile", "kind", *heads]
    widths = [max(len(str(x[c])) for x in [header, *cells]) for c in range(len(header))]
    lines = ["  ".join(str(v).ljust(w) for v, w in zip(header, widths, strict=True)).rstrip()]
    lines.append("  ".join("-" * w for w in widths))
    for row in cells:
        lines.append("  ".join(str(v).ljust(w) for v, w in zip(row, widths, strict=True)).rstrip())
    lines.append("database and group rows: Q1 / median / Q3; single profiles: value "
                 "(percentile in the database)")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    t = database_table(load_database_option(args.db, "table"), args.kind)
    try:
        if args.format == "json":
            sys.stdout.write(json.dumps(t.to_dict(), indent=1, allow_nan=False) + "\n")
        elif args.format == "csv":
            t.to_frame().to_csv(sys.stdout, index=False, lineterminator="\n")
        else:
            sys.stdout.write(format_text(t))
        sys.stdout.flush()
    except BrokenPipeError:
        return 0
    return 0
