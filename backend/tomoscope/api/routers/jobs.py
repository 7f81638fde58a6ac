"""Jobs: the error database of another system, computed in the background."""

from __future__ import annotations

import json
import time
from collections.abc import AsyncIterator, Callable
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Request, Response
from fastapi.concurrency import run_in_threadpool
from sse_starlette.sse import EventSourceResponse

from tomoscope.api import contract
from tomoscope.api.deps import ENGINE_WORK, JobsDep, RegistryDep
from tomoscope.api.jobs import TERMINAL, Job, JobStatus
from tomoscope.api.models import JobOut
from tomoscope.service import work
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.models import JobRequest

router = APIRouter(prefix="/jobs", tags=["jobs"])

JobIdPath = Annotated[str, Path(pattern=r"^[0-9a-f]{1,64}$", description="Job id")]
EVENTS_MAX_SECONDS = 3600.0
"""An event stream ends after this long even if the job has not (clients reconnect)."""
KEEPALIVE_SECONDS = 15.0


def _out(job: Job) -> JobOut:
    return JobOut.model_validate(job.to_dict())


def _job(jobs: JobsDep, job_id: str) -> Job:
    job = jobs.get(job_id)
    if job is None:
        raise HTTPException(404, f"unknown job {job_id!r}")
    return job


@router.post(
    "", operation_id="create_job", status_code=202, dependencies=[ENGINE_WORK],
    openapi_extra=contract.json_body(JobRequest, "the database, system overrides, asterisms"),
    responses={422: {"description": "bad input or over a work limit; `loc` names the field"}},
)
async def create_job(
    request: Request, registry: RegistryDep, jobs: JobsDep, response: Response,
) -> JobOut:
    """Queue the computation of ``database``'s errors for another system (or return the job that
    already did it: jobs are cached by configuration). 429 + Retry-After when the queue is full.
    The system and asterisms are validated and the job's work bounded before it is queued."""
    obj = await contract.body_json(request)
    limits = contract.limits(request)
    try:
        req = work.parse_job(obj)
        entry = registry.get(req.database)
        if entry is None:
            raise InvalidRequest.one(("database",), f"unknown database {req.database!r}")
        built = entry.db.errors.asterisms_arcmin.tolist() if entry.has_errors else None
        plan = await run_in_threadpool(
            work.plan_job, req, entry.db.system, entry.db.profiles.heights_m, len(entry.db),
            built, limits)
    except InvalidRequest as exc:
        raise contract.unprocessable(exc) from None
    job = jobs.submit(entry, plan.system, plan.asterisms_arcmin)
    if job.status == JobStatus.DONE:
        response.status_code = 200
    return _out(job)


@router.get("/{job_id}", operation_id="get_job")
def get_job(job_id: JobIdPath, jobs: JobsDep) -> JobOut:
    """Status (queued, running, done, failed, cancelled), progress 0..1, result database id."""
    return _out(_job(jobs, job_id))


@router.delete("/{job_id}", operation_id="cancel_job", dependencies=[ENGINE_WORK])
def cancel_job(job_id: JobIdPath, jobs: JobsDep) -> JobOut:
    """Cancel a queued or running job (a finished one is left as it is)."""
    job = jobs.cancel(job_id)
    if job is None:
        raise HTTPException(404, f"unknown job {job_id!r}")
    return _out(job)


def progress_events(job: Any, event: Callable[[Any], dict[str, Any]]) -> EventSourceResponse:
    """Server-sent events of a job (a build's or a TipTop run's: anything with ``status`` and a
    ``changed`` notifier): ``event(job)`` at once and whenever the job changes, then one ``end``
    with the final status; comment lines every 15 s keep the connection open through proxies,
    and the stream ends after an hour."""

    async def stream() -> AsyncIterator[dict[str, Any]]:
        t0 = time.monotonic()
        seen = job.changed.version
        yield event(job)
        while job.status not in TERMINAL:
            left = EVENTS_MAX_SECONDS - (time.monotonic() - t0)
            if left <= 0:
                return
            version = await job.changed.wait(seen, timeout=min(left, KEEPALIVE_SECONDS))
            if version != seen:
                seen = version
                yield event(job)
        yield {"event": "end", "data": json.dumps({"status": job.status})}

    return EventSourceResponse(
        stream(), ping=int(KEEPALIVE_SECONDS), sep="\n", headers={"X-Accel-Buffering": "no"}
    )


def _event(job: Job) -> dict[str, Any]:
    """A ``progress`` event: the job as ``GET /jobs/{id}`` gives it, with ``eta_s``."""
    data = _out(job).model_dump(mode="json")
    data["eta_s"] = job.eta_s()
    return {"event": "progress", "data": json.dumps(data)}


@router.get(
    "/{job_id}/events",
    operation_id="job_events",
    response_class=EventSourceResponse,
    responses={200: {"content": {"text/event-stream": {}}, "description": "progress events"}},
)
async def job_events(job_id: JobIdPath, jobs: JobsDep) -> EventSourceResponse:
    """Server-sent events: a ``progress`` event (the job, plus ``eta_s``, the seconds left at
    the rate so far) at once and whenever the job changes, then one ``end`` with the final
    status. Comment lines every 15 s keep the connection open through proxies."""
    job = _job(jobs, job_id)

    return progress_events(job, _event)
