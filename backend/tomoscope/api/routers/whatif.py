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

import time
from typing import Any

import numpy as np
from fastapi import APIRouter, Request
from numpy.typing import NDArray

from tomoscope.api import contract
from tomoscope.api.deps import EnginePoolDep, EntryDep, SettingsDep, unprocessable
from tomoscope.api.registry import DatabaseEntry
from tomoscope.fourier import tomographic_error
from tomoscope.fourier.system import SystemConfig
from tomoscope.service import bounds
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.limits import Limits
from tomoscope.service.models import (
    SystemIn,
    SystemModel,
    TrackRequest,
    WhatIfSampleRequest,
)
from tomoscope.service.results import SelectedOut, TrackOut, WhatIfSampleOut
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


def _row(entry: DatabaseEntry, profile: str, loc: list[Any]) -> int:
    try:
        return int(entry.db.index_of(profile))
    except KeyError:
        raise unprocessable(loc, f"unknown profile id {profile!r} in database {entry.id!r}"
                            ) from None


def percentile_rank(values: NDArray[np.float64], v: float) -> float:
    """Percentile rank of ``v`` among ``values`` (ties count half), as the dashboard's."""
    below = np.count_nonzero(values < v)
    equal_or_below = np.count_nonzero(values <= v)
    return float(50.0 * (below + equal_or_below) / values.size)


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
        y = 0.5 * ((errs < e_sel).astype(float) + (errs <= e_sel).astype(float))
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
    sel = None if req.profile is None else _row(entry, req.profile, ["body", "profile"])
    est = _bound(entry, system, [req.asterism_arcmin], min(req.sample, len(entry.db)) + 1,
                 contract.limits(request), _SAMPLE_FIELDS,
                 f"a sample of {req.sample} profiles", whole_database=False)
    return await contract.run_engine(request, pool, est.bytes, _sample, entry, req, system, sel)


def _track(entry: DatabaseEntry, row: int, system: SystemConfig,
           diameters: list[float], cancelled: Any = None) -> TrackOut:
    t0 = time.perf_counter()
    db = entry.db
    res = tomographic_error(db.profiles.heights_m, db.profiles.cn2dh, system, diameters,
                            cancelled=cancelled)
    tot = res.total_nm
    q = np.quantile(tot, [0.1, 0.5, 0.9], axis=0)
    return TrackOut(
        database=entry.id, profile=str(db.profiles.ids[row]),
        system=SystemModel.model_validate(system.to_dict()), diameters_arcmin=list(diameters),
        total_nm=tot[row].tolist(),
        percentile=[percentile_rank(tot[:, k], float(tot[row, k])) for k in range(len(diameters))],
        database_p10_nm=q[0].tolist(), database_median_nm=q[1].tolist(),
        database_p90_nm=q[2].tolist(), n_database=len(db),
        elapsed_s=round(time.perf_counter() - t0, 3),
    )


@router.post("/track", operation_id="percentile_track")
async def percentile_track(req: TrackRequest, request: Request, entry: EntryDep,
                           pool: EnginePoolDep, settings: SettingsDep) -> TrackOut:
    """A profile's percentile rank over the whole database against the asterism diameter
    (default 0.5′-6′ in 12 steps), every profile computed by the engine for each diameter."""
    diameters = list(req.diameters_arcmin or TRACK_DIAMETERS)
    loc: list[Any] = ["body", "diameters_arcmin"]
    for k, a in enumerate(diameters):
        if not (np.isfinite(a) and 0 <= a <= settings.max_asterism_arcmin):
            raise unprocessable([*loc, k], f"must be within [0, {settings.max_asterism_arcmin:g}]")
    if len(set(diameters)) != len(diameters):
        raise unprocessable(loc, "duplicate diameters")
    system = _system(entry, req.system)
    row = _row(entry, req.profile, ["body", "profile"])
    fields = bounds.Fields(system=("body", "system"),
                           asterisms=tuple(loc))
    est = _bound(entry, system, diameters, len(entry.db), contract.limits(request), fields,
                 f"the track ({len(entry.db)} profiles × {len(diameters)} diameters)",
                 whole_database=True)
    return await contract.run_engine(request, pool, est.bytes, _track, entry, row, system,
                                     diameters)

