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
    from tomoscope.fourier.request import RequestError, evaluate_requests

    try:
        if args.file == "-":
            text = sys.stdin.read()
        else:
            with open(args.file, encoding="utf-8") as fh:
                text = fh.read()
    except OSError as exc:
        raise CLIError(f"cannot read {args.file}: {exc.strerror}") from None
    try:
        # NaN and Infinity parse to floats so that the validator can name the field
        obj = json.loads(text)
    except ValueError as exc:
        raise CLIError(f"request: invalid JSON: {exc}") from None
    try:
        answer = evaluate_requests(obj)
    except RequestError as exc:
        raise CLIError(str(exc)) from None
    json.dump(answer, sys.stdout, indent=args.indent)
    sys.stdout.write("\n")
    return 0
