"""``tomoscope tomo [FILE|-]``: the tomographic error of a JSON request or of a profile file.

Two inputs, one answer each:

- a JSON request ``{"profile": {...}, "system": {...}}`` or a list of them (the body of
  ``POST /api/v1/tomography``): answered by one result object, or a list in the same order;
- a profile file of any format the importers read (``tomoscope import``): answered by a list,
  one result per profile (and per asterism diameter), each with the profile's ``id``. The system
  is the one the file states (a TipTop ini's telescope, zenith, outer scale, guide stars...; a
  download's FITS header or JSON ``system``), else the reference system; ``--system`` overrides
  it. What was taken from the file and what was left out is reported on standard error.

``--asterisms 1 2 4`` answers every request or profile at each diameter (arcmin).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Any

from tomoscope.cli import limits as cli_limits
from tomoscope.cli.errors import CLIError
from tomoscope.cli.files import read_bounded

_SNIFF_BYTES = 1 << 16
_INI_SECTION = re.compile(rb"^\[[A-Za-z_][A-Za-z0-9_ ]*\]\s*$")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "tomo",
        help="tomographic error of a JSON request, or of every profile of a profile file",
        description=(
            'FILE is a JSON request {"profile": {"heights_m": [...], "cn2dh": [...]}, '
            '"system": {...}} (or a list of them), answered by the errors as JSON (one object, '
            "or a list in order); or a profile file of any format `tomoscope import` reads "
            "(Stereo-SCIDAR text, CSV, FITS, TipTop ini, JSON as `tomoscope import --out` and "
            "the API's download write it), answered by a list with one object per profile and "
            "asterism, each with the profile's id, for the system the file states (a TipTop "
            "ini's, a FITS or JSON download's; the reference system otherwise). What was "
            "taken from the file is reported on standard error. Fields: docs/api.md#tomography, "
            "their ranges docs/api.md#limits; the model and its outputs: docs/design.md#outputs."
        ),
    )
    p.add_argument("file", nargs="?", default="-",
                   help="request or profile file (or a folder of TipTop ini files or of "
                   "Stereo-SCIDAR nights), or - for standard input")
    p.add_argument("--asterisms", type=_asterism, nargs="+", default=None, metavar="ARCMIN",
                   help="answer at each of these asterism diameters (arcmin), e.g. 1 2 4 "
                   "(default: the request's, or the file's)")
    p.add_argument("--system", type=_system_json, default=None, metavar="JSON",
                   help="overrides of the system for a profile file, as the request's system "
                   'object, e.g. \'{"n_lgs": 4, "zenith_deg": 30}\'; they win over the file\'s')
    p.add_argument("--input-format", default=None, metavar="FORMAT",
                   help="format of a profile file (default: detected), one of "
                   "`tomoscope import --input-format`'s")
    p.add_argument("--quiet", action="store_true",
                   help="no report of what was read from a profile file")
    p.add_argument("--indent", type=int, default=None, help="pretty-print with this indent")
    p.add_argument("--max-requests", type=_positive_int, default=None, metavar="N",
                   help="longest list accepted (default: no limit)")
    cli_limits.add_flags(p)
    p.set_defaults(func=run)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def _asterism(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 <= x < float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return x


def _system_json(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("must be a JSON object of system fields")
    return value


def _read_input(name: str) -> bytes | None:
    """The bytes to sort a request from a profile file by: standard input (read within the
    bound of a JSON input), FILE when it is small (its first 64 KiB are all of it) or opens as
    JSON does; None for a folder or a larger file that does not (the profile readers read it
    from its path, within their own bounds)."""
    if name == "-":
        return read_bounded(name, "FILE")
    if os.path.isdir(name):
        return None
    try:
        with open(name, "rb") as fh:
            head = fh.read(_SNIFF_BYTES)
    except OSError as exc:
        raise CLIError(f"cannot read {name}: {exc.strerror or exc}") from None
    if len(head) < _SNIFF_BYTES:
        return head
    if not _opens_as_json(head):
        return None
    return read_bounded(name, "FILE")


def _opens_as_json(head: bytes) -> bool:
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    first_line = text.split(b"\n", 1)[0].strip()
    return not text or (text[:1] in (b"{", b"[") and not _INI_SECTION.match(first_line))


def is_request(data: bytes) -> tuple[bool, Any]:
    """Whether ``data`` is meant as a JSON request, and its decoded value when it decodes.

    A JSON object with ``heights_m`` and no ``profile`` is a profile file (the tool's own JSON);
    text that does not decode is a request gone wrong if it opens as JSON does (``{``, ``[``
    other than an ini section header) or is empty, and a profile file otherwise.
    """
    from tomoscope.service.errors import InvalidRequest
    from tomoscope.service.jsonio import decode_json

    if data.startswith((b"SIMPLE  =", b"\x1f\x8b", b"BZh")):
        return False, None
    try:
        value = decode_json(data)
    except InvalidRequest:
        return _opens_as_json(data), None
    if isinstance(value, dict) and "heights_m" in value and "profile" not in value:
        return False, value
    return True, value


def run(args: argparse.Namespace) -> int:
    data = _read_input(args.file)
    request = False
    if data is not None and args.input_format is None:
        request, _ = is_request(data)
    answer = _run_request(args, data) if request and data is not None else _run_file(args, data)
    try:
        # json.dumps encodes in C (json.dump to a stream runs the pure-Python encoder)
        sys.stdout.write(json.dumps(answer, indent=args.indent))
        sys.stdout.write("\n")
        sys.stdout.flush()
    except OSError as exc:  # a closed pipe, a full disk behind a redirection
        raise CLIError(f"cannot write the answer: {exc.strerror or exc}") from None
    return 0


def _limits(args: argparse.Namespace) -> Any:
    """The machine's limits (not the web server's), with the list bound of ``--max-requests``."""
    import dataclasses

    limits = cli_limits.machine_limits(args)
    if args.max_requests is not None:
        limits = dataclasses.replace(limits, max_profiles_per_request=args.max_requests)
    return limits


def _with_asterisms(obj: Any, asterisms: list[float]) -> list[Any]:
    """Every request of ``obj`` at each diameter, request by request."""
    items = obj if isinstance(obj, list) else [obj]
    out = []
    for item in items:
        for a in asterisms:
            if isinstance(item, dict) and isinstance(item.get("system", {}), dict | None):
                system = dict(item.get("system") or {})
                system["asterism_diameter_arcmin"] = a
                out.append({**item, "system": system})
            else:
                out.append(item)  # refused by the parser, naming it
    return out


def _run_request(args: argparse.Namespace, data: bytes) -> Any:
    from tomoscope.service import tomography
    from tomoscope.service.errors import InvalidRequest
    from tomoscope.service.jsonio import decode_json

    if args.system is not None:
        raise CLIError("--system: goes with a profile file; a request carries its own system")
    limits = _limits(args)
    try:
        obj = decode_json(data)
        if args.asterisms:
            obj = _with_asterisms(obj, args.asterisms)
        parsed = tomography.parse(obj, limits)
        return tomography.answer(parsed, tomography.evaluate(parsed))
    except InvalidRequest as exc:
        hint = {"too_long": " (--max-requests raises it)",
                "work_limit": " (--max-memory or --max-seconds raise it)"}
        kind = exc.problems[0].type
        extra = hint.get(kind, "") if exc.problems[0].loc == () or kind == "work_limit" else ""
        raise CLIError(f"{exc}{extra}") from None


def _read_file(args: argparse.Namespace, data: bytes | None) -> Any:
    from tomoscope.atmosphere.formats.common import ProfileFormatError
    from tomoscope.service.profile_files import read_profile_file

    if args.file != "-":
        try:
            return read_profile_file(args.file, args.input_format)
        except (ProfileFormatError, ValueError, OSError) as exc:
            raise CLIError(str(exc)) from None
    assert data is not None
    # the readers take a path: standard input becomes the file "stdin" (its profile's id)
    with tempfile.TemporaryDirectory(prefix="tomoscope-") as folder:
        path = Path(folder) / "stdin"
        path.write_bytes(data)
        try:
            return read_profile_file(path, args.input_format)
        except (ProfileFormatError, ValueError, OSError) as exc:
            raise CLIError(str(exc).replace(str(path), "standard input")) from None


def _say(lines: list[str]) -> None:
    for line in lines:
        print(f"tomoscope tomo: {line}", file=sys.stderr)


def _run_file(args: argparse.Namespace, data: bytes | None) -> list[dict[str, Any]]:
    from tomoscope.database.build import terminal_progress
    from tomoscope.fourier.sizing import PROFILE_CHUNK
    from tomoscope.service import tomography
    from tomoscope.service.errors import InvalidRequest, dotted

    pf = _read_file(args, data)
    name = "standard input" if args.file == "-" else args.file
    report = pf.report
    lines = [f"{name}: {pf.format}, {len(pf.ids)} profiles of {pf.heights_m.size} layers"]
    if report is not None and report.n_dropped:
        lines += [f"dropped, {why}: {n}" for why, n in report.dropped.items()]
    if report is not None:
        lines += [f"guessed: {g}" for g in report.guessed]
    lines += [f"system: {t}" for t in pf.taken] or [
        "system: the file states none; the reference system" + (
            " with --system" if args.system else "")]
    lines += [f"not taken: {t}" for t in pf.ignored]
    if args.system:
        lines.append(f"system: {', '.join(sorted(args.system))} from --system")
    asterisms = args.asterisms or pf.asterisms_arcmin
    if args.asterisms:
        lines.append(f"asterisms: {', '.join(f'{a:g}' for a in asterisms)} arcmin from "
                     "--asterisms")
    if not args.quiet:
        _say(lines)

    limits = _limits(args)
    cli_system = dict(args.system or {})
    n_ast = len(asterisms) if asterisms else 1
    total = len(pf.ids) * n_ast
    if limits.max_profiles_per_request is not None and total > limits.max_profiles_per_request:
        raise CLIError(f"{total} profiles × asterisms, more than --max-requests "
                       f"{limits.max_profiles_per_request}")
    h = pf.heights_m.tolist()

    def source(field: str) -> str:
        if field in cli_system:
            return "--system"
        if field == "asterism_diameter_arcmin" and args.asterisms:
            return "--asterisms"
        return pf.sources.get(field, "the system")

    estimates: dict[tuple[Any, ...], Any] = {}
    items: list[tomography.Parsed] = []
    keys: list[tuple[str, float | None]] = []
    for i, pid in enumerate(pf.ids):
        system = {**pf.systems[i], **cli_system}
        profile = {"heights_m": h, "cn2dh": pf.cn2dh[i].tolist()}
        for a in (asterisms or [None]):
            if a is not None:
                system = {**system, "asterism_diameter_arcmin": a}
            obj = {"profile": profile, "system": system}
            try:
                items.append(tomography.parse_one(obj, limits, estimates=estimates))
            except InvalidRequest as exc:
                prob = exc.problems[0]
                if prob.loc[:1] == ("system",) and len(prob.loc) > 1:
                    field = str(prob.loc[1])
                    given = json.dumps(system.get(field))
                    raise CLIError(f"{name}: {source(field)}: {field} = {given}: "
                                   f"{prob.msg}") from None
                raise CLIError(f"{name}: profile {pid!r}: {dotted(prob.loc)}: {prob.msg}"
                               ) from None
            keys.append((pid, a))
    secs = tomography.ParsedList(items, many=True).estimated_seconds
    if secs > limits.max_request_seconds:
        raise CLIError(f"about {secs:.3g} s to evaluate, over --max-seconds "
                       f"{limits.max_request_seconds:g}")
    results: list[Any] = []
    with terminal_progress(desc="tomographic error") as bar:
        # the engine's chunk of (profile, asterism) requests at a time: progress after each
        for start in range(0, len(items), PROFILE_CHUNK):
            chunk = tomography.ParsedList(items[start:start + PROFILE_CHUNK], many=True)
            results.extend(tomography.evaluate(chunk))
            if bar is not None and len(items) > PROFILE_CHUNK:
                bar(min(start + PROFILE_CHUNK, len(items)), len(items))
    return [{"id": pid, **r.model_dump(mode="json")}
            for (pid, _), r in zip(keys, results, strict=True)]
