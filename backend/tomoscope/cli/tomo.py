"""``tomoscope tomo [FILE|-]``: the tomographic error of the profile(s) of a JSON request."""

from __future__ import annotations

import argparse
import json
import sys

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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tomoscope.service import tomography
    from tomoscope.service.errors import InvalidRequest
    from tomoscope.service.jsonio import decode_json

    try:
        if args.file == "-":
            data = sys.stdin.buffer.read()
        else:
            with open(args.file, "rb") as fh:
                data = fh.read()
    except OSError as exc:
        raise CLIError(f"cannot read {args.file}: {exc.strerror or exc}") from None
    try:
        parsed = tomography.parse(decode_json(data))
        answer = tomography.answer(parsed, tomography.evaluate(parsed))
    except InvalidRequest as exc:
        raise CLIError(str(exc)) from None
    try:
        json.dump(answer, sys.stdout, indent=args.indent)
        sys.stdout.write("\n")
        sys.stdout.flush()
    except OSError as exc:  # a closed pipe, a full disk behind a redirection
        raise CLIError(f"cannot write the answer: {exc.strerror or exc}") from None
    return 0
