"""The databases the service knows: the default one, job results and uploads.

An entry wraps an :class:`~tomoscope.database.model.ErrorDatabase` with what the endpoints need
again and again (sorted errors for percentiles, parsed times, the JSON bytes of the whole table),
computed once per database. Databases are immutable once registered, so the caches never go stale.
Answers built from a database (its table as JSON, comparisons, analyses) are kept in the
entry's :attr:`DatabaseEntry.cache`: a part of the registry's one
:class:`~tomoscope.cache.MemoryCache`, so that all databases together stay within its bound.
"""

from __future__ import annotations

import gzip
import hashlib
import itertools
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pandas as pd
from numpy.typing import NDArray

from tomoscope.analysis.distribution import percentile_of
from tomoscope.cache import CacheView, MemoryCache
from tomoscope.database.model import ErrorDatabase
from tomoscope.database.store import DatabaseError

log = logging.getLogger("tomoscope.api")

DEFAULT_ID = "default"
DEFAULT_CACHE_BYTES = 256 * 1024 * 1024
"""Bound of the answers kept for the databases of one registry (``Settings.cache_max_bytes``)."""
_SERIAL = itertools.count()
SERVED_NAME = "served_name"
"""Key of ``ErrorDatabase.info`` holding the name a stored database is listed under."""


def _own_cache() -> CacheView:
    return MemoryCache(DEFAULT_CACHE_BYTES).view(next(_SERIAL))


def finite_list(values: NDArray[np.float64] | Any) -> list[Any]:
    """A float array as a JSON-ready (nested) list, NaN and infinities as ``None``."""
    arr = np.asarray(values, dtype=float)
    finite = np.isfinite(arr)
    if finite.all():
        return list(arr.tolist())
    obj = arr.astype(object)
    obj[~finite] = None
    return list(obj.tolist())


def asterism_key(value: float) -> str:
    """Key of an asterism diameter in JSON objects: ``1``, ``2``, ``0.5`` (as ``tomo_nm_<Θ>``)."""
    return f"{float(value):g}"


@dataclass
class DatabaseEntry:
    """One served database and its per-database caches."""

    id: str
    name: str
    source: str  # "default", "job" or "upload"
    db: ErrorDatabase
    path: Path | None = None
    stale: bool = False
    cache: CacheView = field(default_factory=_own_cache, repr=False)
    """Answers built from this database (an entry outside a registry has a cache of its own)."""
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def is_default(self) -> bool:
        return self.id == DEFAULT_ID

    @property
    def has_errors(self) -> bool:
        return self.db.errors.asterisms_arcmin.size > 0

    @cached_property
    def sorted_total_nm(self) -> NDArray[np.float64]:
        """Total errors sorted along the profiles, shape (P, A): percentiles by binary search."""
        return np.sort(self.db.errors.total_nm, axis=0)

    def percentile(self, asterism_index: int, value: NDArray[np.float64] | float) -> NDArray[Any]:
        """Percentile (0-100) of error values in this database's distribution at one asterism.

        The mid-rank definition of :func:`~tomoscope.analysis.distribution.percentile_of`.
        """
        return percentile_of(self.sorted_total_nm[:, asterism_index], value)

    @cached_property
    def parameter_rows(self) -> list[dict[str, float | None]]:
        """Integrated parameters per profile as JSON-ready dicts (NaN as None), built once."""
        p = self.parameters
        cols = [c for c in ("r0_m", "seeing_arcsec", "theta0_arcsec", "heff_m", "gl_fraction",
                            "tau0_ms") if c in p.columns]
        values = {c: finite_list(p[c].to_numpy()) for c in cols}
        return [{c: values[c][i] for c in cols} for i in range(len(p))]

    @cached_property
    def total_rows(self) -> list[dict[str, float | None]]:
        """Total error per profile keyed by asterism (``{"1": ..., "2": ...}``), built once."""
        keys = [asterism_key(a) for a in self.db.errors.asterisms_arcmin]
        cols = [finite_list(self.db.errors.total_nm[:, j]) for j in range(len(keys))]
        return [{k: cols[j][i] for j, k in enumerate(keys)} for i in range(len(self.db))]

    @cached_property
    def meta_rows(self) -> list[tuple[str, str, str]]:
        meta = self.db.profiles.meta
        return list(zip(meta["id"].astype(str), meta["time"].fillna("").astype(str),
                        meta["night"].fillna("").astype(str), strict=True))

    @cached_property
    def parameters(self) -> pd.DataFrame:
        return self.db.parameters.reset_index(drop=True)

    @cached_property
    def times(self) -> pd.Series:
        """Profile times as UTC timestamps (NaT where absent or unparsable)."""
        return pd.to_datetime(
            self.db.profiles.meta["time"], utc=True, errors="coerce", format="ISO8601"
        )

    @cached_property
    def fingerprint(self) -> str:
        """Hash of what the errors of a new system would be computed from: the profiles."""
        h = hashlib.sha256()
        h.update(np.ascontiguousarray(self.db.profiles.heights_m, dtype="<f8").tobytes())
        h.update(np.ascontiguousarray(self.db.profiles.cn2dh, dtype="<f8").tobytes())
        h.update("\n".join(self.db.profiles.ids.tolist()).encode())
        return h.hexdigest()

    def summary(self) -> dict[str, Any]:
        db = self.db
        return {
            "id": self.id,
            "name": self.name,
            "n_profiles": len(db),
            "n_layers": int(db.profiles.heights_m.size),
            "asterisms_arcmin": db.errors.asterisms_arcmin.tolist(),
            "system": db.system.to_dict(),
            "engine_version": db.engine_version,
            "is_default": self.is_default,
            "source": self.source,
            "has_errors": self.has_errors,
            "stale": self.stale,
        }

    def table_payload(self) -> dict[str, Any]:
        """Columnar arrays of every profile: the one request the dashboard draws from."""
        db, p, meta = self.db, self.parameters, self.db.profiles.meta
        errs = db.errors
        keys = [asterism_key(a) for a in errs.asterisms_arcmin]
        return {
            "database": self.id,
            "n_profiles": len(db),
            "ids": meta["id"].astype(str).tolist(),
            "time": meta["time"].fillna("").astype(str).tolist(),
            "night": meta["night"].fillna("").astype(str).tolist(),
            "r0_m": finite_list(p["r0_m"].to_numpy()),
            "seeing_arcsec": finite_list(p["seeing_arcsec"].to_numpy()),
            "theta0_arcsec": finite_list(p["theta0_arcsec"].to_numpy()),
            "heff_m": finite_list(p["heff_m"].to_numpy()),
            "gl_fraction": finite_list(p["gl_fraction"].to_numpy()),
            "tau0_ms": finite_list(p["tau0_ms"].to_numpy()) if "tau0_ms" in p else None,
            "asterisms_arcmin": errs.asterisms_arcmin.tolist(),
            "total_nm": {k: finite_list(errs.total_nm[:, i]) for i, k in enumerate(keys)},
            "tomography_nm": {k: finite_list(errs.tomography_nm[:, i]) for i, k in enumerate(keys)},
            "noise_nm": {k: finite_list(errs.noise_nm[:, i]) for i, k in enumerate(keys)},
        }

    def _table(self) -> tuple[bytes, bytes, str]:
        def build() -> tuple[bytes, bytes, str]:
            # orjson and gzip level 1: the first look at every what-if result waits for this
            # encoding, worth a few per cent more bytes
            raw = orjson.dumps(self.table_payload())
            return (raw, gzip.compress(raw, compresslevel=1, mtime=0),
                    '"' + hashlib.sha256(raw).hexdigest()[:32] + '"')

        return self.cache.get_or_compute("table", build)

    def table_bytes(self, gzipped: bool) -> bytes:
        """The table as JSON bytes (and gzip-compressed), built once: later requests cost a copy."""
        raw, gz, _ = self._table()
        return gz if gzipped else raw

    @property
    def table_etag(self) -> str:
        """The table's ETag (a hash of its JSON: the same after it was rebuilt)."""
        return self._table()[2]

    # -- large databases: aggregates over every profile, points decimated ----------------------
    def _sorted_column(self, name: str) -> NDArray[np.float64]:
        def build() -> NDArray[np.float64]:
            v = self.parameters[name].to_numpy(dtype=float)
            return np.sort(v[np.isfinite(v)])

        return self.cache.get_or_compute(("sorted", name), build)  # type: ignore[no-any-return]

    def parameter_percentile(self, name: str, value: NDArray[np.float64]) -> NDArray[Any]:
        """Mid-rank percentile (as :meth:`percentile`) of parameter values among every
        profile's (NaN stays NaN)."""
        return percentile_of(self._sorted_column(name), value)

    def stratified_rows(self, n_points: int,
                        among: NDArray[np.intp] | None = None) -> NDArray[np.intp]:
        """At most ``n_points`` rows, evenly spaced in the order of the total error at the
        middle asterism (the first and the last included): the subset's error distribution is
        the database's to 1/n_points. ``among`` restricts the choice to those rows."""
        rows = np.arange(len(self.db)) if among is None else np.asarray(among, dtype=np.intp)
        if rows.size <= n_points:
            return rows
        errs = self.db.errors.total_nm
        mid = (errs.shape[1] - 1) // 2 if errs.shape[1] else None
        if mid is None:
            order = rows
        else:
            key = np.asarray(errs[rows, mid], dtype=float)
            order = rows[np.argsort(key, kind="stable")]
        pick = np.unique(np.round(np.linspace(0, order.size - 1, n_points)).astype(np.intp))
        return np.sort(order[pick])

    def points_payload(self, rows: NDArray[np.intp], *, complete: bool) -> dict[str, Any]:
        """The table's columns at ``rows`` (a subset), with each row's percentiles among every
        profile (errors per asterism, r0, θ0, h̄, ground fraction) and ``rows`` themselves."""
        db, p, meta = self.db, self.parameters, self.db.profiles.meta
        errs = db.errors
        keys = [asterism_key(a) for a in errs.asterisms_arcmin]
        rows = np.asarray(rows, dtype=np.intp)

        def at(a: Any) -> NDArray[np.float64]:
            return np.asarray(a[rows], dtype=float)

        total = {k: at(errs.total_nm[:, i]) for i, k in enumerate(keys)}
        par = {c: p[c].to_numpy()[rows] for c in ("r0_m", "seeing_arcsec", "theta0_arcsec",
                                                  "heff_m", "gl_fraction")}
        return {
            "database": self.id,
            "n_profiles": len(db),
            "n_points": int(rows.size),
            "decimated": not complete,
            "rows": rows.tolist(),
            "ids": meta["id"].to_numpy()[rows].astype(str).tolist(),
            "time": meta["time"].iloc[rows].fillna("").astype(str).tolist(),
            "night": meta["night"].iloc[rows].fillna("").astype(str).tolist(),
            **{c: finite_list(v) for c, v in par.items()},
            "tau0_ms": finite_list(p["tau0_ms"].to_numpy()[rows]) if "tau0_ms" in p else None,
            "asterisms_arcmin": errs.asterisms_arcmin.tolist(),
            "total_nm": {k: finite_list(v) for k, v in total.items()},
            "tomography_nm": {k: finite_list(at(errs.tomography_nm[:, i]))
                              for i, k in enumerate(keys)},
            "noise_nm": {k: finite_list(at(errs.noise_nm[:, i])) for i, k in enumerate(keys)},
            "percentiles": {
                "total_nm": {k: finite_list(self.percentile(i, total[k]))
                             for i, k in enumerate(keys)},
                **{c: finite_list(self.parameter_percentile(c, par[c]))
                   for c in ("r0_m", "theta0_arcsec", "heff_m", "gl_fraction")},
            },
        }

    def histograms(self, units: str = "nm", kind: str = "total") -> list[dict[str, Any]]:
        """Per asterism, the histogram of every profile's error (``units``: nm or the Strehl
        ratio in band J, H or K): equal bins over [min, max], their number by the
        Freedman-Diaconis rule clamped to [10, 80] (the dashboard's own), the counts, the
        median and quartiles, and for each bin the profile nearest its centre."""
        def build() -> list[dict[str, Any]]:
            errs = self.db.errors
            arr = errs.of_kind(kind)
            ids = self.db.profiles.ids
            return [dict(histogram_of(np.asarray(arr[:, i], dtype=float), units, ids),
                         asterism_arcmin=float(a))
                    for i, a in enumerate(errs.asterisms_arcmin)]

        return self.cache.get_or_compute(("histograms", units, kind),  # type: ignore[no-any-return]
                                         build)


BANDS_NM = {"J": 1250.0, "H": 1650.0, "K": 2200.0}
"""Science bands of the Strehl ratios (central wavelengths, nm), as in the dashboard."""


def in_units(error_nm: NDArray[np.float64], units: str) -> NDArray[np.float64]:
    """Errors in nm, or as Strehl ratios in a band (Maréchal: exp(-(2π σ/λ)²))."""
    if units == "nm":
        return error_nm
    lam = BANDS_NM[units]
    return np.asarray(np.exp(-((2.0 * np.pi * error_nm / lam) ** 2)))


def fd_bins(sorted_finite: NDArray[np.float64]) -> int:
    """Freedman-Diaconis bin count clamped to [10, 80] (10 when the spread is zero)."""
    n = sorted_finite.size
    if n < 2:
        return 10
    q1, q3 = np.quantile(sorted_finite, [0.25, 0.75])
    iqr, span = q3 - q1, sorted_finite[-1] - sorted_finite[0]
    if not (iqr > 0 and span > 0):
        return 10
    return int(max(10, min(80, round(span / (2.0 * iqr / np.cbrt(n))))))


def histogram_of(error_nm: NDArray[np.float64], units: str,
                 ids: NDArray[Any]) -> dict[str, Any]:
    """One histogram of :meth:`DatabaseEntry.histograms` (bins as the dashboard bins a column:
    ``min(n - 1, floor((v - lo) / width))``)."""
    v = in_units(error_nm, units)
    finite = np.isfinite(v)
    s = np.sort(v[finite])
    if s.size == 0:
        return {"units": units, "n": 0, "edges": [], "counts": [], "median": None,
                "quartiles": [None, None, None], "representative": []}
    nbins = fd_bins(s)
    lo, hi = float(s[0]), float(s[-1])
    if hi == lo:
        hi = lo + 1.0
    width = (hi - lo) / nbins
    edges = lo + width * np.arange(nbins + 1)
    rows = np.flatnonzero(finite)
    b = np.minimum(nbins - 1, np.floor((v[rows] - lo) / width).astype(np.intp))
    counts = np.bincount(b, minlength=nbins)
    centres = lo + width * (np.arange(nbins) + 0.5)
    dist = np.abs(v[rows] - centres[b])
    order = np.lexsort((dist, b))  # by bin, nearest the centre first
    first = order[np.r_[True, b[order][1:] != b[order][:-1]]]
    rep: list[str | None] = [None] * nbins
    for r in first:
        rep[int(b[r])] = str(ids[rows[r]])
    q = np.quantile(s, [0.25, 0.5, 0.75])
    return {"units": units, "n": int(s.size), "edges": edges.tolist(),
            "counts": counts.astype(int).tolist(), "median": float(q[1]),
            "quartiles": [float(x) for x in q], "representative": rep}


def file_memory_bytes(path: Path) -> int:
    """Memory a database file takes once loaded: its arrays' uncompressed sizes (an npz is a
    zip of arrays, each entry's size in its header) but those it maps, or the file's size."""
    import zipfile

    from tomoscope.database.store import MMAP_MIN_BYTES

    try:
        mapped = path.stat().st_size >= MMAP_MIN_BYTES
        with zipfile.ZipFile(path) as zf:
            # a large stored file is memory-mapped: its big stored members take no memory
            # until read, and then the system's page cache, which it can take back
            return int(sum(i.file_size for i in zf.infolist()
                           if not (mapped and i.compress_type == zipfile.ZIP_STORED
                                   and i.file_size >= 1 << 20)))
    except (OSError, zipfile.BadZipFile, ValueError):
        try:
            return int(path.stat().st_size)
        except OSError:
            return 0


class DatabaseRegistry:
    """Thread-safe map from database id to entry, loading files lazily.

    ``loader(path)`` reads a database file (``tomoscope.database.store.load_database``); ``resolver
    (id)`` returns the file of an id not yet loaded (job results and uploads on disk), or None.
    At most ``max_loaded`` non-default databases stay in memory (least recently used go first;
    they are read again from their file when asked for).
    """

    def __init__(
        self,
        loader: Callable[[Path], tuple[ErrorDatabase, bool]],
        resolver: Callable[[str], tuple[Path, str] | None] | None = None,
        max_loaded: int = 16,
        cache: MemoryCache | None = None,
    ) -> None:
        self.cache = cache if cache is not None else MemoryCache(DEFAULT_CACHE_BYTES)
        self._loader = loader
        self._resolver = resolver
        self._entries: OrderedDict[str, DatabaseEntry] = OrderedDict()
        self._summaries: dict[str, dict[str, Any]] = {}
        self._lock = threading.RLock()
        self._max_loaded = max_loaded
        self.gate: Any = None
        """The server's memory gate (``tomoscope.service.admission.MemoryGate``), once made."""

    def add(self, entry: DatabaseEntry) -> DatabaseEntry:
        """Register ``entry`` (replacing one of the same id); its answers go to this registry's
        cache from now on."""
        if entry.cache.cache is not self.cache:
            entry.cache = self.cache.view(next(_SERIAL))
        with self._lock:
            old = self._entries.get(entry.id)
            if old is not None and old is not entry:
                old.cache.clear()
            self._entries[entry.id] = entry
            self._entries.move_to_end(entry.id)
            self._summaries[entry.id] = entry.summary()
            self._evict()
        if self.gate is not None:  # over the memory ceiling: the least recently used out
            self.gate.make_room(0)
        return entry

    def add_file(self, db_id: str, path: Path, name: str, source: str) -> DatabaseEntry:
        gate = self.gate
        if gate is not None:  # room for it: least recently used databases out first
            gate.make_room(file_memory_bytes(path))
        db, stale = self._loader(path)
        name = str(db.info.get(SERVED_NAME) or name)
        return self.add(DatabaseEntry(db_id, name, source, db, path=path, stale=stale))

    def list_stored(self, db_id: str, path: Path, source: str) -> bool:
        """List a stored database (a job result or an upload kept from an earlier run) in
        :meth:`summaries` from its header, without loading it (it is loaded when asked for).
        False, with a warning, for a file whose header does not read."""
        try:
            summary = stored_summary(db_id, path, source)
        except (DatabaseError, OSError, KeyError, TypeError, ValueError) as exc:
            log.warning("stored database %s not listed: %s", path.name,
                        str(exc).replace(str(path), path.name))
            return False
        with self._lock:
            self._summaries.setdefault(db_id, summary)
        return True

    def get(self, db_id: str) -> DatabaseEntry | None:
        with self._lock:
            entry = self._entries.get(db_id)
            if entry is not None:
                self._entries.move_to_end(db_id)
                return entry
        if self._resolver is None:
            return None
        found = self._resolver(db_id)
        if found is None:
            return None
        path, source = found
        return self.add_file(db_id, path, name=db_id, source=source)

    def remove(self, db_id: str) -> None:
        with self._lock:
            entry = self._entries.pop(db_id, None)
            self._summaries.pop(db_id, None)
        if entry is not None:
            entry.cache.clear()

    def summaries(self) -> list[dict[str, Any]]:
        """What ``GET /databases`` lists: every database registered so far, loaded or not."""
        with self._lock:
            return list(self._summaries.values())

    def evict_one(self) -> bool:
        """Drop the least recently used loaded database that can be read again from its file
        (never the default one), and the answers kept for it; False when there is none (the
        memory gate's evictor: ``tomoscope.service.admission``)."""
        with self._lock:
            for k, e in self._entries.items():
                if not e.is_default and e.path is not None:
                    entry = self._entries.pop(k)
                    break
            else:
                return False
        entry.cache.clear()
        return True

    def _evict(self) -> None:
        # The default database never leaves memory; others can be read again from their file.
        others = [k for k, e in self._entries.items() if not e.is_default and e.path is not None]
        while len(others) > self._max_loaded:
            entry = self._entries.pop(others.pop(0), None)
            if entry is not None:
                entry.cache.clear()


def stored_summary(db_id: str, path: Path, source: str) -> dict[str, Any]:
    """What :meth:`DatabaseEntry.summary` says of a database file, from its header and its
    (small) asterism array, without reading the tables."""
    from tomoscope.database import store
    from tomoscope.fourier import ENGINE_VERSION

    header = store.read_header(path)
    shapes = header["arrays"]
    with np.load(path, allow_pickle=False) as npz:
        asterisms = np.asarray(npz["errors.asterisms_arcmin"], dtype=float).reshape(-1)
    info = header.get("info") or {}
    return {
        "id": db_id,
        "name": str(info.get(SERVED_NAME) or db_id),
        "n_profiles": int(header["n_profiles"]),
        "n_layers": int(shapes["profiles.heights_m"]["shape"][0]),
        "asterisms_arcmin": asterisms.tolist(),
        "system": dict(header["system"]),
        "engine_version": str(header["engine_version"]),
        "is_default": db_id == DEFAULT_ID,
        "source": source,
        "has_errors": asterisms.size > 0,
        "stale": str(header["engine_version"]) != ENGINE_VERSION,
    }
