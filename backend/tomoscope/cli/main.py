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
# ``func(args) -> int`` as the handler. A command line naming one command imports only its
# module (see COMMANDS): the others pull in scipy.stats, pandas or the web stack, seconds of
# start-up that `tomoscope tomo` in a script's loop should not pay. `tomoscope --help` (or no
# command, or an unknown one) imports none of them: it lists SUMMARIES, which
# tests/cli/test_main.py holds equal to the modules' own help lines.
SUBCOMMAND_MODULES = [
    "tomoscope.cli.serve",
    "tomoscope.cli.tomo",
    "tomoscope.cli.generate",
    "tomoscope.cli.build",
    "tomoscope.cli.export",
    "tomoscope.cli.table",
    "tomoscope.cli.report",
    "tomoscope.cli.select",
    "tomoscope.cli.warmup",
    "tomoscope.cli.tiptop",
]


COMMANDS = {
    "serve": "tomoscope.cli.serve",
    "tomo": "tomoscope.cli.tomo",
    "generate": "tomoscope.cli.generate",
    "import": "tomoscope.cli.generate",
    "build": "tomoscope.cli.build",
    "export": "tomoscope.cli.export",
    "table": "tomoscope.cli.table",
    "report": "tomoscope.cli.report",
    "select": "tomoscope.cli.select",
    "warm-up": "tomoscope.cli.warmup",
    "tiptop": "tomoscope.cli.tiptop",
}

SUMMARIES = {
    "serve": "serve the dashboard at / and the REST API at /api/v1",
    "tomo": "tomographic error of a JSON request, or of every profile of a profile file",
    "generate": "generate a synthetic Paranal-like profile database",
    "import": "read a profile file, print the import report, optionally convert it",
    "build": "compute the tomographic error of every profile and write an error database",
    "export": "write an error database's table or profiles as CSV on stdout",
    "table": "print the comparison table (database quartiles and comparison sets)",
    "report": "write a self-contained HTML report of all analyses",
    "select": "the representative single profiles and their percentile tracks",
    "warm-up": "compile the engine's kernels into numba's on-disk cache (run once after install)",
    "tiptop": "TipTop's full error budget, Strehl and PSF of a profile (the 'tiptop' extra)",
}
"""The one-line help of each command, for the command list of ``tomoscope --help``."""


def build_parser(command: str | None = None, full: bool = False) -> argparse.ArgumentParser:
    """The parser for a command line whose first word is ``command``: that command's module
    registered in full; any other first word (``--help``, none, a typo) gets the command list
    only, without importing a module, unless ``full`` asks for every module registered."""
    parser = argparse.ArgumentParser(
        prog="tomoscope",
        description="Tomographic error of laser-tomography AO over turbulence-profile databases.",
    )
    parser.add_argument("--version", action="version", version=f"tomoscope {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    if command in COMMANDS:
        importlib.import_module(COMMANDS[command]).register(sub)
    elif full:
        for name in SUBCOMMAND_MODULES:
            importlib.import_module(name).register(sub)
    else:
        for name, text in SUMMARIES.items():
            sub.add_parser(name, help=text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CLIError as exc:
        print(f"tomoscope {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        # A full disk, a read-only mount, a missing folder, a closed pipe: the user's to fix.
        print(f"tomoscope {args.command}: error: {os_error_text(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"tomoscope {args.command}: interrupted", file=sys.stderr)
        return 130


def os_error_text(exc: OSError) -> str:
    """``strerror: filename`` of an OSError, one line."""
    what = exc.strerror or str(exc) or type(exc).__name__
    name = exc.filename
    return f"{what}: {name}" if name else what


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
