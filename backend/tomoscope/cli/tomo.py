"""``tomoscope tomo [FILE|-]``: the tomographic error of the profile(s) of a JSON request."""

from __future__ import annotations

import argparse
import json
import sys

from tomoscope.cli import limits as cli_limits
from tomoscope.cli.errors import CLIError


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


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from tomoscope.service import tomography
    from tomoscope.service.errors import InvalidRequest
    from tomoscope.service.jsonio import decode_json

    limits = cli_limits.machine_limits(args)  # the machine's, not the web server's
    if args.max_requests is not None:
        limits = dataclasses.replace(limits, max_profiles_per_request=args.max_requests)

    try:
        if args.file == "-":
            data = sys.stdin.buffer.read()
        else:
            with open(args.file, "rb") as fh:
                data = fh.read()
    except OSError as exc:
        raise CLIError(f"cannot read {args.file}: {exc.strerror or exc}") from None
    try:
        parsed = tomography.parse(decode_json(data), limits)
        answer = tomography.answer(parsed, tomography.evaluate(parsed))
    except InvalidRequest as exc:
        hint = {"too_long": " (--max-requests raises it)",
                "work_limit": " (--max-memory or --max-seconds raise it)"}
        kind = exc.problems[0].type
        extra = hint.get(kind, "") if exc.problems[0].loc == () or kind == "work_limit" else ""
        raise CLIError(f"{exc}{extra}") from None
    try:
        # json.dumps encodes in C (json.dump to a stream runs the pure-Python encoder)
        sys.stdout.write(json.dumps(answer, indent=args.indent))
        sys.stdout.write("\n")
        sys.stdout.flush()
    except OSError as exc:  # a closed pipe, a full disk behind a redirection
        raise CLIError(f"cannot write the answer: {exc.strerror or exc}") from None
    return 0
