"""What the commands check of the files they are given: a JSON input read within a bound, an
``--out`` that may be written without losing anything of the user's, and the error database of
``--db``."""

from __future__ import annotations

import argparse
import os
import stat
import sys
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from tomoscope.atomic import same_file
from tomoscope.cli.errors import CLIError

if TYPE_CHECKING:
    from tomoscope.database.model import ErrorDatabase

MAX_JSON_INPUT_BYTES = 256 * 2**20
"""Largest JSON request or system file a command reads (256 MiB)."""
_CHUNK = 1 << 20
_JSON_FIRST = b'{["-0123456789tfnNI'
"""Bytes a JSON value can begin with (NaN and Infinity too: the decoder names them itself)."""


def read_json_input(name: str, what: str, max_bytes: int = MAX_JSON_INPUT_BYTES) -> bytes:
    """The bytes of the JSON file ``name`` (``-``: standard input), read in chunks: more than
    ``max_bytes``, or a first character that no JSON value begins with (a device such as
    ``/dev/zero``, a binary file), is refused after the first chunk, naming ``what``; what is
    JSON but not what the command wants is the decoder's and the models' to name."""
    return read_bounded(name, what, max_bytes, json_only=True)


def read_bounded(name: str, what: str, max_bytes: int = MAX_JSON_INPUT_BYTES, *,
                 json_only: bool = False) -> bytes:
    """The bytes of ``name`` (``-``: standard input) read in chunks, refused past
    ``max_bytes`` (and, with ``json_only``, at a first byte no JSON value begins with)."""
    try:
        if name == "-":
            return _read_stream(os.fdopen(os.dup(0), "rb"), name, what, max_bytes, json_only)
        st = os.stat(name)
        if stat.S_ISDIR(st.st_mode):
            raise CLIError(f"{what}: {name} is a folder, not a JSON file")
        if stat.S_ISREG(st.st_mode) and st.st_size > max_bytes:
            raise CLIError(f"{what}: {name} has {st.st_size} bytes, more than the "
                           f"{max_bytes} bytes {'a JSON' if json_only else 'an'} input may have")
        return _read_stream(open(name, "rb"), name, what, max_bytes, json_only)
    except FileNotFoundError:
        raise CLIError(f"{what}: no such file {name}") from None
    except OSError as exc:
        raise CLIError(f"{what}: cannot read {name}: {exc.strerror or exc}") from None


def _read_stream(fh: BinaryIO, name: str, what: str, max_bytes: int,
                 json_only: bool) -> bytes:
    parts: list[bytes] = []
    size = 0
    with fh:
        while True:
            chunk = fh.read(_CHUNK)
            if not chunk:
                break
            if json_only and not parts:
                first = chunk.lstrip(b" \t\r\n\xef\xbb\xbf")[:1]
                if first and first not in _JSON_FIRST:
                    raise CLIError(f"{what}: {name}: not valid JSON (it begins with byte "
                                   f"{first!r}, which no JSON value begins with)")
            size += len(chunk)
            if size > max_bytes:
                raise CLIError(f"{what}: {name} holds more than the {max_bytes} bytes "
                               f"{'a JSON' if json_only else 'an'} input may have")
            parts.append(chunk)
    return b"".join(parts)


def check_out(out: str | os.PathLike[str], inputs: dict[str, str | None], *,
              folder_ok: bool = False) -> None:
    """Refuse an ``--out`` whose writing would lose something of the user's: one of the
    ``inputs`` (option name -> path given, same file by device and inode, so hard links and
    other spellings count), or an existing node that is not a regular file (a device such as
    ``/dev/null``, a FIFO; a folder unless ``folder_ok``). Raises :class:`CLIError`."""
    target = Path(out)
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise CLIError(f"--out: cannot use {out}: {exc.strerror or exc}") from None
    for option, given in inputs.items():
        if given is not None and given != "-" and same_file(target, given):
            raise CLIError(f"--out: {out} is the input {option} ({given}): writing it would "
                           "replace what is read; choose another file")
    if stat.S_ISDIR(st.st_mode):
        if not folder_ok:
            raise CLIError(f"--out: {out} is a folder")
        return
    if not stat.S_ISREG(st.st_mode):
        raise CLIError(f"--out: {out} is not a regular file (a device, a FIFO or a socket): "
                       "it is not replaced")


def add_database_option(parser: argparse.ArgumentParser) -> None:
    """The ``--db PATH`` option of the commands that read an error database."""
    parser.add_argument("--db", metavar="PATH",
                        help="error database file (default: the shipped one)")


def load_database_option(path: str | None, command: str) -> ErrorDatabase:
    """The error database ``--db`` names (default: the shipped one). A file that is not one is a
    ``CLIError``; a table computed by another engine version is read, with a warning on stderr
    (it is what the file says, but not silently)."""
    from tomoscope.database.store import DatabaseError, default_database_path, load_database
    from tomoscope.fourier import ENGINE_VERSION

    target = default_database_path() if path is None else path
    try:
        db = load_database(target, allow_stale=True)
    except (DatabaseError, OSError) as exc:
        raise CLIError(str(exc)) from exc
    if db.info.get("stale"):
        print(f"tomoscope {command}: warning: {target}: computed with engine version "
              f"{db.engine_version}, this is {ENGINE_VERSION}; the numbers may be outdated",
              file=sys.stderr)
    return db
