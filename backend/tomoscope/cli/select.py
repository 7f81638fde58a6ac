"""``tomoscope select [--db PATH]``: the representative single profiles of an error database.

The profiles nearest to given percentiles of tomographic error, r0 and θ0 at once (the
dashboard's picker and ``POST /api/v1/databases/{db}/select`` choose the same ones, with the
same defaults), and for each its percentile track: its error percentile within the database
at each asterism the database was built at and, with ``--track``, at a range of diameters
computed with the engine for every profile. A profile whose percentile stays near its target
over the range stays representative there; one whose percentile moves does not.

Output: JSON (default), CSV (one row per chosen profile) or TipTop parameter files (one per
chosen profile, in the ``--out`` folder).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tomoscope.cli import limits as cli_limits
from tomoscope.cli.errors import CLIError
from tomoscope.cli.files import add_database_option, check_out, load_database_option

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "select", help="the representative single profiles and their percentile tracks",
        description="Choose the profiles of an error database nearest to given percentiles of "
        "tomographic error, r0 and theta0 at once (the same choice as the dashboard's picker "
        "and the API's select), and give for each how its error percentile moves over the "
        "database's asterisms and, with --track, over a range of diameters computed with the "
        "engine.")
    add_database_option(p)
    p.add_argument("--error-pct", type=float, default=50.0, metavar="P",
                   help="percentile of tomographic error wanted, 0-100 (default %(default)g)")
    p.add_argument("--r0-pct", type=float, default=50.0, metavar="P",
                   help="percentile of r0 wanted (default %(default)g; low is strong "
                        "turbulence)")
    p.add_argument("--theta0-pct", type=float, default=50.0, metavar="P",
                   help="percentile of theta0 wanted (default %(default)g)")
    p.add_argument("--weights", default=None, metavar="K=W[,K=W...]",
                   help="relative weights of error, r0, theta0 (default 1 each; 0 ignores one), "
                        "e.g. error=2,theta0=0")
    p.add_argument("-n", "--n", type=int, default=10,
                   help="profiles per selection, nearest first (default %(default)s)")
    p.add_argument("--asterisms", default=None, metavar="A[,A...]",
                   help="asterism diameters in arcmin, among those built (default: every one)")
    p.add_argument("--joint", action="store_true",
                   help="one selection typical at every asterism at once, instead of one per "
                        "asterism")
    p.add_argument("--track", nargs="?", const="", default=None, metavar="D[,D...]",
                   help="also each profile's percentile at these diameters in arcmin, every "
                        "profile computed with the engine (default 0.5 to 6 in 12 steps)")
    p.add_argument("--format", choices=("json", "csv", "ini"), default="json",
                   help="json (default), csv (a row per profile) or ini (a TipTop parameter "
                        "file per profile, into the --out folder)")
    p.add_argument("--out", default=None, metavar="PATH",
                   help="file to write (default: standard output); the folder for --format ini")
    cli_limits.add_flags(p)
    p.set_defaults(func=run)


def _numbers(text: str, option: str) -> list[float]:
    try:
        out = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise CLIError(f"{option}: not a number or comma-separated numbers: {text!r}") from None
    if not out:
        raise CLIError(f"{option}: no value given")
    if not all(np.isfinite(v) and v >= 0 for v in out):
        raise CLIError(f"{option}: diameters must be finite and >= 0, got {text!r}")
    if len(set(out)) != len(out):
        raise CLIError(f"{option}: duplicate diameters in {text!r}")
    return out


def _weights(text: str | None) -> dict[str, float] | None:
    if text is None:
        return None
    out: dict[str, float] = {}
    for part in (s.strip() for s in text.split(",")):
        key, eq, value = part.partition("=")
        key = key.strip()
        if not eq or key not in ("error", "r0", "theta0"):
            raise CLIError(f"--weights: expected error=W, r0=W or theta0=W, got {part!r}")
        try:
            w = float(value)
        except ValueError:
            raise CLIError(f"--weights: {key}: not a number: {value.strip()!r}") from None
        if not (np.isfinite(w) and w >= 0):
            raise CLIError(f"--weights: {key}: must be a finite number >= 0, got {value.strip()}")
        out[key] = w
    if not any(w > 0 for w in {"error": 1.0, "r0": 1.0, "theta0": 1.0, **out}.values()):
        raise CLIError("--weights: at least one weight must be > 0 (a weight left out counts 1)")
    return out


def _check_args(args: argparse.Namespace) -> None:
    for name in ("error_pct", "r0_pct", "theta0_pct"):
        v = getattr(args, name)
        if not 0.0 <= v <= 100.0:
            raise CLIError(f"--{name.replace('_', '-')}: must be a percentile within [0, 100], "
                           f"got {v:g}")
    if args.n < 1:
        raise CLIError(f"--n: must be >= 1, got {args.n}")
    if args.format == "ini":
        if args.out is None:
            raise CLIError("--out: --format ini writes one file per profile: name a folder")
        if Path(args.out).exists() and not Path(args.out).is_dir():
            raise CLIError(f"--out: {args.out} is not a folder (--format ini writes one file "
                           "per profile)")
        if not Path(args.out).parent.is_dir():
            raise CLIError(f"--out: folder {Path(args.out).parent} does not exist")
    elif args.out is not None:
        if not Path(args.out).parent.is_dir():
            raise CLIError(f"--out: folder {Path(args.out).parent} does not exist")
        check_out(args.out, {"--db": args.db})
    # the options' values checked before the database is loaded
    _weights(args.weights)
    for option in ("asterisms", "track"):
        value = getattr(args, option)
        if value:
            _numbers(value, f"--{option}")


def selections(db: Any, *, error_pct: float = 50.0, r0_pct: float = 50.0,
               theta0_pct: float = 50.0, weights: dict[str, float] | None = None, n: int = 10,
               asterisms_arcmin: list[float] | None = None, joint: bool = False) -> list[Any]:
    """The API's select on a loaded database: the same columns, targets, weights and ids."""
    from tomoscope.analysis.selection import select_profiles
    from tomoscope.database.model import asterism_index

    errs = db.errors
    if asterisms_arcmin is None:
        cols = list(range(errs.asterisms_arcmin.size))
    else:
        try:
            cols = [asterism_index(errs.asterisms_arcmin, a) for a in asterisms_arcmin]
        except KeyError as exc:
            raise CLIError(f"--asterisms: {exc.args[0]}") from None
    p = db.parameters.reset_index(drop=True)
    try:
        return select_profiles(
            errs.total_nm[:, cols], p["r0_m"].to_numpy(), p["theta0_arcsec"].to_numpy(),
            errs.asterisms_arcmin[cols],
            targets={"error": error_pct, "r0": r0_pct, "theta0": theta0_pct},
            weights=weights, n=min(n, len(db)), joint=joint, ids=db.profiles.ids.tolist())
    except ValueError as exc:
        raise CLIError(str(exc)) from exc


def _engine_errors(db: Any, diameters: list[float], args: argparse.Namespace) -> Any:
    """Total error (P, D) of every profile of the database at ``diameters``, by the engine."""
    from tomoscope.database.build import terminal_progress
    from tomoscope.fourier import tomographic_error
    from tomoscope.fourier.sizing import PROFILE_CHUNK

    prof = db.profiles
    n = len(prof)
    cli_limits.admit_build(prof.heights_m, n, db.system, np.asarray(diameters), args,
                           chunk_size=PROFILE_CHUNK, heights_field="--db", system_field="--db")
    out = np.empty((n, len(diameters)))
    try:
        with terminal_progress(desc="percentile track") as bar:
            for start in range(0, n, PROFILE_CHUNK):  # the engine's chunk: progress after each
                stop = min(n, start + PROFILE_CHUNK)
                out[start:stop] = tomographic_error(prof.heights_m, prof.cn2dh[start:stop],
                                                    db.system, diameters).total_nm
                if bar is not None:
                    bar(stop, n)
    except ValueError as exc:
        raise CLIError(f"--track: {exc}") from exc
    return out


def answer(db: Any, args: argparse.Namespace, source: str) -> dict[str, Any]:
    """The selections with each chosen profile's percentile tracks, JSON-ready."""
    from tomoscope.analysis.selection import TRACK_DIAMETERS_ARCMIN, percentile_track

    ast = None if args.asterisms is None else _numbers(args.asterisms, "--asterisms")
    sels = selections(db, error_pct=args.error_pct, r0_pct=args.r0_pct,
                      theta0_pct=args.theta0_pct, weights=_weights(args.weights), n=args.n,
                      asterisms_arcmin=ast, joint=args.joint)
    diameters = None
    if args.track is not None:
        diameters = (list(TRACK_DIAMETERS_ARCMIN) if args.track == ""
                     else _numbers(args.track, "--track"))
    rows = np.unique(np.concatenate([s.index for s in sels]))
    built = percentile_track(db.errors.total_nm, db.errors.asterisms_arcmin, rows)
    engine = (None if diameters is None
              else percentile_track(_engine_errors(db, diameters, args), diameters, rows))
    at = {int(r): k for k, r in enumerate(rows)}
    out = []
    for s in sels:
        d = s.to_dict()
        d["tracks"] = [{"id": str(db.profiles.ids[i]),
                        "asterisms": built.row(at[int(i)]),
                        "diameters": None if engine is None else engine.row(at[int(i)])}
                       for i in s.index]
        out.append(d)
    return {"database": source, "n_database": len(db), "system": db.system.to_dict(),
            "selections": out}


def _csv(doc: dict[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head: list[str] | None = None
    for s in doc["selections"]:
        keys = list(s["percentiles"])
        for rank, i in enumerate(s["index"]):
            tr = s["tracks"][rank]
            cols: dict[str, Any] = {
                "asterisms_arcmin": " ".join(f"{a:g}" for a in s["asterisms_arcmin"]),
                "rank": rank + 1, "id": tr["id"], "row": i, "distance": s["distance"][rank]}
            for k in keys:
                cols[f"{k}_percentile"] = s["percentiles"][k][rank]
                cols[f"{k}_value"] = s["values"][k][rank]
            for name in ("asterisms", "diameters"):
                t = tr[name]
                if t is None:
                    continue
                for a, pct in zip(t["diameters_arcmin"], t["percentile"], strict=True):
                    cols[f"track_{a:g}_percentile"] = pct
                cols[f"track_{name}_low"] = t["low"]
                cols[f"track_{name}_high"] = t["high"]
            if head is None:
                head = list(cols)
                w.writerow(head)
            w.writerow([repr(v) if isinstance(v, float) else v for v in cols.values()])
    return buf.getvalue()


def _ini_files(db: Any, doc: dict[str, Any]) -> list[tuple[str, str]]:
    from tomoscope.atmosphere.formats.tiptop_ini_write import tiptop_parameter_file

    prof = db.profiles
    files = []
    for s in doc["selections"]:
        theta = (float(s["asterisms_arcmin"][0]) if len(s["asterisms_arcmin"]) == 1
                 else float(db.system.asterism_diameter_arcmin))
        tag = "-".join(f"{a:g}" for a in s["asterisms_arcmin"])
        for rank, i in enumerate(s["index"]):
            pid = str(prof.ids[i])
            pct = ", ".join(f"{k} p{v[rank]:.1f}" for k, v in s["percentiles"].items())
            lo, hi = s["tracks"][rank]["asterisms"]["low"], s["tracks"][rank]["asterisms"]["high"]
            header = [f"; TipTop parameter file written by tomoscope select for profile {pid}",
                      f"; rank {rank + 1} at {tag} arcmin: {pct}; distance "
                      f"{s['distance'][rank]:.2f} percentile points",
                      f"; its error percentile over the database's asterisms: p{lo:.1f} to "
                      f"p{hi:.1f}"]
            wind = None if prof.wind_speed_m_s is None else prof.wind_speed_m_s[i]
            if wind is not None and not np.isfinite(wind).all():
                wind = None
            text = tiptop_parameter_file(prof.heights_m, prof.cn2dh[i], db.system,
                                         wind_speed_m_s=wind, asterism_arcmin=theta,
                                         header=header)
            files.append((f"{tag}-{rank + 1:02d}-{_UNSAFE.sub('_', pid) or 'profile'}.ini", text))
    return files


def run(args: argparse.Namespace) -> int:
    from tomoscope.atomic import atomic_write
    from tomoscope.database.store import default_database_path

    _check_args(args)
    db = load_database_option(args.db, "select")
    if db.errors is None or db.errors.asterisms_arcmin.size == 0:
        raise CLIError(f"--db: {args.db or 'the database'} has no error table: build it first")
    doc = answer(db, args, str(args.db or default_database_path()))
    if args.format == "ini":
        folder = Path(args.out)
        files = _ini_files(db, doc)
        folder.mkdir(exist_ok=True)
        for name, text in files:
            with atomic_write(folder / name) as fh:
                fh.write(text.encode("utf-8"))
        print(f"tomoscope select: wrote {len(files)} TipTop parameter files to {folder}",
              file=sys.stderr)
        return 0
    text = json.dumps(doc, indent=1) + "\n" if args.format == "json" else _csv(doc)
    if args.out is None:
        sys.stdout.write(text)
    else:
        with atomic_write(Path(args.out)) as fh:
            fh.write(text.encode("utf-8"))
    return 0
