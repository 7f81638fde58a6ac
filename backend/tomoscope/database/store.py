"""Saving and loading error databases: one self-describing, checksummed ``.npz`` file.

File format (schema version 1)
------------------------------
A NumPy ``.npz`` archive (a zip of ``.npy`` members, deflate-compressed) readable with
``numpy.load(path, allow_pickle=False)``: no pickled objects, so loading a file from elsewhere
cannot run code. Members:

``tomoscope.header``
    UTF-8 JSON as a ``uint8`` array: ``format`` (always ``"tomoscope-error-database"``),
    ``schema_version``, ``engine_version``, ``tomoscope_version``, ``system``
    (:meth:`SystemConfig.to_dict`), ``build`` (time, inputs, executor ...), ``info``, the column
    names of the metadata and parameter tables, the comparison profiles' names/kinds/info, and
    ``arrays``: for every other member its dtype, shape and SHA-256, plus ``checksum``, the SHA-256
    over all of them in name order and over the rest of the header.
``profiles.heights_m`` (L,), ``profiles.cn2dh`` (P, L) in m^(1/3), optional
``profiles.wind_speed_m_s`` (P, L)
``meta.<column>``
    One array per metadata column (``id``, ``time``, ``night``, ``source`` and any extra);
    strings as fixed-width unicode.
``parameters.<column>``
    The integrated parameters (:meth:`ProfileSet.parameters` columns), float64.
``errors.asterisms_arcmin`` (A,), ``errors.total_nm`` / ``errors.tomography_nm`` /
``errors.noise_nm`` / optional ``errors.rel_error_estimate`` (P, A), float64, nm at λ.
``comparison.<i>.heights_m`` / ``.cn2dh`` / ``.total_nm`` / ``.tomography_nm`` / ``.noise_nm``
    The i-th comparison profile on its own altitude grid and its errors (1, A).

Stored (uncompressed) files are opened by memory map
----------------------------------------------------
``save_database(..., compress=False)`` writes every member *stored*, with its array data aligned
to 64 bytes inside the file (the ``.npy`` header of each member is padded to get there; any zip
or NumPy reader still reads it). :func:`load_database` maps such members read-only
(``numpy.memmap``) instead of reading them when the file is at least :data:`MMAP_MIN_BYTES` (or
``mmap=True``): a database of 10^6 profiles opens in a fraction of a second and only the pages
used are read. Stored files written otherwise (``numpy.savez``) are mapped too where a member's
data happens to be aligned, and read as usual where not.

A mapped open checks the zip layout, each member's ``.npy`` header against the header's dtype
and shape, its extent against the file size, the header checksum, and the SHA-256 of every
member except the profile arrays (``profiles.cn2dh``, ``profiles.wind_speed_m_s``), whose
checking would read every profile: :func:`verify_database` checks those too (``tomoscope
build`` and the service verify what they write; verification is for files from elsewhere).

Loading checks, in this order, that the file is a zip with the header (else *foreign*), that the
zip members are intact (else *truncated or damaged*), the schema version, the checksum, and the
engine version (else :class:`StaleDatabaseError`, which tools that only read can bypass with
``allow_stale=True``).
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope import __version__
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.atomic import atomic_write
from tomoscope.database.model import (
    SCHEMA_VERSION,
    ComparisonProfile,
    ErrorDatabase,
    ErrorTable,
)
from tomoscope.fourier import ENGINE_VERSION
from tomoscope.fourier.system import SystemConfig, SystemConfigError
from tomoscope.paths import data_dir

FORMAT_NAME = "tomoscope-error-database"
HEADER_MEMBER = "tomoscope.header"
SUPPORTED_SCHEMAS = (SCHEMA_VERSION,)
MMAP_MIN_BYTES = 64 * 1024 * 1024
"""A stored database file at least this large is memory-mapped by default."""
LARGE_DATABASE_PROFILES = 50_000
"""From this many profiles ``tomoscope build`` writes the database stored (memory-mappable)
unless told otherwise; below it, deflated (half the size)."""
_ALIGN = 64
_MAP_MIN_MEMBER_BYTES = 1 << 20
_UNVERIFIED_WHEN_MAPPED = ("profiles.cn2dh", "profiles.wind_speed_m_s")
DEFAULT_DATABASE_NAME = "default.npz"
"""File name of the shipped default database inside :func:`tomoscope.paths.data_dir`."""

_ZIP_MAGIC = b"PK\x03\x04"
_ERROR_KINDS = ("total_nm", "tomography_nm", "noise_nm")
# db.info keys set by load_database (or stored elsewhere in the header), not saved as info.
_TRANSIENT_INFO = ("build", "stale", "path", "tomoscope_version", "mapped")


class DatabaseError(ValueError):
    """A database file cannot be used: foreign, damaged, of an unknown schema, or inconsistent.

    ``path`` is the file concerned; the message names it.
    """

    def __init__(self, path: str | os.PathLike[str], message: str) -> None:
        super().__init__(f"{os.fspath(path)}: {message}")
        self.path = Path(path)


class StaleDatabaseError(DatabaseError):
    """The file's errors were computed by another engine version: they may no longer be right.

    Rebuild it with ``tomoscope build``, or load it with ``allow_stale=True`` to read it anyway.
    """

    def __init__(self, path: str | os.PathLike[str], file_version: str, current_version: str):
        super().__init__(
            path,
            f"stale error database: computed with engine version {file_version}, this is "
            f"{current_version}; rebuild it with 'tomoscope build' (or load with allow_stale=True "
            "to read it anyway)",
        )
        self.file_engine_version = file_version
        self.current_engine_version = current_version


def default_database_path() -> Path:
    """Path of the shipped default database (``data_dir() / "default.npz"``)."""
    return data_dir() / DEFAULT_DATABASE_NAME


# ---------------------------------------------------------------------------------------------
# saving
# ---------------------------------------------------------------------------------------------
def save_database(db: ErrorDatabase, path: str | os.PathLike[str], *,
                  compress: bool = True) -> Path:
    """Write ``db`` to ``path`` atomically (temporary file in the same directory, fsync, rename).

    Returns the path written. An existing file is replaced only once the new one is complete.
    ``compress=False`` writes the members stored, not deflated: about twice the size, and a
    tenth of the time (a server's job results, which a user waits for and nobody ships).
    """
    target = Path(path)
    arrays, header = _to_arrays(db)
    with atomic_write(target) as fh:
        _write_npz(fh, arrays, header, compress)
    return target


def _write_npz(fh: Any, arrays: dict[str, NDArray[Any]], header: dict[str, Any],
               compress: bool = True) -> None:
    header_bytes = json.dumps(header, sort_keys=True, default=_json_default).encode("utf-8")
    members: dict[str, Any] = {HEADER_MEMBER: np.frombuffer(header_bytes, dtype=np.uint8),
                               **arrays}
    if compress or not (hasattr(fh, "seekable") and fh.seekable()):
        (np.savez_compressed if compress else np.savez)(fh, **members)
    else:
        _write_stored_aligned(fh, members)


def _write_stored_aligned(fh: Any, members: Mapping[str, NDArray[Any]]) -> None:
    """An uncompressed ``.npz`` whose members' array data start on a 64-byte boundary of the
    file, so that :func:`load_database` can map them (``numpy.savez`` leaves them where the zip
    headers end)."""
    from numpy.lib import format as npformat

    with zipfile.ZipFile(fh, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, value in members.items():
            a = np.asarray(value)
            if a.dtype.hasobject:
                raise ValueError(f"{name}: object arrays cannot be stored")
            a = np.ascontiguousarray(a)
            info = zipfile.ZipInfo(name + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED
            info.file_size = a.nbytes + 4096  # an upper bound: decides zip64 before writing
            with zf.open(info, mode="w", force_zip64=a.nbytes > 1 << 30) as out:
                start = fh.tell()  # the local header is written: the member's data starts here
                d = npformat.header_data_from_array_1_0(a)
                text = repr({k: d[k] for k in sorted(d)}).encode("latin1")
                # magic (6) + version (2) + length (2) + text + padding + newline, ending aligned
                used = start + 10 + len(text) + 1
                text += b" " * ((-used) % _ALIGN) + b"\n"
                out.write(b"\x93NUMPY\x01\x00" + len(text).to_bytes(2, "little") + text)
                view = a.reshape(-1).view(np.uint8).data if a.size else memoryview(b"")
                step = 64 << 20
                for i in range(0, len(view), step):
                    out.write(view[i:i + step])


def _to_arrays(db: ErrorDatabase) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    p = db.profiles
    n = len(p)
    arrays: dict[str, NDArray[Any]] = {
        "profiles.heights_m": np.asarray(p.heights_m, dtype=np.float64),
        "profiles.cn2dh": np.asarray(p.cn2dh, dtype=np.float64),
    }
    if p.wind_speed_m_s is not None:
        arrays["profiles.wind_speed_m_s"] = np.asarray(p.wind_speed_m_s, dtype=np.float64)
    meta_columns = [str(c) for c in p.meta.columns]
    for col in meta_columns:
        arrays[f"meta.{col}"] = _column_array(p.meta[col])
    params = db.parameters
    if len(params) != n:
        raise ValueError(f"parameters: {len(params)} rows for {n} profiles")
    param_columns = [str(c) for c in params.columns]
    for col in param_columns:
        arrays[f"parameters.{col}"] = params[col].to_numpy(dtype=np.float64)
    _put_errors(arrays, "errors.", db.errors, n)
    comps = []
    for i, c in enumerate(db.comparisons):
        arrays[f"comparison.{i}.heights_m"] = np.asarray(c.heights_m, dtype=np.float64)
        arrays[f"comparison.{i}.cn2dh"] = np.asarray(c.cn2dh, dtype=np.float64)
        _put_errors(arrays, f"comparison.{i}.", c.errors, 1)
        comps.append({"name": c.name, "kind": c.kind, "info": c.info})
    digests = {name: _digest(a) for name, a in arrays.items()}
    header = {
        "format": FORMAT_NAME,
        "schema_version": int(db.schema_version),
        "engine_version": db.engine_version,
        "tomoscope_version": __version__,
        "system": db.system.to_dict(),
        "build": db.info.get("build", {}),
        "info": {k: v for k, v in db.info.items() if k not in _TRANSIENT_INFO},
        "n_profiles": n,
        "meta_columns": meta_columns,
        "parameter_columns": param_columns,
        "comparisons": comps,
        "arrays": {name: {"dtype": a.dtype.str, "shape": list(a.shape), "sha256": digests[name]}
                   for name, a in arrays.items()},
    }
    header["checksum"] = _overall_checksum(digests, header)
    return arrays, header


def _put_errors(arrays: dict[str, NDArray[Any]], prefix: str, t: ErrorTable, n_rows: int) -> None:
    ast = np.asarray(t.asterisms_arcmin, dtype=np.float64).reshape(-1)
    arrays[prefix + "asterisms_arcmin"] = ast
    for kind in _ERROR_KINDS:
        a = np.asarray(getattr(t, kind), dtype=np.float64).reshape(n_rows, ast.size)
        arrays[prefix + kind] = a
    if t.rel_error_estimate is not None:
        arrays[prefix + "rel_error_estimate"] = np.asarray(
            t.rel_error_estimate, dtype=np.float64).reshape(n_rows, ast.size)


def _column_array(col: pd.Series) -> NDArray[Any]:
    if pd.api.types.is_bool_dtype(col) or pd.api.types.is_numeric_dtype(col):
        return col.to_numpy()
    # Everything else (object, string, datetime) is kept as text: fixed-width unicode loads
    # without pickle. Missing values become empty strings, as in ProfileSet's convention.
    return col.astype(object).where(col.notna(), "").astype(str).to_numpy(dtype=str)


def _digest(a: NDArray[Any]) -> str:
    h = hashlib.sha256()
    h.update(f"{a.dtype.str}{a.shape}".encode())
    # the bytes as a view, not a copy (a 10^6-profile table is most of a GiB)
    h.update(np.ascontiguousarray(a).reshape(-1).view(np.uint8).data)
    return h.hexdigest()


def _overall_checksum(digests: Mapping[str, str], header: Mapping[str, Any]) -> str:
    """SHA-256 over the arrays' digests and the header itself (less its checksum field)."""
    h = hashlib.sha256()
    for name in sorted(digests):
        h.update(f"{name}={digests[name]};".encode())
    rest = {k: v for k, v in header.items() if k != "checksum"}
    h.update(json.dumps(rest, sort_keys=True, default=_json_default).encode("utf-8"))
    return h.hexdigest()


def _json_default(o: object) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# ---------------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------------
def read_header(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The JSON header of a database file, without loading or checking the arrays.

    Raises :class:`DatabaseError` when the file is missing, not a tomoscope database or its
    header is unreadable.
    """
    src = Path(path)
    with _open_npz(src) as npz:
        return _header(src, npz)


def load_database(path: str | os.PathLike[str], *, allow_stale: bool = False,
                  mmap: bool | None = None) -> ErrorDatabase:
    """Load and verify a database written by :func:`save_database`.

    Parameters
    ----------
    path : file to read.
    allow_stale : when True, a file computed by another engine version is returned (with
        ``info["stale"] = True``) instead of raising :class:`StaleDatabaseError`.
    mmap : map the stored members read-only instead of reading them (see the module's
        documentation); ``None`` maps a stored file of at least :data:`MMAP_MIN_BYTES`.
        ``info["mapped"]`` lists the members mapped.

    Raises
    ------
    DatabaseError
        The file is missing, foreign (not a tomoscope database), of an unknown schema version,
        truncated or damaged (zip or checksum), or internally inconsistent. The message names it.
    StaleDatabaseError
        The engine version differs from :data:`tomoscope.fourier.ENGINE_VERSION`.
    """
    src = Path(path)
    with _open_npz(src) as npz:
        header = _header(src, npz)
        schema = header.get("schema_version")
        if schema not in SUPPORTED_SCHEMAS:
            known = ", ".join(str(s) for s in SUPPORTED_SCHEMAS)
            raise DatabaseError(src, f"unknown database schema version {schema!r} (this "
                                     f"tomoscope {__version__} reads {known}); upgrade tomoscope")
        mapped = _mapped_members(src, header) if _wants_map(src, mmap) else {}
        arrays = _read_arrays(src, npz, header, mapped)
    engine_version = str(header.get("engine_version"))
    stale = engine_version != ENGINE_VERSION
    if stale and not allow_stale:
        raise StaleDatabaseError(src, engine_version, ENGINE_VERSION)
    try:
        db = _from_arrays(src, header, arrays)
    except DatabaseError:
        raise
    except SystemConfigError as exc:
        raise DatabaseError(src, f"system configuration: {exc}") from exc
    except (KeyError, ValueError, TypeError) as exc:
        raise DatabaseError(src, f"inconsistent database contents: {exc}") from exc
    if stale:
        db.info["stale"] = True
    if mapped:
        db.info["mapped"] = sorted(mapped)
    return db


def verify_database(path: str | os.PathLike[str]) -> None:
    """Check every member's checksum, the profile arrays included (a mapped open skips those);
    :class:`DatabaseError` naming the member when one differs."""
    src = Path(path)
    with _open_npz(src) as npz:
        header = _header(src, npz)
        # mapped members are hashed page by page, never held whole in memory
        _read_arrays(src, npz, header, _mapped_members(src, header), verify_all=True)


def _wants_map(src: Path, mmap: bool | None) -> bool:
    if mmap is not None:
        return bool(mmap)
    try:
        return src.stat().st_size >= MMAP_MIN_BYTES
    except OSError:
        return False


def _mapped_members(src: Path, header: Mapping[str, Any]) -> dict[str, NDArray[Any]]:
    """Read-only maps of the file's stored members whose data are aligned for their dtype.

    Members deflated or misaligned are left out (they are read as usual); a member whose
    ``.npy`` header disagrees with the database header, or that runs past the end of the
    file, is a :class:`DatabaseError`.
    """
    from numpy.lib import format as npformat

    expected = header.get("arrays")
    if not isinstance(expected, dict):
        return {}
    out: dict[str, NDArray[Any]] = {}
    size = src.stat().st_size
    with zipfile.ZipFile(src) as zf, open(src, "rb") as fh:
        for info in zf.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            spec = expected.get(name)
            if spec is None or info.compress_type != zipfile.ZIP_STORED:
                continue
            fh.seek(info.header_offset)
            local = fh.read(30)
            if len(local) < 30 or local[:4] != _ZIP_MAGIC:
                raise DatabaseError(src, f"truncated or damaged database file: member {name!r} "
                                         "has no local header")
            n_name = int.from_bytes(local[26:28], "little")
            n_extra = int.from_bytes(local[28:30], "little")
            fh.seek(info.header_offset + 30 + n_name + n_extra)
            try:
                version = npformat.read_magic(fh)
                read = (npformat.read_array_header_1_0 if version == (1, 0)
                        else npformat.read_array_header_2_0)
                shape, fortran, dtype = read(fh, max_header_size=1 << 20)
            except ValueError as exc:
                raise DatabaseError(src, f"damaged database file: member {name!r}: {exc}"
                                    ) from exc
            offset = fh.tell()
            if (dtype.hasobject or dtype.str != spec.get("dtype")
                    or list(shape) != list(spec.get("shape", []))):
                raise DatabaseError(src, f"damaged database file: member {name!r} is not the "
                                         "array its header lists")
            nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            if offset + nbytes > size:
                raise DatabaseError(src, f"truncated database file: member {name!r} runs past "
                                         "the end of the file")
            if nbytes < _MAP_MIN_MEMBER_BYTES or fortran or offset % max(dtype.alignment, 1):
                continue  # small members are read: a map each would cost more than it saves
            out[name] = np.memmap(src, dtype=dtype, mode="r", offset=offset, shape=shape)
    return out


class _NpzContext:
    def __init__(self, npz: Any) -> None:
        self.npz = npz

    def __enter__(self) -> Any:
        return self.npz

    def __exit__(self, *exc: object) -> None:
        self.npz.close()


def _open_npz(src: Path) -> _NpzContext:
    try:
        with open(src, "rb") as fh:
            magic = fh.read(4)
    except FileNotFoundError:
        raise DatabaseError(src, "no such database file") from None
    except IsADirectoryError:
        raise DatabaseError(src, "is a directory, not a database file") from None
    except OSError as exc:
        raise DatabaseError(src, f"cannot read: {exc.strerror or exc}") from exc
    if magic != _ZIP_MAGIC:
        raise DatabaseError(src, "not a tomoscope database (not a .npz/zip archive)")
    try:
        npz = np.load(src, allow_pickle=False)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        # It starts like a zip but its directory (at the end) is missing or broken: cut short.
        raise DatabaseError(src, f"truncated or damaged database file ({exc})") from exc
    return _NpzContext(npz)


def _header(src: Path, npz: Any) -> dict[str, Any]:
    if HEADER_MEMBER not in npz.files:
        raise DatabaseError(src, "not a tomoscope database (a .npz archive without a "
                                 f"'{HEADER_MEMBER}' member)")
    try:
        raw = npz[HEADER_MEMBER]
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
        raise DatabaseError(src, f"truncated or damaged database file: header unreadable "
                                 f"({exc})") from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise DatabaseError(src, "not a tomoscope database (header format is "
                                 f"{header.get('format') if isinstance(header, dict) else None!r})")
    return header


def _read_arrays(src: Path, npz: Any, header: dict[str, Any],
                 mapped: Mapping[str, NDArray[Any]],
                 verify_all: bool = False) -> dict[str, NDArray[Any]]:
    expected = header.get("arrays")
    if not isinstance(expected, dict):
        raise DatabaseError(src, "damaged database file: header has no array list")
    present = set(npz.files) - {HEADER_MEMBER}
    missing = sorted(set(expected) - present)
    if missing:
        raise DatabaseError(src, f"truncated or damaged database file: missing {missing[:3]}")
    arrays: dict[str, NDArray[Any]] = {}
    digests: dict[str, str] = {}
    for name, spec in expected.items():
        if name in mapped:
            a = mapped[name]
            if name in _UNVERIFIED_WHEN_MAPPED and not verify_all:
                # reading it to hash it is what mapping avoids; verify_database checks it
                arrays[name] = a
                digests[name] = str(spec.get("sha256"))
                continue
        else:
            try:
                a = npz[name]
            except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError) as exc:
                raise DatabaseError(src, f"truncated or damaged database file: member "
                                         f"{name!r} unreadable ({exc})") from exc
        d = _digest(a)
        if d != spec.get("sha256"):
            raise DatabaseError(src, f"damaged database file: checksum mismatch in {name!r}")
        arrays[name] = a
        digests[name] = d
    if _overall_checksum(digests, header) != header.get("checksum"):
        raise DatabaseError(src, "damaged database file: checksum mismatch (header or arrays "
                                 "changed since it was written)")
    return arrays


def _errors_from(arrays: Mapping[str, NDArray[Any]], prefix: str) -> ErrorTable:
    rel = arrays.get(prefix + "rel_error_estimate")
    return ErrorTable(
        asterisms_arcmin=arrays[prefix + "asterisms_arcmin"],
        total_nm=arrays[prefix + "total_nm"],
        tomography_nm=arrays[prefix + "tomography_nm"],
        noise_nm=arrays[prefix + "noise_nm"],
        rel_error_estimate=rel,
    )


def _from_arrays(src: Path, header: dict[str, Any],
                 arrays: Mapping[str, NDArray[Any]]) -> ErrorDatabase:
    meta = pd.DataFrame({c: arrays[f"meta.{c}"] for c in header["meta_columns"]})
    for c in meta.columns:
        if meta[c].dtype.kind == "U":
            meta[c] = meta[c].astype(object)
    if isinstance(arrays["profiles.cn2dh"], np.memmap):
        profiles = _mapped_profile_set(arrays, meta)
    else:
        profiles = ProfileSet(
            heights_m=arrays["profiles.heights_m"],
            cn2dh=arrays["profiles.cn2dh"],
            meta=meta,
            wind_speed_m_s=arrays.get("profiles.wind_speed_m_s"),
        )
    n = len(profiles)
    parameters = pd.DataFrame({c: arrays[f"parameters.{c}"] for c in header["parameter_columns"]})
    errors = _errors_from(arrays, "errors.")
    if len(parameters) != n or errors.total_nm.shape != (n, errors.asterisms_arcmin.size):
        raise DatabaseError(src, f"inconsistent database contents: {n} profiles but "
                                 f"{len(parameters)} parameter rows and an error table of "
                                 f"shape {errors.total_nm.shape}")
    comparisons = []
    for i, c in enumerate(header.get("comparisons", [])):
        comparisons.append(ComparisonProfile(
            name=str(c["name"]),
            kind=str(c["kind"]),
            heights_m=arrays[f"comparison.{i}.heights_m"],
            cn2dh=arrays[f"comparison.{i}.cn2dh"],
            errors=_errors_from(arrays, f"comparison.{i}."),
            info=dict(c.get("info") or {}),
        ))
    info = dict(header.get("info") or {})
    info["build"] = header.get("build", {})
    info["tomoscope_version"] = header.get("tomoscope_version")
    info["path"] = str(src)
    return ErrorDatabase(
        profiles=profiles,
        parameters=parameters,
        errors=errors,
        system=SystemConfig.from_dict(header["system"]),
        engine_version=str(header["engine_version"]),
        schema_version=int(header["schema_version"]),
        comparisons=comparisons,
        info=info,
    )


def _mapped_profile_set(arrays: Mapping[str, NDArray[Any]], meta: pd.DataFrame) -> ProfileSet:
    """A :class:`ProfileSet` over mapped arrays, without the per-value checks of its
    constructor (they would read every profile): the file was checked when it was written, and
    the shapes, the ids and the altitudes are checked here."""
    from tomoscope.atmosphere.profileset import META_COLUMNS

    heights = np.asarray(arrays["profiles.heights_m"], dtype=np.float64)
    cn2dh = arrays["profiles.cn2dh"]
    wind = arrays.get("profiles.wind_speed_m_s")
    if heights.ndim != 1 or cn2dh.ndim != 2 or cn2dh.shape[1] != heights.size:
        raise ValueError(f"profiles.cn2dh: shape {cn2dh.shape} for {heights.size} altitudes")
    if not (np.all(np.isfinite(heights)) and np.all(np.diff(heights) > 0)):
        raise ValueError("profiles.heights_m: altitudes must be finite and increasing")
    if wind is not None and wind.shape != cn2dh.shape:
        raise ValueError("profiles.wind_speed_m_s: must have the shape of cn2dh")
    missing = [c for c in META_COLUMNS if c not in meta.columns]
    if missing or len(meta) != cn2dh.shape[0]:
        raise ValueError(f"meta: {len(meta)} rows for {cn2dh.shape[0]} profiles, missing "
                         f"columns {missing}")
    meta = meta.reset_index(drop=True)
    meta["id"] = meta["id"].astype(str)
    dup = meta["id"].duplicated()
    if dup.any():
        raise ValueError(f"id: duplicate profile id {meta['id'][dup].iloc[0]!r}")
    ps = object.__new__(ProfileSet)
    ps.heights_m = heights
    ps.cn2dh = cn2dh
    ps.meta = meta
    ps.wind_speed_m_s = wind
    ps._id_index = None
    return ps


def database_bytes(db: ErrorDatabase) -> bytes:
    """The file contents :func:`save_database` would write, in memory (for HTTP downloads)."""
    arrays, header = _to_arrays(db)
    buf = io.BytesIO()
    _write_npz(buf, arrays, header)
    return buf.getvalue()
