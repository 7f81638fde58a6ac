"""The ``tomoscope`` command: one sub-command per module of this package."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from tomoscope import __version__
from tomoscope.cli.errors import CLIError

__all__ = ["CLIError", "build_parser", "main"]

# Each module defines ``register(subparsers)``, which adds its sub-command(s) and sets
# ``func(args) -> int`` as the handler.
SUBCOMMAND_MODULES = [
    "tomoscope.cli.serve",
    "tomoscope.cli.tomo",
    "tomoscope.cli.generate",
    "tomoscope.cli.build",
    "tomoscope.cli.export",
    "tomoscope.cli.table",
    "tomoscope.cli.report",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tomoscope",
        description="Tomographic error of laser-tomography AO over turbulence-profile databases.",
    )
    parser.add_argument("--version", action="version", version=f"tomoscope {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        print(f"tomoscope {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tomoscope {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
