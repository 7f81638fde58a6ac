"""Uploaded profile files: read with the package's readers (any format ``tomoscope import``
reads but the folders) into a new served database.

The client's file name never reaches the file system: the bytes go to a file named by the server
(a random id) in the state folder, which is removed once read.

A stop in the middle of an upload (SIGKILL included) can leave a partly received body in
``uploads/incoming`` or the temporary file of an unfinished database write; neither is ever
served (only complete ``upload-<id>`` files are), and both are deleted when the service starts
again. A stored upload cut short (by a full disk or a copy) is moved aside as
``<name>.damaged`` at start, with a warning naming it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tomoscope.api.jobs import remove_temporaries, stored_file
from tomoscope.api.registry import SERVED_NAME, DatabaseEntry, DatabaseRegistry
from tomoscope.atmosphere.formats import ReadLimits, read_profiles
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.database import store
from tomoscope.database.build import build_database
from tomoscope.database.model import ErrorDatabase, ErrorTable
from tomoscope.fourier import ENGINE_VERSION
from tomoscope.fourier.system import SystemConfig
from tomoscope.service import bounds, work
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.limits import Limits

log = logging.getLogger("tomoscope.api")

FITS_MAGIC = b"SIMPLE  ="


class UploadRejected(ValueError):
    """An upload the service refuses; ``row`` and ``column`` locate the problem in the file."""

    def __init__(self, message: str, row: int | None = None, column: str | int | None = None,
                 kind: str = "profile_file"):
        super().__init__(message)
        self.row = row
        self.column = column
        self.kind = kind


COMPRESSED_MAGIC = (b"\x1f\x8b", b"BZh")


def sniff_format(head: bytes, declared: str) -> str:
    """The format name the readers resolve (``csv``, ``fits``, ``ini`` or ``json``), from the
    declared format or the file's first bytes.

    gzip- and bzip2-compressed uploads are taken as FITS; the FITS reader decompresses them as
    a bounded stream (never more than its size limit) and refuses anything else.
    """
    if declared != "auto":
        return declared
    if head.startswith(FITS_MAGIC) or head.startswith(COMPRESSED_MAGIC):
        return "fits"
    text = head[:4096].decode("utf-8", errors="replace").lstrip("\ufeff")
    first = next((ln.strip() for ln in text.splitlines()
                  if ln.strip() and not ln.lstrip().startswith(("#", ";"))), "")
    if first.startswith("{"):
        return "json"
    if first.startswith("["):
        return "ini"
    return "csv"


class UploadStore:
    """Uploaded databases on disk (``<state>/uploads``), at most ``max_uploads`` kept."""

    def __init__(self, registry: DatabaseRegistry, state_dir: Path, max_uploads: int) -> None:
        self.registry = registry
        self.dir = state_dir / "uploads"
        self.tmp = self.dir / "incoming"
        self.tmp.mkdir(parents=True, exist_ok=True)
        self.max_uploads = max_uploads
        self._suffix = store.default_database_path().suffix
        self._lock = threading.Lock()
        self.recover()

    def recover(self) -> None:
        """Clear what an interrupted upload left behind; move damaged stored uploads aside.

        Called when the service starts, before any upload is received (a body being received
        now would be deleted too). Stored uploads are checked by their header only: that finds
        a file cut short without reading every array (the checksums are verified on loading).
        """
        for partial in self.tmp.iterdir():
            if partial.is_file():
                partial.unlink(missing_ok=True)
                log.info("removed the unfinished upload %s", partial.name)
        remove_temporaries(self.dir)
        for path in self.dir.glob(f"upload-*{self._suffix}"):
            try:
                store.read_header(path)
            except (store.DatabaseError, OSError) as exc:
                aside = path.with_name(path.name + ".damaged")
                os.replace(path, aside)
                log.warning("%s; moved aside to %s", str(exc).replace(str(path), path.name),
                            aside.name)

    def list_stored(self) -> None:
        """List every stored upload in ``GET /databases`` (loaded when asked for)."""
        for path in sorted(self.dir.glob(f"upload-*{self._suffix}")):
            db_id = path.name[: -len(self._suffix)] if self._suffix else path.name
            if self.resolve(db_id) is not None:
                self.registry.list_stored(db_id, path, "upload")

    def resolve(self, db_id: str) -> tuple[Path, str] | None:
        """File of an upload id (``upload-<hash>``), if it exists (:func:`stored_file`)."""
        path = stored_file(self.dir, db_id, "upload-", self._suffix)
        return None if path is None else (path, "upload")

    def incoming_path(self, fmt: str) -> Path:
        return self.tmp / f"{uuid.uuid4().hex}.{fmt}"

    def ingest(
        self,
        path: Path,
        fmt: str,
        *,
        max_profiles: int,
        max_layers: int,
        compute_up_to: int,
        system: SystemConfig,
        asterisms_arcmin: list[float],
        max_bytes: int = ReadLimits.max_bytes,
        limits: Limits | None = None,
        gate: Any = None,
    ) -> tuple[DatabaseEntry, dict[str, Any]]:
        """Read the file at ``path`` (removed afterwards) and register it as a new database.

        The reader stops at ``max_profiles`` profiles, ``max_layers`` altitude bins or
        ``max_bytes``, naming the row and column where it did. Uploads of at most
        ``compute_up_to`` profiles get their errors at once for ``system`` at
        ``asterisms_arcmin``, after the same work bound as a request of those profiles
        (``limits``); larger ones are served as profiles only until a job runs.
        """
        read_limits = ReadLimits(max_bytes=max_bytes, max_profiles=max_profiles,
                                 max_layers=max_layers)
        try:
            try:
                profiles, read = read_profiles(path, format=fmt, limits=read_limits)
            except ValueError as exc:
                raise UploadRejected(
                    _scrub(str(exc), path), getattr(exc, "row", None),
                    getattr(exc, "column", None) or getattr(exc, "keyword", None)
                ) from None
        finally:
            path.unlink(missing_ok=True)
        # only JSON-native values reach the client, and never the server's file name
        report = _scrub_obj(json.loads(json.dumps(read.to_dict(), default=str)), path)
        db_id = f"upload-{uuid.uuid4().hex[:16]}"
        if len(profiles) <= compute_up_to:
            with self._admitted(profiles, system, asterisms_arcmin, limits, gate):
                db = build_database(profiles, system, np.asarray(asterisms_arcmin, dtype=float))
        else:
            empty = np.zeros((len(profiles), 0))
            db = ErrorDatabase(
                profiles=profiles,
                parameters=profiles.parameters(),
                errors=ErrorTable(np.zeros(0), empty, empty.copy(), empty.copy()),
                system=system,
                engine_version=ENGINE_VERSION,
            )
        name = f"upload {db_id[7:15]}"
        db.info["upload"] = {"format": fmt, "report": report}
        db.info[SERVED_NAME] = name
        target = self.dir / f"{db_id}{self._suffix}"
        # Registered only once stored: an id answered is one a restart still serves. A write
        # that fails (a full disk) leaves nothing behind (the atomic writer removes its file)
        # and reaches the client as 507.
        store.save_database(db, target)
        entry = self.registry.add(DatabaseEntry(db_id, name, "upload", db, path=target))
        self._prune()
        return entry, report

    @contextlib.contextmanager
    def _admitted(self, profiles: ProfileSet, system: SystemConfig,
                  asterisms_arcmin: list[float], limits: Limits | None,
                  gate: Any) -> Iterator[None]:
        """The build an upload starts, bounded by the engine's plan of it (refused naming the
        layer or field that drives it) and its memory reserved in the server's gate."""
        if limits is None:
            yield
            return
        fields = bounds.Fields(system=("system",), heights=("heights_m",))
        try:
            est = work.build_check(profiles.heights_m, len(profiles), system, asterisms_arcmin,
                                   limits, fields, what="its error table")
        except InvalidRequest as exc:
            problem = exc.problems[0]
            loc = problem.loc
            column = None  # the altitude of the layer that drives the cost, as the file names it
            if len(loc) == 2 and loc[0] == "heights_m" and isinstance(loc[1], int):
                column = f"{float(profiles.heights_m[loc[1]]):g}"
            raise UploadRejected(problem.msg, None, column, problem.type) from None
        if gate is None:
            yield
            return
        with gate.reserve(est.bytes):
            yield

    def _prune(self) -> None:
        with self._lock:
            files = sorted(
                self.dir.glob(f"upload-*{self._suffix}"), key=lambda p: p.stat().st_mtime
            )
            for old in files[: max(0, len(files) - self.max_uploads)]:
                self.registry.remove(old.name[: -len(self._suffix)] if self._suffix else old.name)
                old.unlink(missing_ok=True)


def _scrub(text: str, path: Path) -> str:
    """Messages name the upload, never the server's file."""
    return text.replace(str(path), "upload").replace(path.name, "upload")


def _scrub_obj(obj: Any, path: Path) -> Any:
    if isinstance(obj, str):
        return _scrub(obj, path)
    if isinstance(obj, dict):
        return {k: _scrub_obj(v, path) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_scrub_obj(v, path) for v in obj]
    return obj
