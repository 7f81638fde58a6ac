"""What the service calls below it: database files, the database build and the engine.

Kept in one place so the endpoints stay a few lines and the contracts with the lower layers are
visible at a glance. Imports are done on use: the web layer must start (and say clearly what is
missing) even while a lower layer is absent from an installation.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.database.model import ErrorDatabase
from tomoscope.fourier.system import SystemConfig


def load_database_file(path: Path) -> tuple[ErrorDatabase, bool]:
    """Load a database file; returns ``(db, stale)``.

    A table computed by another engine version is still served (read-only use is what the
    store allows it for) but flagged ``stale`` in ``GET /databases``.
    """
    from tomoscope.database import store

    stale_error = getattr(store, "StaleDatabaseError", None)
    try:
        return store.load_database(path), False
    except Exception as exc:
        if stale_error is not None and isinstance(exc, stale_error):
            return store.load_database(path, allow_stale=True), True
        raise


def save_database_file(db: ErrorDatabase, path: Path) -> None:
    """Write a database file atomically (the store writes a temp file and renames it)."""
    from tomoscope.database import store

    store.save_database(db, path)


def default_database_path() -> Path:
    from tomoscope.database import store

    return Path(store.default_database_path())


def database_suffix() -> str:
    """File-name suffix the store uses, so files written here look like the shipped one."""
    try:
        return default_database_path().suffix or ".db"
    except ImportError:
        return ".db"


class Cancelled(Exception):
    """Raised from a progress callback to stop a build that was cancelled."""


def build_error_database(
    profiles: ProfileSet,
    system: SystemConfig,
    asterisms_arcmin: list[float],
    *,
    progress: Callable[[float], None] | None = None,
    workdir: Path | None = None,
) -> ErrorDatabase:
    """Errors of every profile for ``system`` through the database build code.

    ``progress(fraction)`` is called as chunks finish; it may raise :class:`Cancelled` to stop.
    ``workdir`` keeps finished chunks so an interrupted build resumes.
    """
    from tomoscope.database.build import build_database

    def _progress(*args: Any, **kwargs: Any) -> None:
        if progress is None:
            return
        progress(_fraction(args, kwargs))

    kwargs: dict[str, Any] = {"progress": _progress}
    if workdir is not None:
        kwargs["workdir"] = workdir
    return build_database(profiles, system, np.asarray(asterisms_arcmin, dtype=float), **kwargs)


def _fraction(args: tuple[Any, ...], kwargs: dict[str, Any]) -> float:
    """Progress as a fraction from ``(done, total)``, ``(fraction,)`` or keyword forms."""
    done = kwargs.get("done", args[0] if args else 0.0)
    total = kwargs.get("total", args[1] if len(args) > 1 else None)
    try:
        frac = float(done) / float(total) if total else float(done)
    except (TypeError, ValueError, ZeroDivisionError):
        return 0.0
    return min(max(frac, 0.0), 1.0)


def read_profile_file(path: Path, fmt: str | None) -> tuple[ProfileSet, dict[str, Any]]:
    """Read an uploaded profile file with the package's readers; returns the set and its report."""
    from tomoscope.atmosphere.io import read_profiles

    profiles, report = read_profiles(path, format=fmt)
    return profiles, _report_dict(report)


def _report_dict(report: Any) -> dict[str, Any]:
    if report is None:
        return {}
    if hasattr(report, "to_dict"):
        raw = report.to_dict()
    elif hasattr(report, "__dataclass_fields__"):
        import dataclasses

        raw = dataclasses.asdict(report)
    elif isinstance(report, dict):
        raw = report
    else:
        return {"summary": str(report)}
    # Only JSON-native values reach the client (and never a server-side path).
    return json.loads(json.dumps(raw, default=str))


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to ``path`` atomically: temp file in the same folder, fsync, rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(obj, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
