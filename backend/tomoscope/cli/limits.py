"""The work limits of a command: the machine's, overridable by flags and the environment.

A command runs on the user's own machine: its engine work is held to the memory available
now and to no count or time limit (:meth:`tomoscope.service.limits.Limits.for_machine`);
``--max-memory`` and ``--max-seconds`` (or ``TOMOSCOPE_MAX_REQUEST_MEMORY_BYTES`` and
``TOMOSCOPE_MAX_REQUEST_SECONDS``) set tighter or looser ones.
"""

from __future__ import annotations

import argparse
from typing import Any

from tomoscope.cli.errors import CLIError

_UNITS = {"": 1, "k": 1024, "m": 1024**2, "g": 1024**3, "t": 1024**4}


def parse_bytes(text: str) -> int:
    """``512M``, ``2G``, ``1.5g``, ``1000000`` (bytes); an ``iB``/``B`` suffix is allowed."""
    raw = text.strip().lower().removesuffix("ib").removesuffix("b")
    unit = raw[-1:] if raw[-1:] in _UNITS and raw[-1:] else ""
    try:
        value = float(raw[: len(raw) - len(unit)] if unit else raw)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a size: {text!r} (say 512M or 2G)") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a size > 0, got {text}")
    return int(value * _UNITS[unit])


def _seconds(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return x


def add_flags(p: argparse.ArgumentParser, seconds: bool = True) -> None:
    p.add_argument("--max-memory", type=parse_bytes, default=None, metavar="SIZE",
                   help="largest estimated engine memory accepted, e.g. 2G (default: the "
                        "memory available on this machine)")
    if seconds:
        p.add_argument("--max-seconds", type=_seconds, default=None, metavar="S",
                       help="longest estimated evaluation accepted (default: no limit)")


def machine_limits(args: Any) -> Any:
    """The command's limits (``tomoscope.service.limits.Limits``)."""
    from tomoscope.service.limits import Limits

    try:
        return Limits.for_machine(getattr(args, "max_memory", None),
                                  getattr(args, "max_seconds", None))
    except ValueError as exc:  # a malformed TOMOSCOPE_MAX_REQUEST_* value
        raise CLIError(f"TOMOSCOPE_MAX_REQUEST_*: {exc}") from None


def admit_build(heights_m: Any, n_profiles: int, system: Any, asterisms_arcmin: Any,
                args: Any = None, chunk_size: int | None = None,
                heights_field: str = "PROFILES", system_field: str = "--system") -> None:
    """Refuse (:class:`CLIError`, exit 2) before anything is allocated a build the engine's
    plan says is over the machine's limits, naming what drives it and what would fit."""
    from tomoscope.service import bounds, work
    from tomoscope.service.errors import InvalidRequest

    fields = bounds.Fields(system=(system_field,), heights=(heights_field, "heights_m"),
                           asterisms=("--asterisms",))
    try:
        work.build_check(heights_m, n_profiles, system, asterisms_arcmin, machine_limits(args),
                         fields, chunk_size=chunk_size)
    except InvalidRequest as exc:
        raise CLIError(f"{exc} (--max-memory or --max-seconds raise the limits)") from None
