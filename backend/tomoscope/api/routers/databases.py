"""Databases: the list, their systems, the whole table, comparison profiles, the median profile."""

from __future__ import annotations

import gzip
import hashlib
from collections.abc import Callable
from typing import Annotated, Any, Literal

import numpy as np
import orjson
from fastapi import APIRouter, Query, Request, Response
from pydantic import TypeAdapter

from tomoscope.api.deps import (
    ENGINE_WORK,
    EnginePoolDep,
    EntryDep,
    RegistryDep,
    SettingsDep,
    asterism_column,
    unprocessable,
)
from tomoscope.api.http import accepts_gzip, etag_matches
from tomoscope.api.models import (
    ComparisonOut,
    DatabaseSummary,
    Histograms,
    MedianProfile,
    Points,
    Table,
)
from tomoscope.api.registry import DatabaseEntry
from tomoscope.api.routers.common import errors_at, profile_parameters, profile_row
from tomoscope.database.model import ErrorTable
from tomoscope.fourier import tomographic_error
from tomoscope.service.results import Kind, SystemModel

router = APIRouter(prefix="/databases", tags=["databases"])


@router.get("", operation_id="list_databases")
def list_databases(registry: RegistryDep, settings: SettingsDep) -> list[DatabaseSummary]:
    """Every database served: the default one, finished job results and uploads."""
    return [_summary(s, settings.large_database_profiles) for s in registry.summaries()]


@router.get("/{db}", operation_id="get_database")
def get_database(entry: EntryDep, settings: SettingsDep) -> DatabaseSummary:
    return _summary(entry.summary(), settings.large_database_profiles)


def _summary(s: dict[str, Any], large_from: int) -> DatabaseSummary:
    return DatabaseSummary.model_validate({**s, "large": s["n_profiles"] >= large_from})


@router.get("/{db}/system", operation_id="get_database_system")
def get_system(entry: EntryDep) -> SystemModel:
    """The full AO system the database's error table was computed for."""
    return SystemModel.model_validate(entry.db.system.to_dict())


@router.get("/{db}/table", operation_id="get_database_table", response_model=Table | Points)
def get_table(
    entry: EntryDep, request: Request, settings: SettingsDep,
    points: Annotated[Literal["all", "auto"], Query(
        description="'all': every profile (the default); 'auto': every profile below the "
        "server's large-database threshold, above it a stratified subset of the points with "
        "the histograms of every profile (the Points schema)")] = "all",
) -> Response:
    """Columnar arrays of every profile: ids, times, parameters and errors per asterism.

    The JSON (and its gzip form) is built once per database and served from memory, with an
    ETag so a browser revalidates instead of downloading it again.
    """
    if points == "auto" and len(entry.db) >= settings.large_database_profiles:
        raw, gz_bytes, etag = decimated_bytes(entry, settings.decimated_points)
        return _cached_answer(request, etag, lambda gz: gz_bytes if gz else raw)
    etag = entry.table_etag
    return _cached_answer(request, etag, lambda gz: entry.table_bytes(gz))


def decimated_bytes(entry: DatabaseEntry, n_points: int) -> tuple[bytes, bytes, str]:
    """The decimated table of a large database (JSON, gzip, ETag), built once: a stratified
    subset of ``n_points`` rows, their percentiles among every profile, and the histograms of
    every profile in nm."""
    def build() -> tuple[bytes, bytes, str]:
        hist = entry.histograms("nm") if entry.has_errors else None
        # the profile each bar selects is among the points sent
        reps = [entry.db.profiles.row_of(pid) for h in hist or [] for pid in h["representative"]
                if pid is not None]
        rows = np.union1d(entry.stratified_rows(n_points), np.asarray(reps, dtype=np.intp))
        payload = entry.points_payload(rows, complete=rows.size == len(entry.db))
        payload["histograms"] = hist
        raw = orjson.dumps(payload)
        return (raw, gzip.compress(raw, compresslevel=1, mtime=0),
                '"' + hashlib.sha256(raw).hexdigest()[:32] + '"')

    return entry.cache.get_or_compute(("decimated", n_points), build)


@router.get("/{db}/histograms", operation_id="get_database_histograms")
def get_histograms(
    entry: EntryDep,
    units: Literal["nm", "J", "H", "K"] = "nm",
    kind: Kind = "total",
) -> Histograms:
    """Histograms of every profile's error at each asterism, computed on the server (in nm, or
    as Strehl ratios in band J, H or K): what the dashboard draws for a large database."""
    if not entry.has_errors:
        raise unprocessable(["path", "db"], f"database {entry.id!r} has no error table yet: "
                                            "start a job")
    return Histograms.model_validate({"database": entry.id, "n_profiles": len(entry.db),
                                      "kind": kind, "histograms": entry.histograms(units, kind)})


PointsX = Literal["r0_m", "theta0_arcsec", "heff_m", "gl_fraction"]


@router.get("/{db}/points", operation_id="get_database_points", response_model=Points)
def get_points(
    entry: EntryDep, settings: SettingsDep,
    asterism: Annotated[float, Query(description="Θ in arcmin of the error axis")],
    x: PointsX = "r0_m",
    x_min: Annotated[float, Query(allow_inf_nan=False)] = -1e300,
    x_max: Annotated[float, Query(allow_inf_nan=False)] = 1e300,
    y_min: Annotated[float, Query(allow_inf_nan=False, description="total error, nm")] = -1e300,
    y_max: Annotated[float, Query(allow_inf_nan=False, description="total error, nm")] = 1e300,
    limit: Annotated[int | None, Query(ge=1, description="at most this many (default and "
                                       "ceiling: the server's decimated_points)")] = None,
) -> Response:
    """The profiles inside a window of (parameter ``x``, total error at ``asterism``): every
    one when they are at most ``limit``, else a stratified subset of them (``decimated``)."""
    col = asterism_column(entry, asterism, ["query", "asterism"])
    if not x_min < x_max:
        raise unprocessable(["query", "x_max"], "x_max must be greater than x_min")
    if not y_min < y_max:
        raise unprocessable(["query", "y_max"], "y_max must be greater than y_min")
    cap = settings.decimated_points
    if limit is not None and limit > cap:
        raise unprocessable(["query", "limit"], f"at most {cap} points per request")
    xv = entry.parameters[x].to_numpy(dtype=float)
    yv = np.asarray(entry.db.errors.total_nm[:, col], dtype=float)
    inside = np.flatnonzero((xv >= x_min) & (xv <= x_max) & (yv >= y_min) & (yv <= y_max))
    rows = entry.stratified_rows(limit or cap, among=inside)
    payload = entry.points_payload(rows, complete=rows.size == inside.size)
    return Response(orjson.dumps(payload), media_type="application/json")


@router.get("/{db}/points/of", operation_id="get_database_points_of", response_model=Points)
def get_points_of(
    entry: EntryDep, settings: SettingsDep,
    id: Annotated[list[str], Query(min_length=1, description="profile ids (repeat the "
                                   "parameter), at most the server's decimated_points")],
) -> Response:
    """The points of the profiles named, in the order named (a repeated id once): what the
    dashboard of a large database adds to its subset for the selected profile and the
    picker's choices, so that they are drawn in every plot."""
    cap = settings.decimated_points
    if len(id) > cap:
        raise unprocessable(["query", "id"], f"at most {cap} profile ids per request")
    rows = dict.fromkeys(profile_row(entry, pid, ["query", "id", k]) for k, pid in enumerate(id))
    payload = entry.points_payload(np.fromiter(rows, dtype=np.intp, count=len(rows)),
                                   complete=True)
    return Response(orjson.dumps(payload), media_type="application/json")


@router.get("/{db}/comparisons", operation_id="list_comparisons",
            response_model=list[ComparisonOut])
def get_comparisons(entry: EntryDep, request: Request) -> Response:
    """Comparison profiles (ESO 35-layer, category means, cluster means and medoids) with their
    errors for this database's system and their percentiles in its distribution.

    Served like the table: JSON and gzip built once per database, with an ETag.
    """
    raw, gzipped, etag = comparisons_bytes(entry)
    return _cached_answer(request, etag, lambda gz: gzipped if gz else raw)


def _cached_answer(request: Request, etag: str, body: Callable[[bool], bytes]) -> Response:
    """A JSON answer built once: 304 when the client has it, gzip bytes when it takes them.

    ``Cache-Control: no-cache`` (store, but ask each time): a database id such as ``default``
    may name another database after a restart, and a revalidation costs one small round trip.
    """
    headers = {"ETag": etag, "Cache-Control": "no-cache", "Vary": "Accept-Encoding"}
    if etag_matches(request, etag):
        return Response(status_code=304, headers=headers)
    gz = accepts_gzip(request)
    if gz:
        headers["Content-Encoding"] = "gzip"
    return Response(body(gz), media_type="application/json", headers=headers)


def comparisons_bytes(entry: DatabaseEntry) -> tuple[bytes, bytes, str]:
    """The comparisons answer as JSON, as gzip and its ETag, built once per database."""
    def build() -> tuple[bytes, bytes, str]:
        raw = _COMPARISONS.dump_json(list_comparisons(entry))
        return (raw, gzip.compress(raw, compresslevel=6, mtime=0),
                '"' + hashlib.sha256(raw).hexdigest()[:32] + '"')

    return entry.cache.get_or_compute("comparisons_bytes", build)


_COMPARISONS = TypeAdapter(list[ComparisonOut])


def list_comparisons(entry: DatabaseEntry) -> list[ComparisonOut]:
    """The comparison profiles of a database with their errors and percentiles, built once."""
    return entry.cache.get_or_compute("comparisons", lambda: _comparisons(entry))


def _comparisons(entry: DatabaseEntry) -> list[ComparisonOut]:
    out = []
    for c in entry.db.comparisons:
        heights = np.asarray(c.heights_m, dtype=float)
        cn2dh = np.asarray(c.cn2dh, dtype=float).reshape(-1)
        out.append(ComparisonOut(
            name=c.name,
            kind=c.kind,
            heights_m=heights.tolist(),
            cn2dh=cn2dh.tolist(),
            parameters=profile_parameters(heights, cn2dh),
            errors=errors_at(entry, c.errors, 0),
            info=_json_safe(c.info),
        ))
    return out


def _json_safe(info: dict[str, Any]) -> dict[str, Any]:
    import json

    return dict(json.loads(json.dumps(info, default=lambda o: getattr(o, "tolist", str)(o))))


def median_profile(entry: DatabaseEntry) -> MedianProfile:
    """J̃(h) = median over profiles of J/ΣJ, times the median ΣJ (docs/analyses.md)."""
    return entry.cache.get_or_compute("median_profile", lambda: _median_profile(entry))


def _median_profile(entry: DatabaseEntry) -> MedianProfile:
    db = entry.db
    cn2dh = db.profiles.cn2dh
    total = cn2dh.sum(axis=-1)
    shape = np.median(cn2dh / total[:, None], axis=0)
    med = shape * float(np.median(total))
    heights = db.profiles.heights_m
    errors = []
    if entry.has_errors:
        res = tomographic_error(heights, med, db.system, db.errors.asterisms_arcmin)
        table = ErrorTable(
            np.asarray(res.asterisms_arcmin, dtype=float),
            np.asarray(res.total_nm, dtype=float).reshape(1, -1),
            np.asarray(res.tomography_nm, dtype=float).reshape(1, -1),
            np.asarray(res.noise_nm, dtype=float).reshape(1, -1),
        )
        errors = errors_at(entry, table, 0)
    out = MedianProfile(
        database=entry.id,
        n_profiles=len(db),
        heights_m=heights.tolist(),
        cn2dh=med.tolist(),
        parameters=profile_parameters(heights, med),
        errors=errors,
    )
    return out


@router.get("/{db}/median-profile", operation_id="get_median_profile", dependencies=[ENGINE_WORK])
async def get_median_profile(entry: EntryDep, pool: EnginePoolDep) -> MedianProfile:
    """The database's median profile and its errors for the database's system."""
    return await pool.run(lambda: median_profile(entry))
