"""The live what-if: another system's errors on a stratified sample while a slider moves, and
the selected profile's percentile against the asterism diameter over the whole database.

Both call the engine on the request's own thread of the engine pool (503 + Retry-After when it
is full, like ``POST /tomography``). The whole database for one system is a job (``POST
/jobs``): it is cancellable, reports progress and becomes a database of its own.

The sample: the database's profiles sorted by their error at the built asterism nearest to the
one asked, cut into ``sample`` strata of equal size, one profile drawn from each (seeded, so the
same profiles answer every move of a slider). A percentile estimated from it carries the
standard error of a one-per-stratum sample, estimated by collapsing pairs of neighbouring strata
(Cochran 1977, §5A.12), with the resolution of one stratum as its floor.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import AsyncIterator
from typing import Any

import numpy as np
from fastapi import APIRouter, Request
from numpy.typing import NDArray
from sse_starlette.sse import EventSourceResponse

from tomoscope.analysis.distribution import midrank_scores, percentile_of
from tomoscope.api import contract, engine_pool
from tomoscope.api.deps import EnginePoolDep, EntryDep, SettingsDep, unprocessable
from tomoscope.api.engine_pool import Busy
from tomoscope.api.registry import DatabaseEntry
from tomoscope.api.routers.common import profile_row
from tomoscope.fourier import tomographic_error
from tomoscope.fourier.engine import Cancelled
from tomoscope.fourier.system import SystemConfig
from tomoscope.service import bounds
from tomoscope.service.admission import Overloaded
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.limits import Limits
from tomoscope.service.models import SystemIn, TrackRequest, WhatIfSampleRequest
from tomoscope.service.results import SelectedOut, SystemModel, TrackOut, WhatIfSampleOut
from tomoscope.service.tomography import build_system

router = APIRouter(prefix="/databases/{db}/whatif", tags=["what-if"])

TRACK_DIAMETERS = tuple(float(x) for x in np.round(np.linspace(0.5, 6.0, 12), 3))
"""Default diameters of the percentile track: 0.5′ to 6′ in 12 steps."""
_CACHE = "whatif_strata"
_SAMPLE_FIELDS = bounds.Fields(system=("body", "system"), profiles=("body", "sample"),
                               asterisms=("body", "asterism_arcmin"),
                               profiles_noun="sampled profiles")


def _system(entry: DatabaseEntry, overrides: SystemIn | None) -> SystemConfig:
    try:
        return build_system(overrides, entry.db.system)
    except InvalidRequest as exc:
        raise contract.unprocessable(exc) from None


def _bound(entry: DatabaseEntry, system: SystemConfig, diameters: list[float], n_profiles: int,
           limits: Limits, fields: bounds.Fields, what: str,
           whole_database: bool) -> bounds.Estimate:
    """Refuse, before anything is computed, work over the limits: the memory and the time of
    the one engine call, as the engine's plan states them (a stratified sample is held to a
    request's time; the track, a whole-database computation like a job, to a job's). The
    refusal names the field that drives the cost and what would fit."""
    h = entry.db.profiles.heights_m
    ast = np.asarray(diameters, dtype=float)
    total = bounds.estimate(h, system, ast, n_profiles=n_profiles)
    try:
        bounds.check(total, h, limits, fields,
                     max_seconds=limits.max_job_seconds if whole_database else None, what=what)
    except InvalidRequest as exc:
        raise contract.unprocessable(exc, prefix=()) from None
    return total


def strata(entry: DatabaseEntry, n: int, column: int) -> NDArray[np.int64]:
    """Rows of the stratified sample: one seeded draw from each of ``n`` equal strata of the
    errors at asterism ``column``, in ascending order of that error."""

    def make() -> NDArray[np.int64]:
        errors = entry.db.errors.total_nm[:, column]
        order = np.argsort(errors, kind="stable")
        edges = np.linspace(0, order.size, n + 1).astype(np.int64)
        rng = np.random.default_rng(20260)
        pick = edges[:-1] + (rng.random(n) * (edges[1:] - edges[:-1])).astype(np.int64)
        rows = order[np.minimum(pick, order.size - 1)]
        rows.setflags(write=False)
        return rows

    return entry.cache.get_or_compute((_CACHE, n, column), make)  # type: ignore[no-any-return]


def _collapsed_se(y: NDArray[np.float64]) -> float:
    """SE of the mean of a one-per-stratum sample (strata in order), collapsed in pairs.

    Never below 1/(n √12), the spread of a quantity known to one stratum's width: with strata
    cut along a variable that orders ``y`` well, every pair but one can agree and the collapsed
    estimate alone would be 0."""
    m = y.size // 2
    if m == 0:
        return float("nan")
    d = y[1 : 2 * m : 2] - y[0 : 2 * m : 2]
    return max(float(np.sqrt(np.sum(d**2)) / y.size), 1.0 / (y.size * np.sqrt(12.0)))


def _sample(entry: DatabaseEntry, req: WhatIfSampleRequest, system: SystemConfig,
            sel_row: int | None, cancelled: Any = None) -> WhatIfSampleOut:
    t0 = time.perf_counter()
    db = entry.db
    built = db.errors.asterisms_arcmin
    column = int(np.argmin(np.abs(built - req.asterism_arcmin)))
    n = min(req.sample, len(db))
    rows = strata(entry, n, column)
    todo = rows if sel_row is None else np.append(rows, sel_row)
    res = tomographic_error(db.profiles.heights_m, db.profiles.cn2dh[todo], system,
                            [req.asterism_arcmin], cancelled=cancelled)
    tot = res.total_nm[:, 0]
    errs = tot[:n]
    ids = db.profiles.ids
    r0 = entry.parameters["r0_m"].to_numpy()[rows]
    ordered = np.sort(errs)
    median = float(np.median(errs))
    # SE of the median through that of the proportion below it (Woodruff's interval / 2)
    below_med = (errs <= median).astype(float)
    p_se = _collapsed_se(below_med)  # the sample is in the strata's order
    lo = float(np.quantile(ordered, max(0.0, 0.5 - p_se)))
    hi = float(np.quantile(ordered, min(1.0, 0.5 + p_se)))
    whole = n >= len(db)  # a small database: the "sample" is all of it, nothing is estimated
    selected = None
    if sel_row is not None:
        e_sel = float(tot[-1])
        y = midrank_scores(errs, e_sel)
        selected = SelectedOut(id=str(ids[sel_row]), total_nm=e_sel,
                               percentile=100.0 * float(y.mean()),
                               percentile_se=0.0 if whole else 100.0 * _collapsed_se(y))
    if whole:
        lo = hi = median
    return WhatIfSampleOut(
        database=entry.id, system=SystemModel.model_validate(system.to_dict()),
        asterism_arcmin=req.asterism_arcmin, sample=not whole, n_sample=n, n_database=len(db),
        stratified_by=f"error at {built[column]:g} arcmin for the database's system",
        ids=[str(i) for i in ids[rows]], total_nm=errs.tolist(), r0_m=r0.tolist(),
        median_nm=median, median_se_nm=0.5 * (hi - lo), selected=selected,
        elapsed_s=round(time.perf_counter() - t0, 4),
    )


@router.post("/sample", operation_id="whatif_sample")
async def whatif_sample(req: WhatIfSampleRequest, request: Request, entry: EntryDep,
                        pool: EnginePoolDep, settings: SettingsDep) -> WhatIfSampleOut:
    """Errors of a stratified sample of the database for another system at one diameter, the
    selected profile's own error and its percentile estimated from the sample, with standard
    errors: what the dashboard draws while a slider moves (labelled as a sample)."""
    if req.asterism_arcmin > settings.max_asterism_arcmin:
        raise unprocessable(["body", "asterism_arcmin"],
                            f"must be within [0, {settings.max_asterism_arcmin:g}]")
    if not entry.has_errors:
        raise unprocessable(["path", "db"], f"database {entry.id!r} has no error table")
    system = _system(entry, req.system)
    sel = None if req.profile is None else profile_row(entry, req.profile, ["body", "profile"])
    est = _bound(entry, system, [req.asterism_arcmin], min(req.sample, len(entry.db)) + 1,
                 contract.limits(request), _SAMPLE_FIELDS,
                 f"a sample of {req.sample} profiles", whole_database=False)
    return await engine_pool.run_engine(
        request, pool, est.bytes,
        lambda cancelled: _sample(entry, req, system, sel, cancelled=cancelled))


TRACK_GROWTH = 4.0
"""The track's diameters are computed in ascending groups, one engine call each: the smallest
alone (the first point comes soon), then groups whose widest is at most TRACK_GROWTH times the
previous group's widest (or at most TRACK_GROUP_ARCMIN): 0.5′, 1-2′, 2.5-6′ by default. A call's
χ tables are as long as its widest diameter needs and serve every diameter of the call: one call
for all twelve would make them once but give no point before the last; one call per diameter
would make them for each (6.5 times the samples over 0.5-6′); these groups make 1.4 times them
(benchmarks/README.md: the same time as one call, within the machine's noise)."""
TRACK_GROUP_ARCMIN = 1.0


def track_groups(diameters: list[float]) -> list[list[int]]:
    """Indices of ``diameters`` in the engine calls of the track, ascending (see TRACK_GROWTH)."""
    order = sorted(range(len(diameters)), key=lambda k: diameters[k])
    groups: list[list[int]] = [order[:1]]
    widest = diameters[order[0]]
    current: list[int] = []
    for k in order[1:]:
        d = diameters[k]
        if current and d > max(TRACK_GROWTH * widest, TRACK_GROUP_ARCMIN):
            groups.append(current)
            widest = diameters[current[-1]]
            current = []
        current.append(k)
    if current:
        groups.append(current)
    return groups


def _track_point(tot: NDArray[np.float64], row: int, k: int, diameter: float
                 ) -> dict[str, float | int]:
    """The track at one diameter from the whole database's errors there (column ``tot``)."""
    q = np.quantile(tot, [0.1, 0.5, 0.9])
    return {"index": k, "diameter_arcmin": diameter, "total_nm": float(tot[row]),
            "percentile": float(percentile_of(np.sort(tot), tot[row])),
            "database_p10_nm": float(q[0]), "database_median_nm": float(q[1]),
            "database_p90_nm": float(q[2])}


def _track(entry: DatabaseEntry, row: int, system: SystemConfig, diameters: list[float],
           cancelled: Any = None, emit: Any = None) -> TrackOut:
    """The track, group by group (:func:`track_groups`); ``emit(point)`` is called with each
    diameter's point as soon as its group is done (the points the answer is made of)."""
    t0 = time.perf_counter()
    db = entry.db
    points: list[dict[str, float | int]] = [{} for _ in diameters]
    for group in track_groups(diameters):
        if cancelled is not None and cancelled():
            raise Cancelled()
        res = tomographic_error(db.profiles.heights_m, db.profiles.cn2dh, system,
                                [diameters[k] for k in group], cancelled=cancelled)
        for j, k in enumerate(group):
            points[k] = _track_point(res.total_nm[:, j], row, k, diameters[k])
            if emit is not None:
                emit(points[k])
    return TrackOut(
        database=entry.id, profile=str(db.profiles.ids[row]),
        system=SystemModel.model_validate(system.to_dict()), diameters_arcmin=list(diameters),
        total_nm=[float(p["total_nm"]) for p in points],
        percentile=[float(p["percentile"]) for p in points],
        database_p10_nm=[float(p["database_p10_nm"]) for p in points],
        database_median_nm=[float(p["database_median_nm"]) for p in points],
        database_p90_nm=[float(p["database_p90_nm"]) for p in points],
        n_database=len(db), elapsed_s=round(time.perf_counter() - t0, 3),
    )


def _track_events(request: Request, pool: Any, nbytes: int, entry: DatabaseEntry, row: int,
                  system: SystemConfig, diameters: list[float]) -> EventSourceResponse:
    """The track as server-sent events: a ``point`` per diameter as it is computed (the
    diameter's index, value and the answer's fields there), then ``result`` (the JSON answer),
    or one ``error`` (``status``, ``detail``, ``retry_after``). When the client goes, the work
    stops at the engine's next chunk."""
    gate = contract.memory_gate(request)
    gone = threading.Event()

    async def stream() -> AsyncIterator[dict[str, Any]]:
        loop = asyncio.get_running_loop()
        queue: asyncio.Queue[dict[str, Any]] = asyncio.Queue()

        def emit(point: dict[str, Any]) -> None:
            loop.call_soon_threadsafe(queue.put_nowait, point)

        def work() -> TrackOut:
            with gate.reserve(nbytes):
                if gone.is_set():
                    raise Cancelled()
                return _track(entry, row, system, diameters, cancelled=gone.is_set, emit=emit)

        task = asyncio.ensure_future(pool.run(work))
        get: asyncio.Future[dict[str, Any]] | None = None
        try:
            while True:
                get = asyncio.ensure_future(queue.get())
                done, _ = await asyncio.wait({task, get}, return_when=asyncio.FIRST_COMPLETED)
                if get in done:
                    yield {"event": "point", "data": json.dumps(get.result())}
                    continue
                get.cancel()
                while not queue.empty():
                    yield {"event": "point", "data": json.dumps(queue.get_nowait())}
                try:
                    out = task.result()
                except (Overloaded, Busy) as exc:
                    yield {"event": "error", "data": json.dumps(
                        {"status": 503, "detail": str(exc), "retry_after": exc.retry_after})}
                    return
                except Cancelled:
                    return
                except Exception as exc:  # the stream's status line is sent: say it here
                    yield {"event": "error", "data": json.dumps(
                        {"status": 500, "detail": f"the track failed: {type(exc).__name__}"})}
                    return
                yield {"event": "result", "data": out.model_dump_json()}
                return
        finally:
            # the client went (the stream was closed) or the track ended: no more chunks
            gone.set()
            if get is not None and not get.done():
                get.cancel()
            if not task.done():
                task.add_done_callback(lambda t: t.cancelled() or t.exception())

    return EventSourceResponse(stream(), sep="\n", headers={"X-Accel-Buffering": "no"})


def wants_events(request: Request) -> bool:
    return "text/event-stream" in request.headers.get("accept", "")


@router.post("/track", operation_id="percentile_track",
             responses={200: {"model": TrackOut, "content": {"text/event-stream": {}},
                              "description": "the track (JSON), or its points as they come "
                                             "(server-sent events, with Accept: "
                                             "text/event-stream)"}})
async def percentile_track(req: TrackRequest, request: Request, entry: EntryDep,
                           pool: EnginePoolDep, settings: SettingsDep) -> Any:
    """A profile's percentile rank over the whole database against the asterism diameter
    (default 0.5′-6′ in 12 steps), every profile computed by the engine for each diameter.

    With ``Accept: text/event-stream`` the answer is a stream of server-sent events: a
    ``point`` event per diameter as soon as it is computed (smallest diameters first), then a
    ``result`` event with the whole answer (the same JSON as without the header), or an
    ``error`` event. Closing the stream (or, without it, the connection) stops the work at the
    engine's next chunk: a track the dashboard no longer wants does not run on."""
    diameters = list(req.diameters_arcmin or TRACK_DIAMETERS)
    loc: list[Any] = ["body", "diameters_arcmin"]
    for k, a in enumerate(diameters):
        if not (np.isfinite(a) and 0 <= a <= settings.max_asterism_arcmin):
            raise unprocessable([*loc, k], f"must be within [0, {settings.max_asterism_arcmin:g}]")
    if len(set(diameters)) != len(diameters):
        raise unprocessable(loc, "duplicate diameters")
    system = _system(entry, req.system)
    row = profile_row(entry, req.profile, ["body", "profile"])
    fields = bounds.Fields(system=("body", "system"),
                           asterisms=tuple(loc))
    est = _bound(entry, system, diameters, len(entry.db), contract.limits(request), fields,
                 f"the track ({len(entry.db)} profiles × {len(diameters)} diameters)",
                 whole_database=True)
    if wants_events(request):
        return _track_events(request, pool, est.bytes, entry, row, system, diameters)
    return await engine_pool.run_engine(
        request, pool, est.bytes,
        lambda cancelled: _track(entry, row, system, diameters, cancelled=cancelled))
