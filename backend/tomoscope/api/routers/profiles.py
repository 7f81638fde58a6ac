"""Profiles of a database: a filtered, paged list; one profile in full; one profile as a file."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

import numpy as np
import pandas as pd
from fastapi import APIRouter, HTTPException, Path, Query, Response

from tomoscope.api import downloads
from tomoscope.api.deps import EntryDep, asterism_column, unprocessable
from tomoscope.api.models import (
    ProfileDetail,
    ProfilePage,
    ProfileParameters,
    ProfileSummary,
)
from tomoscope.api.registry import DatabaseEntry, finite_list
from tomoscope.api.routers.common import errors_at, row_parameters
from tomoscope.api.routers.databases import list_comparisons
from tomoscope.atmosphere.formats.tiptop_ini_write import SCIENCE_BANDS_M
from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
from tomoscope.service.results import SystemModel

router = APIRouter(prefix="/databases/{db}/profiles", tags=["profiles"])

ProfileIdPath = Annotated[str, Path(max_length=200, description="Profile id")]


def _mask_range(values: np.ndarray, lo: float | None, hi: float | None) -> np.ndarray:
    m = np.ones(values.shape, dtype=bool)
    if lo is not None:
        m &= values >= lo
    if hi is not None:
        m &= values <= hi
    return m


def _utc(t: datetime | None) -> pd.Timestamp | None:
    if t is None:
        return None
    ts = pd.Timestamp(t)
    return ts.tz_localize("UTC") if ts.tzinfo is None else ts.tz_convert("UTC")


def _json(model: ProfilePage | ProfileDetail) -> Response:
    # The answer serialised by pydantic-core directly: FastAPI would dump the model to a dict,
    # validate that dict against the response model again and encode it with json, which for a
    # page of 50 profiles costs several times the handler itself.
    return Response(model.model_dump_json(), media_type="application/json")


@router.get("", operation_id="list_profiles", response_model=ProfilePage)
def list_profiles(
    entry: EntryDep,
    offset: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    r0_min: Annotated[float | None, Query(description="r0 in m, inclusive")] = None,
    r0_max: float | None = None,
    theta0_min: Annotated[float | None, Query(description="θ0 in arcsec, inclusive")] = None,
    theta0_max: float | None = None,
    error_min: Annotated[float | None, Query(description="total error in nm at 'asterism'")] = None,
    error_max: float | None = None,
    asterism: Annotated[float | None, Query(description="Θ in arcmin for the error filter")] = None,
    night: Annotated[str | None, Query(max_length=64)] = None,
    time_from: Annotated[datetime | None, Query(description="ISO 8601; UTC if no zone")] = None,
    time_to: datetime | None = None,
) -> Response:
    """Profiles matching every filter given (ranges inclusive), in database order."""
    p = entry.parameters
    mask = _mask_range(p["r0_m"].to_numpy(), r0_min, r0_max)
    mask &= _mask_range(p["theta0_arcsec"].to_numpy(), theta0_min, theta0_max)
    if error_min is not None or error_max is not None:
        if asterism is None:
            raise unprocessable(["query", "asterism"], "needed with error_min/error_max")
        col = asterism_column(entry, asterism, ["query", "asterism"])
        mask &= _mask_range(entry.db.errors.total_nm[:, col], error_min, error_max)
    meta = entry.db.profiles.meta
    if night is not None:
        mask &= (meta["night"].astype(str) == night).to_numpy()
    t_from, t_to = _utc(time_from), _utc(time_to)
    if t_from is not None or t_to is not None:
        times = entry.times
        tmask = times.notna().to_numpy().copy()
        if t_from is not None:
            tmask &= (times >= t_from).fillna(False).to_numpy()
        if t_to is not None:
            tmask &= (times <= t_to).fillna(False).to_numpy()
        mask &= tmask
    rows = np.flatnonzero(mask)
    page = rows[offset : offset + limit]
    params, totals, metas = entry.parameter_rows, entry.total_rows, entry.meta_rows
    items = [
        ProfileSummary.model_construct(
            id=metas[i][0], time=metas[i][1], night=metas[i][2],
            parameters=ProfileParameters.model_construct(**params[i]), total_nm=totals[i],
        )
        for i in page.tolist()
    ]
    return _json(ProfilePage(total=int(rows.size), offset=offset, limit=limit, items=items))


def _s(v: object) -> str:
    return "" if v is None or (isinstance(v, float) and np.isnan(v)) else str(v)


def _row(entry: DatabaseEntry, profile_id: str) -> int:
    try:
        return entry.db.index_of(profile_id)
    except KeyError:
        msg = f"unknown profile id {profile_id!r} in database {entry.id!r}"
        raise HTTPException(404, msg) from None


def _detail(entry: DatabaseEntry, i: int) -> ProfileDetail:
    ps, meta = entry.db.profiles, entry.db.profiles.meta
    wind = None if ps.wind_speed_m_s is None else finite_list(ps.wind_speed_m_s[i])
    return ProfileDetail(
        id=str(meta["id"].iat[i]),
        time=_s(meta["time"].iat[i]),
        night=_s(meta["night"].iat[i]),
        heights_m=ps.heights_m.tolist(),
        cn2dh=ps.cn2dh[i].tolist(),
        wind_speed_m_s=wind,
        parameters=row_parameters(entry, i),
        errors=errors_at(entry, entry.db.errors, i) if entry.has_errors else [],
        system=SystemModel(**entry.db.system.to_dict()) if entry.has_errors else None,
    )


@router.get("/{profile_id}", operation_id="get_profile", response_model=ProfileDetail)
def get_profile(entry: EntryDep, profile_id: ProfileIdPath) -> Response:
    """One profile: layers, integrated parameters, errors and their percentiles per asterism."""
    return _json(_detail(entry, _row(entry, profile_id)))


def _comparison(entry: DatabaseEntry, profile_id: str) -> dict[str, Any] | None:
    """A comparison profile of the database (ESO 35-layer, category mean, cluster), or an ESO
    reference profile by name, as the download needs it; None if ``profile_id`` is neither."""

    eso = {n.lower() for n in ESO35_NAMES}
    found = next((c for c in list_comparisons(entry) if c.name == profile_id), None)
    if found is None and profile_id.lower() not in eso:
        return None
    if found is not None:
        out: dict[str, Any] = {"json": found.model_dump(), "errors":
                               [e.model_dump() for e in found.errors],
                               "heights": np.asarray(found.heights_m, float),
                               "cn2dh": np.asarray(found.cn2dh, float), "wind": None}
    else:
        ref = reference_profile(profile_id)
        out = {"heights": np.asarray(ref.heights_m, float), "cn2dh": np.asarray(ref.cn2dh, float),
               "errors": [], "wind": None}
        out["json"] = {"name": profile_id.lower(), "kind": "eso35",
                       "heights_m": out["heights"].tolist(), "cn2dh": out["cn2dh"].tolist()}
    if profile_id.lower() in eso:
        out["wind"] = reference_profile(profile_id).wind_speed_m_s
    return out


@router.get(
    "/{profile_id}/download",
    operation_id="download_profile",
    response_class=Response,
    responses={200: {"content": {t: {} for t in downloads.MEDIA_TYPES.values()}}},
)
def download_profile(
    entry: EntryDep,
    profile_id: ProfileIdPath,
    format: Literal["json", "csv", "fits", "ini"] = "json",
    band: Annotated[Literal["V", "J", "H", "K"] | None, Query(
        description="ini only: the science band written in [sources_science] (V 500 nm, J 1.25,"
        " H 1.65, K 2.2 µm); default: the system's wavelength")] = None,
) -> Response:
    """One profile as a file: JSON, CSV (wide), FITS table (system in the header) or a TipTop
    parameter file of the profile and the system. ``profile_id`` may also name a comparison
    profile of the database or an ESO reference profile (``eso35-median``, ``eso35-q1`` …)."""

    try:
        i: int | None = entry.db.index_of(profile_id)
    except KeyError:
        i = None
    comp = None if i is not None else _comparison(entry, profile_id)
    if i is None and comp is None:
        raise HTTPException(404, f"unknown profile id {profile_id!r} in database {entry.id!r} "
                            "(nor a comparison or ESO reference profile)")
    if comp is not None:
        meta = {"id": profile_id, "time": "", "night": ""}
        h, j, errors, wind_i = comp["heights"], comp["cn2dh"], comp["errors"], comp["wind"]
        detail = comp["json"]
    else:
        assert i is not None
        d = _detail(entry, i)
        meta = {"id": d.id, "time": d.time, "night": d.night}
        h, j = entry.db.profiles.heights_m, entry.db.profiles.cn2dh[i]
        errors = [e.model_dump() for e in d.errors]
        wind = entry.db.profiles.wind_speed_m_s
        wind_i = None if wind is None else wind[i]
        detail = d.model_dump()
    if format == "json":
        body = downloads.profile_json(detail)
    elif format == "csv":
        body = downloads.profile_csv(meta, h, j)
    elif format == "fits":
        body = downloads.profile_fits(meta, h, j, errors, entry.db.system)
    else:
        body = downloads.profile_ini(
            meta, h, j, entry.db.system, wind_i, [e["asterism_arcmin"] for e in errors],
            science_wavelength_m=None if band is None else SCIENCE_BANDS_M[band],
            errors=errors,
        )
    # The file name is built from the id with everything but safe characters replaced.
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in meta["id"])[:80] or "profile"
    return Response(
        body,
        media_type=downloads.MEDIA_TYPES[format],
        headers={"Content-Disposition": f'attachment; filename="{safe}.{format}"'},
    )
