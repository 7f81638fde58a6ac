"""Resuming a build: finished chunks written atomically beside a manifest of the inputs' digest.

Running the same build again reads the finished chunks and computes only the rest; when the
manifest does not match the inputs the old chunks are deleted and the build starts over (the
``log`` callback says so). Results are written by the calling process only, so Dask workers
need no shared file system.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.atomic import atomic_write
from tomoscope.database.executors import RESULT_KINDS as _RESULT_KINDS
from tomoscope.database.executors import Task
from tomoscope.fourier import ENGINE_VERSION
from tomoscope.fourier.system import SystemConfig

LogCallback = Callable[[str], None]
MANIFEST_NAME = "manifest.json"
MANIFEST_FORMAT = "tomoscope-build-partial"


def inputs_digest(profiles: ProfileSet, system: SystemConfig, asterisms_arcmin: ArrayLike,
                  *, chunk_size: int, rtol: float) -> str:
    """SHA-256 of everything a build's numbers depend on (and of the chunking)."""
    h = hashlib.sha256()
    for a in (profiles.heights_m, profiles.cn2dh, np.asarray(asterisms_arcmin, dtype=np.float64)):
        arr = np.ascontiguousarray(a, dtype=np.float64)
        h.update(f"{arr.shape}".encode())
        h.update(arr.tobytes())
    h.update("\0".join(profiles.ids.tolist()).encode())
    h.update(json.dumps({"system": system.to_dict(), "engine": ENGINE_VERSION,
                         "chunk_size": chunk_size, "rtol": rtol}, sort_keys=True).encode())
    return h.hexdigest()


def _chunk_path(workdir: Path, index: int) -> Path:
    return workdir / f"chunk-{index:05d}.npz"


class ResumeDir:
    """The resume directory: manifest + one ``chunk-NNNNN.npz`` per finished chunk."""

    def __init__(self, workdir: Path, digest: str, manifest: dict[str, Any], log: LogCallback):
        self.workdir = workdir
        self.digest = digest
        self.manifest = manifest
        self.log = log

    def prepare(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        path = self.workdir / MANIFEST_NAME
        old = None
        if path.exists():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                old = None
        if isinstance(old, dict) and old.get("inputs_sha256") == self.digest:
            return
        stale = sorted(self.workdir.glob("chunk-*.npz"))
        if old is not None or stale:
            self.log(f"resume directory {self.workdir} holds a build of different inputs "
                     f"({len(stale)} chunks): starting over")
        for p in stale:
            p.unlink()
        with atomic_write(path) as fh:
            fh.write(json.dumps(self.manifest, indent=1, sort_keys=True).encode("utf-8"))

    def load(self, task: Task, n_ast: int) -> dict[str, NDArray[np.float64]] | None:
        path = _chunk_path(self.workdir, task.index)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                ok = (str(z["inputs_sha256"]) == self.digest
                      and int(z["start"]) == task.start and int(z["stop"]) == task.stop)
                out = {k: np.asarray(z[k], dtype=np.float64) for k in _RESULT_KINDS}
        except Exception as exc:  # any damage: recompute the chunk rather than trust it
            self.log(f"{path}: unreadable ({exc}); computing it again")
            return None
        if not ok or any(a.shape != (task.stop - task.start, n_ast) for a in out.values()):
            self.log(f"{path}: does not belong to this build; computing it again")
            return None
        return out

    def store(self, task: Task, result: dict[str, NDArray[np.float64]]) -> None:
        members: dict[str, Any] = {"inputs_sha256": np.array(self.digest),
                                   "start": np.array(task.start), "stop": np.array(task.stop),
                                   **result}
        with atomic_write(_chunk_path(self.workdir, task.index)) as fh:
            np.savez(fh, **members)
