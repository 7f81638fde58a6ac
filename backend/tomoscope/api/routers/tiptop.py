"""TipTop as a companion: the full error budget, Strehl and PSF of one profile, as a job.

``GET /tiptop`` says whether the ``tiptop`` extra is installed. ``POST
/databases/{db}/profiles/{profile_id}/tiptop`` queues TipTop's run on the profile's parameter
file (the one ``.../download?format=ini`` gives, at the asterism and band asked) and answers the
job (202; 200 when the same run is done already); ``GET /tiptop/jobs/{job_id}`` gives its status,
progress and, once done, the budget; ``.../events`` streams its progress. Without the extra the
POST answers 404 with the message saying which extra to install.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Path, Query, Response
from sse_starlette.sse import EventSourceResponse

from tomoscope.api.deps import ENGINE_WORK, EntryDep, StateDep, unprocessable
from tomoscope.api.engine_pool import Busy
from tomoscope.api.jobs import JobStatus
from tomoscope.api.models import TipTopJobOut, TipTopStatusOut
from tomoscope.api.routers.jobs import progress_events
from tomoscope.api.routers.profiles import ProfileIdPath, _comparison
from tomoscope.api.state import AppState
from tomoscope.api.tiptop_jobs import TipTopJob
from tomoscope.atmosphere.formats.tiptop_ini_write import SCIENCE_BANDS_M
from tomoscope.service import tiptop

router = APIRouter(tags=["tiptop"])

JobIdPath = Annotated[str, Path(pattern=r"^[0-9a-f]{1,64}$", description="TipTop job id")]


def _job(state: AppState, job_id: str) -> TipTopJob:
    job = state.tiptop_jobs.get(job_id)
    if job is None:
        raise HTTPException(404, f"unknown TipTop job {job_id!r}")
    return job


@router.get("/tiptop", operation_id="tiptop_status")
def tiptop_status() -> TipTopStatusOut:
    """Whether TipTop can run here (the ``tiptop`` extra), its version, and what to install."""

    ok = tiptop.available()
    return TipTopStatusOut(available=ok, version=tiptop.version() if ok else None,
                           message=None if ok else tiptop.EXTRA_MESSAGE)


@router.post(
    "/databases/{db}/profiles/{profile_id}/tiptop", operation_id="tiptop_budget",
    status_code=202, dependencies=[ENGINE_WORK],
    responses={404: {"description": "unknown profile, or TipTop not installed (the message "
                                    "names the extra)"}},
)
def tiptop_budget(
    state: StateDep,
    response: Response,
    entry: EntryDep,
    profile_id: ProfileIdPath,
    asterism: Annotated[float | None, Query(
        ge=0, le=10, description="Θ in arcmin (default: the database's system)")] = None,
    band: Annotated[Literal["V", "J", "H", "K"], Query(
        description="science band: V 500 nm, J 1.25, H 1.65, K 2.2 µm")] = "K",
) -> TipTopJobOut:
    """Queue TipTop's full budget (fitting, aliasing, spatio-temporal, servo-lag, tomography,
    noise, total), Strehl and PSF metrics for one profile (also a comparison or ESO reference
    profile) with the database's system; tomoscope's own figures come with the result."""

    if not tiptop.available():
        raise HTTPException(404, tiptop.EXTRA_MESSAGE)
    db = entry.db
    try:
        i = db.index_of(profile_id)
        h, j = db.profiles.heights_m, db.profiles.cn2dh[i]
        wind = None if db.profiles.wind_speed_m_s is None else db.profiles.wind_speed_m_s[i]
    except KeyError:
        comp = _comparison(entry, profile_id)
        if comp is None:
            raise HTTPException(
                404, f"unknown profile id {profile_id!r} in database {entry.id!r}") from None
        h, j, wind = comp["heights"], comp["cn2dh"], comp["wind"]
    theta = float(db.system.asterism_diameter_arcmin if asterism is None else asterism)
    if theta > 10:
        raise unprocessable(["query", "asterism"], "must be at most 10 arcmin")
    lam = SCIENCE_BANDS_M[band]
    jobs = state.tiptop_jobs
    jid = jobs.job_id(entry.id, profile_id, theta, lam, db.system.to_dict(),
                      np.asarray(j).tolist(), tiptop.version())
    heights, cn2dh, system = np.asarray(h, float), np.asarray(j, float), db.system

    def work(progress: Any) -> dict[str, Any]:
        return tiptop.profile_budget(
            heights, cn2dh, system, asterism_arcmin=theta, science_wavelength_m=lam,
            wind_speed_m_s=wind, name=f"profile {profile_id} of {entry.id}",
            progress=progress).model_dump()

    try:
        job = jobs.submit(TipTopJob(jid, entry.id, profile_id, theta, lam), work)
    except Busy as exc:
        raise HTTPException(exc.status_code, str(exc),
                            {"Retry-After": str(exc.retry_after)}) from None
    if job.status == JobStatus.DONE:
        response.status_code = 200
    return TipTopJobOut.model_validate(job.to_dict())


@router.get("/tiptop/jobs/{job_id}", operation_id="get_tiptop_job")
def get_tiptop_job(state: StateDep, job_id: JobIdPath) -> TipTopJobOut:
    """Status (queued, running, done, failed), progress 0..1, and the budget once done."""
    return TipTopJobOut.model_validate(_job(state, job_id).to_dict())


def _event(job: TipTopJob) -> dict[str, Any]:
    data = job.to_dict()
    data["eta_s"] = job.eta_s()
    return {"event": "progress", "data": json.dumps(data)}


@router.get(
    "/tiptop/jobs/{job_id}/events", operation_id="tiptop_job_events",
    response_class=EventSourceResponse,
    responses={200: {"content": {"text/event-stream": {}}, "description": "progress events"}},
)
async def tiptop_job_events(state: StateDep, job_id: JobIdPath) -> EventSourceResponse:
    """Server-sent events: ``progress`` (the job, with ``eta_s``) at once and at each change,
    then ``end`` with the final status."""
    job = _job(state, job_id)

    return progress_events(job, _event)
