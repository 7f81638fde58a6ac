"""``tomoscope tomo [FILE|-]``: the tomographic error of the profile(s) of a JSON request."""

from __future__ import annotations

import argparse
import json
import sys

from tomoscope.cli.errors import CLIError
from tomoscope.cli.files import read_json_input


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "tomo",
        help="tomographic error of one profile (or a list) given as JSON",
        description=(
            'Reads {"profile": {"heights_m": [...], "cn2dh": [...]}, "system": {...}} (or a list '
            "of them) from FILE or standard input and prints the errors as JSON. See DESIGN.md "
            "section 6 for the fields."
        ),
    )
    p.add_argument("file", nargs="?", default="-", help="request file, or - for standard input")
    p.add_argument("--indent", type=int, default=None, help="pretty-print with this indent")
    p.add_argument("--max-requests", type=_positive_int, default=None, metavar="N",
                   help="longest list accepted (default 100, the web API's limit)")
    p.add_argument("--max-seconds", type=_positive_float, default=None, metavar="S",
                   help="longest estimated evaluation accepted (default 20, the web API's)")
    p.set_defaults(func=run)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {n}")
    return n


def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not x > 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return x


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from tomoscope.service import tomography
    from tomoscope.service.errors import InvalidRequest
    from tomoscope.service.jsonio import decode_json
    from tomoscope.service.limits import DEFAULT_LIMITS

    limits = DEFAULT_LIMITS
    if args.max_requests is not None:
        limits = dataclasses.replace(limits, max_profiles_per_request=args.max_requests)
    if args.max_seconds is not None:
        limits = dataclasses.replace(limits, max_request_seconds=args.max_seconds)

    data = read_json_input(args.file, "FILE")
    try:
        parsed = tomography.parse(decode_json(data), limits)
        answer = tomography.answer(parsed, tomography.evaluate(parsed))
    except InvalidRequest as exc:
        hint = {"too_long": " (--max-requests raises it)",
                "work_limit": " (--max-seconds raises it)"}
        kind = exc.problems[0].type
        extra = hint.get(kind, "") if exc.problems[0].loc == () else ""
        raise CLIError(f"{exc}{extra}") from None
    try:
        # json.dumps encodes in C (json.dump to a stream runs the pure-Python encoder)
        sys.stdout.write(json.dumps(answer, indent=args.indent))
        sys.stdout.write("\n")
        sys.stdout.flush()
    except OSError as exc:  # a closed pipe, a full disk behind a redirection
        raise CLIError(f"cannot write the answer: {exc.strerror or exc}") from None
    return 0
