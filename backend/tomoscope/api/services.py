"""What the service calls below it: database files, the database build and the engine.

Kept in one place so the endpoints stay a few lines and the contracts with the lower layers are
visible at a glance.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from tomoscope import atomic
from tomoscope.atmosphere.io import ReadLimits, read_profiles
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.database import store
from tomoscope.database.build import build_database
from tomoscope.database.model import ErrorDatabase
from tomoscope.fourier.system import SystemConfig


def load_database_file(path: Path) -> tuple[ErrorDatabase, bool]:
    """Load a database file; returns ``(db, stale)``.

    A table computed by another engine version is still served (read-only use is what the
    store allows it for) but flagged ``stale`` in ``GET /databases``.
    """
    try:
        return store.load_database(path), False
    except store.StaleDatabaseError:
        return store.load_database(path, allow_stale=True), True


def save_database_file(db: ErrorDatabase, path: Path, *, compress: bool = True) -> None:
    """Write a database file atomically (the store writes a temp file and renames it)."""
    store.save_database(db, path, compress=compress)


def default_database_path() -> Path:
    return Path(store.default_database_path())


def database_suffix() -> str:
    """File-name suffix the store uses, so files written here look like the shipped one."""
    return default_database_path().suffix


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

    def chunks_done(done: int, total: int) -> None:
        if progress is not None:
            progress(min(max(done / total, 0.0), 1.0) if total else 1.0)

    return build_database(profiles, system, np.asarray(asterisms_arcmin, dtype=float),
                          progress=chunks_done, workdir=workdir)


def read_profile_file(path: Path, fmt: str | None, limits: ReadLimits | None = None
                      ) -> tuple[ProfileSet, dict[str, Any]]:
    """Read an uploaded profile file with the package's readers, bounded by ``limits`` while
    reading; returns the set and its report."""
    profiles, report = read_profiles(path, format=fmt, limits=limits)
    # Only JSON-native values reach the client.
    return profiles, json.loads(json.dumps(report.to_dict(), default=str))


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON to ``path`` atomically (:func:`tomoscope.atomic.write_json_atomic`)."""
    atomic.write_json_atomic(path, obj)
