"""Read-only analyses of single profiles for the dashboard: which altitudes cost a profile its
error (``/profiles/{id}/explain``) and the paper's scaling fit (``/scaling-fit``).

Both call the engine (a handful of evaluations each), so they run on the engine pool like the
studies (503 + Retry-After when it is full) and their answers are kept per database.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import APIRouter, HTTPException, Path, Query, Request

from tomoscope.analysis.contribution import layer_group_costs
from tomoscope.analysis.scaling import paper_scaling_fit
from tomoscope.api import contract
from tomoscope.api.deps import ENGINE_WORK, EnginePoolDep, EntryDep, unprocessable
from tomoscope.api.registry import DatabaseEntry
from tomoscope.api.routers import studies
from tomoscope.service import work
from tomoscope.service.results import (
    ExplainResult,
    PaperFitItem,
    PaperScalingFitResult,
    ScalingResult,
)

router = APIRouter(prefix="/databases/{db}", tags=["analyses"])


def _explain(entry: DatabaseEntry, row: int, cancelled: studies.Cancel | None = None
             ) -> ExplainResult:
    db = entry.db
    res = layer_group_costs(db.profiles.heights_m, db.profiles.cn2dh[row],
                            db.errors.asterisms_arcmin, studies._evaluator(db.system, cancelled))
    return ExplainResult(database=entry.id, id=str(db.profiles.ids[row]), **res.to_dict())


@router.get("/profiles/{profile_id}/explain", operation_id="explain_profile",
            dependencies=[ENGINE_WORK])
async def explain_profile(
    request: Request,
    entry: EntryDep,
    pool: EnginePoolDep,
    profile_id: Annotated[str, Path(max_length=200, description="Profile id")],
) -> ExplainResult:
    """Total error of one profile at every built asterism with each altitude group (0–1, 1–4,
    4–8, 8–14, ≥ 14 km) removed and alone; ``cost_nm2`` = σ²(full) − σ²(without the group)."""
    if not entry.has_errors:
        raise unprocessable(["path", "db"], f"database {entry.id!r} has no error table yet")
    try:
        row = entry.db.index_of(profile_id)
    except KeyError:
        raise HTTPException(
            404, f"unknown profile id {profile_id!r} in database {entry.id!r}") from None

    db = entry.db
    # one profile with each of five altitude groups removed and alone: eleven evaluations
    est = studies._bound(lambda: work.study_check(
        db.profiles.heights_m, db.system, db.errors.asterisms_arcmin, 11,
        contract.limits(request), ("path", "profile_id"), "the explanation"))
    return await studies._cached(request, pool, entry,  # type: ignore[no-any-return]
                                 ("explain", row),
                                 lambda cancelled: _explain(entry, row, cancelled), est.bytes)


@router.get("/scaling-fit", operation_id="scaling_fit", dependencies=[ENGINE_WORK])
async def scaling_fit(
    request: Request,
    entry: EntryDep,
    pool: EnginePoolDep,
    ids: Annotated[str | None, Query(
        max_length=2000, description="comma-separated profile ids or comparison-profile names "
        f"(at most {studies.MAX_SCALING_IDS}; default: the comparison profiles)")] = None,
    lo: Annotated[float, Query(ge=0, le=10, description="fitted range from (arcmin)")] = 0.0,
    hi: Annotated[float, Query(gt=0, le=10, description="fitted range to (arcmin)")] = 4.0,
) -> PaperScalingFitResult:
    """The errors of ``/scaling`` (Θ = 0 … 4′) fitted the paper's way: σ0² = σ²(Θ = 0), α and β
    by least squares in nm² over [lo, hi]; ``fails`` where the largest misfit over that range
    exceeds ``tolerance`` × σ² at its widest Θ."""
    if hi <= lo:
        raise unprocessable(["query", "hi"], "must be larger than lo")
    targets = studies._scaling_targets(entry, ids)
    key = ("scaling", tuple(t[0] for t in targets))
    nbytes = studies._bound(lambda: studies._bound_scaling(entry, targets,
                                                           contract.limits(request)))
    raw = await studies._cached(request, pool, entry, key,
                                lambda cancelled: studies._scaling(entry, targets, cancelled),
                                nbytes)
    return paper_fit(entry, raw, lo, hi)


def paper_fit(entry: DatabaseEntry, raw: ScalingResult, lo: float, hi: float,
              ) -> PaperScalingFitResult:
    """The answer of ``/scaling-fit`` from that of ``/scaling`` (the report draws it too)."""

    theta = np.asarray(raw.asterisms_arcmin, dtype=float)
    errors = np.array([[np.nan if v is None else v for v in it.total_nm] for it in raw.items])
    try:
        fit = paper_scaling_fit(theta, errors, (lo, hi))
    except ValueError as exc:
        raise unprocessable(["query", "lo"], str(exc)) from None
    d = fit.to_dict()
    items = []
    for k, it in enumerate(raw.items):
        items.append(PaperFitItem(
            id=it.id, name=it.name, kind=it.kind, total_nm=it.total_nm,
            alpha=d["alpha"][k], beta=d["beta"][k], sigma0_nm2=d["sigma0_nm2"][k],
            misfit=d["misfit"][k], fails=d["fails"][k], model_nm=d["model_nm"][k],
        ))
    return PaperScalingFitResult(database=entry.id, asterisms_arcmin=theta.tolist(),
                                 fit_range_arcmin=[lo, hi], tolerance=d["tolerance"],
                                 items=items)
