"""``tomoscope build PROFILES --out DB``: compute and store an error database (docs/database.md).

PROFILES is a profile file in any format :func:`tomoscope.atmosphere.formats.read_profiles` reads
(the CSV of ``tomoscope export profiles`` included, or a directory of Stereo-SCIDAR nights), an
existing tomoscope database (its profiles are reused), or ``default`` (the shipped synthetic
Paranal profiles). The partial results live in ``DB.partial/`` until the database is written, so
an interrupted build resumes when rerun.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from tomoscope.atmosphere import generator as gen
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.cli import limits as cli_limits
from tomoscope.cli.errors import CLIError
from tomoscope.cli.files import check_out, read_json_input
from tomoscope.database import build as dbbuild
from tomoscope.database.store import (
    LARGE_DATABASE_PROFILES,
    DatabaseError,
    load_database,
    save_database,
)
from tomoscope.fourier.system import SystemConfig, SystemConfigError
from tomoscope.service.errors import InvalidRequest, from_validation_error
from tomoscope.service.jsonio import decode_json
from tomoscope.service.models import SystemIn
from tomoscope.service.tomography import build_system

THROTTLE_ENV = "TOMOSCOPE_BUILD_THROTTLE_S"
"""Seconds to wait after each chunk; only to make a build slow enough to interrupt in tests."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "build",
        help="compute the tomographic error of every profile and write an error database",
        description="Compute the tomographic error of every profile of PROFILES at each asterism "
                    "diameter and write the error database DB. Rerunning an interrupted build "
                    "resumes from DB.partial/.",
    )
    p.add_argument("profiles", metavar="PROFILES",
                   help="profile file (any supported format), a tomoscope database, or 'default'")
    p.add_argument("--out", required=True, metavar="DB", help="database file to write")
    p.add_argument("--asterisms", type=float, nargs="+", default=[1.0, 2.0, 4.0],
                   metavar="ARCMIN", help="asterism diameters in arcmin (default: 1 2 4)")
    p.add_argument("--system", metavar="FILE",
                   help="JSON system object (as in 'tomoscope tomo'); default: reference system")
    grp = p.add_mutually_exclusive_group()
    grp.add_argument("--workers", type=int, metavar="N", help="process-pool workers")
    grp.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                     help="Dask distributed scheduler to run the chunks on")
    p.add_argument("--chunk-size", type=int, default=dbbuild.DEFAULT_CHUNK_SIZE, metavar="N",
                   help=f"profiles per task (default {dbbuild.DEFAULT_CHUNK_SIZE})")
    p.add_argument("--layout", choices=("auto", "deflated", "stored"), default="auto",
                   help="database file layout: 'deflated' (compressed, half the size), 'stored' "
                   "(uncompressed, opened by memory map without reading every profile), or "
                   f"'auto': stored from {LARGE_DATABASE_PROFILES} profiles (default)")
    p.add_argument("--no-comparisons", action="store_true",
                   help="skip the comparison profiles (ESO 35-layer, categories, clusters)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
    cli_limits.add_flags(p)
    p.set_defaults(func=run)


def read_system(path: str | None) -> SystemConfig:
    """The system of ``--system FILE`` (the JSON ``system`` object of ``tomoscope tomo``,
    validated by the same models), or the reference system."""
    if path is None:
        return SystemConfig()
    try:
        data = decode_json(read_json_input(path, "--system"))
    except InvalidRequest as exc:
        raise CLIError(f"--system: {path}: not valid JSON: {exc.problems[0].msg}") from None
    if isinstance(data, dict) and isinstance(data.get("system"), dict) and len(data) == 1:
        data = data["system"]  # a file holding {"system": {...}} is accepted too
    if not isinstance(data, dict):
        raise CLIError(f"--system: {path}: must be a JSON object of system parameters")
    try:
        return build_system(SystemIn.model_validate(data), loc=())
    except ValidationError as exc:
        raise CLIError(f"--system: {path}: {from_validation_error(exc, root=('system',))}"
                       ) from None
    except InvalidRequest as exc:
        raise CLIError(f"--system: {path}: {exc}") from None


def read_profile_source(source: str) -> tuple[ProfileSet, dict[str, Any]]:
    """Profiles from ``default``, a tomoscope database, or a profile file; and a description."""
    if source == "default":
        return gen.generate_paranal(), {
            "profiles": "default", "generator": "tomoscope.atmosphere.generator.generate_paranal",
            "generator_version": gen.GENERATOR_VERSION, "seed": gen.DEFAULT_SEED,
            "n_nights": gen.DEFAULT_N_NIGHTS, "n_profiles": gen.DEFAULT_N_PROFILES}
    path = Path(source)
    if not path.exists():
        raise CLIError(f"PROFILES: no such file {source} (or give 'default')")
    is_zip = False
    if path.is_file():
        with open(path, "rb") as fh:
            is_zip = fh.read(4) == b"PK\x03\x04"
    if is_zip and path.suffix.lower() == ".npz":
        try:
            db = load_database(path, allow_stale=True)
        except DatabaseError as exc:
            raise CLIError(str(exc)) from exc
        return db.profiles, {"profiles": str(path), "format": "tomoscope-database"}
    # the readers (astropy among them) only when a file is read: not for `build default`
    from tomoscope.atmosphere.formats import read_profiles

    try:
        profiles, report = read_profiles(path)
    except (ValueError, OSError) as exc:  # ProfileFormatError is a ValueError naming row/column
        raise CLIError(str(exc)) from exc
    return profiles, {"profiles": str(path), "import_report": report.to_dict()}


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if not out.parent.is_dir() and str(out.parent):
        raise CLIError(f"--out: directory {out.parent} does not exist")
    check_out(out, {"PROFILES": None if args.profiles == "default" else args.profiles,
                    "--system": args.system})
    if args.workers is not None and args.workers < 1:
        raise CLIError(f"--workers: must be >= 1, got {args.workers}")
    if args.chunk_size < 1:
        raise CLIError(f"--chunk-size: must be >= 1, got {args.chunk_size}")
    system = read_system(args.system)
    for a in args.asterisms:
        try:
            system.replace(asterism_diameter_arcmin=a)
        except SystemConfigError as exc:
            raise CLIError(f"--asterisms: {exc}") from exc
    profiles, inputs = read_profile_source(args.profiles)
    inputs["system_file"] = args.system
    cli_limits.admit_build(profiles.heights_m, len(profiles), system, args.asterisms, args,
                           chunk_size=args.chunk_size)

    def log(msg: str) -> None:
        if not args.quiet:
            print(f"tomoscope build: {msg}", file=sys.stderr)

    rep = inputs.get("import_report")
    if isinstance(rep, dict):
        # what the import dropped or changed is said here too, not only stored
        log(f"read {rep.get('file')}: {rep.get('n_read')} profiles, kept {rep.get('n_kept')}, "
            f"dropped {rep.get('n_dropped')} {rep.get('dropped') or ''}, NaN bins set to 0: "
            f"{rep.get('n_nan_bins_zeroed')}")

    try:
        executor = dbbuild.make_executor(args.workers, args.scheduler)
    except (ValueError, ConnectionError, OSError) as exc:
        raise CLIError(str(exc)) from exc
    throttle = float(os.environ.get(THROTTLE_ENV, "0") or 0)
    workdir = out.with_name(out.name + ".partial")
    t0 = time.perf_counter()
    try:
        with dbbuild.terminal_progress(None if not args.quiet else _NoTTY()) as bar:
            said = [-1]

            def progress(done: int, total: int) -> None:
                if bar is not None:
                    bar(done, total)
                elif not args.quiet and total >= 20 * args.chunk_size:
                    # no terminal (a log file): one line every 5 % of a long build
                    step = int(20 * done / total)
                    if step > said[0]:
                        said[0] = step
                        log(f"{done} of {total} profiles ({100 * done / total:.0f} %, "
                            f"{time.perf_counter() - t0:.0f} s)")
                if throttle > 0 and done < total:
                    time.sleep(throttle)

            db = dbbuild.build_database(
                profiles, system, args.asterisms, chunk_size=args.chunk_size,
                executor=executor, progress=progress, workdir=workdir,
                comparisons=not args.no_comparisons, log=log, inputs=inputs)
    except ValueError as exc:  # bad profiles or system values; the message names the field
        raise CLIError(str(exc)) from exc
    finally:
        executor.close()
    compress = (args.layout == "deflated"
                or (args.layout == "auto" and len(db) < LARGE_DATABASE_PROFILES))
    try:
        save_database(db, out, compress=compress)
    except OSError as exc:  # a full disk, a read-only mount, a folder removed meanwhile
        raise CLIError(f"--out: cannot write {out}: {exc.strerror or exc} (the finished "
                       f"chunks are kept in {workdir})") from None
    shutil.rmtree(workdir, ignore_errors=True)
    log(f"wrote {out}: {len(db)} profiles x {len(db.asterisms_arcmin)} asterisms, "
        f"{len(db.comparisons)} comparison profiles, {time.perf_counter() - t0:.1f} s "
        f"({db.info['build']['executor']})")
    return 0


class _NoTTY:
    def isatty(self) -> bool:
        return False
