"""Atomic file writes: a reader sees either the old file or the complete new one, never a part.

Standard library only, so that every layer (profile files, error databases, reports, the
service's records) uses it.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO


class NotARegularFile(OSError):
    """The path to write is something else than a regular file (a device, a FIFO, a socket):
    renaming over it would replace that node, so nothing is written."""


_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process's umask, read without changing it where the system says it (Linux's
    ``/proc/self/status``); elsewhere set and restored at once, under a lock."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _target_of(path: str | os.PathLike[str]) -> tuple[Path, int]:
    """The file a write to ``path`` replaces (a symbolic link is followed: the link stays, its
    target is written) and the permission bits the new file gets: those of the file it
    replaces, else what the umask gives a new file."""
    target = Path(path)
    try:
        st = os.stat(target)  # follows links
    except FileNotFoundError:
        if target.is_symlink():  # a dangling link: write where it points
            target = Path(os.path.realpath(target))
        return target, 0o666 & ~current_umask()
    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise NotARegularFile(f"{kind}: writing would replace it", str(path))
    if target.is_symlink():
        target = Path(os.path.realpath(target))
    return target, stat.S_IMODE(st.st_mode)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str]) -> Iterator[BinaryIO]:
    """Open a temporary file next to ``path`` for binary writing; on success it replaces ``path``.

    The temporary file lives in the same directory (so ``os.replace`` is a rename on one file
    system, atomic on POSIX), is flushed and fsync'ed before the rename, and the directory is
    fsync'ed after it so the rename itself survives a crash. On any exception (a full disk
    included) the temporary file is removed and ``path`` is left untouched.

    ``path`` must be a regular file or not exist (:class:`NotARegularFile` otherwise, raised
    before anything is written, and checked again just before the rename); a symbolic link is
    followed. The new file has the mode of the one it replaces, or the umask's for a new file
    (``tempfile.mkstemp`` alone would make it 0600).
    """
    target, mode = _target_of(path)
    parent = target.parent if str(target.parent) else Path(".")
    fd, tmp_name = tempfile.mkstemp(dir=parent, prefix=f".{target.name}.", suffix=".tmp")
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            with contextlib.suppress(OSError):  # a file system without modes (some mounts)
                os.fchmod(fh.fileno(), mode)
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _target_of(target)  # what is there now is still a file to replace
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    _fsync_dir(parent)


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> None:
    """``obj`` as JSON in ``path``, atomically (:func:`atomic_write`); the folder is created."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    data = json.dumps(obj).encode("utf-8")
    with atomic_write(p) as fh:
        fh.write(data)


def same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    """Whether two paths name the same existing file (same device and inode: hard links,
    symbolic links and other spellings of one path included)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _fsync_dir(directory: Path) -> None:
    # Directories cannot be opened for fsync on every platform (Windows); the rename is still
    # atomic there, only its durability across a power cut is weaker.
    try:
        dfd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)
