"""Analyses over a database (docs/analyses.md): thin wrappers over ``tomoscope.analysis``.

Each route picks the arrays from the database, calls one analysis function and answers its
``to_dict()`` as the analysis' model of :mod:`tomoscope.service.results`. Results are cached per
database and parameters (databases never change).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal, TypeVar

from fastapi import APIRouter, Query, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel

from tomoscope.analysis.comparison import comparison_table as table
from tomoscope.analysis.correlation import correlations, density_2d
from tomoscope.analysis.distribution import error_distribution
from tomoscope.analysis.pairs import similar_pairs
from tomoscope.analysis.percentiles import percentile_shift
from tomoscope.analysis.selection import select_profiles
from tomoscope.api import contract
from tomoscope.api.deps import EntryDep, asterism_column, unprocessable
from tomoscope.api.registry import DatabaseEntry
from tomoscope.service import results as out_models
from tomoscope.service import work
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.models import SelectRequest
from tomoscope.service.results import Kind

router = APIRouter(prefix="/databases/{db}", tags=["analyses"])

R = TypeVar("R", bound=BaseModel)


def _cached(entry: DatabaseEntry, key: tuple[Any, ...], fn: Callable[[], Any]) -> Any:
    """``fn()``'s result, computed once per database and key (concurrent requests for the same
    key wait for the first one's result)."""
    return entry.cache.get_or_compute(("analyses", *key), fn)


def _result(model: type[R], entry: DatabaseEntry, name: str, payload: dict[str, Any]) -> R:
    return model.model_validate({"database": entry.id, "analysis": name, **payload})


def _columns(entry: DatabaseEntry, asterism: float | None, loc: list[Any]) -> list[int]:
    if asterism is None:
        if not entry.has_errors:
            raise unprocessable(loc, f"database {entry.id!r} has no error table yet: start a job")
        return list(range(entry.db.errors.asterisms_arcmin.size))
    return [asterism_column(entry, asterism, loc)]


AsterismQ = Annotated[float | None, Query(description="Θ in arcmin (default: every one built)")]


@router.get("/distribution", operation_id="error_distribution")
def distribution(
    entry: EntryDep,
    asterism: AsterismQ = None,
    bins: Annotated[int, Query(ge=2, le=500)] = 40,
    kind: Kind = "total",
) -> out_models.DistributionResult:
    """Histogram, quartiles with bootstrap intervals and log-normal fit per asterism."""
    cols = _columns(entry, asterism, ["query", "asterism"])
    errs = entry.db.errors

    def run() -> dict[str, Any]:
        arr = errs.of_kind(kind)[:, cols]
        out = error_distribution(arr, errs.asterisms_arcmin[cols], bins=bins, seed=0)
        return {"kind": kind, "distributions": [d.to_dict() for d in out]}

    payload = _cached(entry, ("dist", tuple(cols), bins, kind), run)
    return _result(out_models.DistributionResult, entry, "distribution", payload)


@router.get("/comparison-table", operation_id="comparison_table")
def comparison_table(
    entry: EntryDep, kind: Kind = "total"
) -> out_models.ComparisonTableResult:
    """The database's quartiles and each comparison profile's error per asterism (Table 2 of
    Farley et al. 2019)."""
    _columns(entry, None, ["path", "db"])
    errs = entry.db.errors
    arr = errs.of_kind(kind)

    def run() -> dict[str, Any]:
        return dict(table(arr, errs.asterisms_arcmin, entry.db.comparisons, kind=kind).to_dict())

    payload = _cached(entry, ("ctable", kind), run)
    return _result(out_models.ComparisonTableResult, entry, "comparison-table", payload)


Parameter = Literal["r0_m", "theta0_arcsec", "heff_m", "gl_fraction"]


@router.get("/density", operation_id="error_density")
def density(
    entry: EntryDep,
    asterism: Annotated[float, Query(description="Θ in arcmin")],
    x: Parameter = "r0_m",
    bins: Annotated[int, Query(ge=4, le=300)] = 60,
    log_x: bool = False,
) -> out_models.DensityResult:
    """2-D density of error against a parameter with 25/50/75 % contours, and the correlation
    coefficients (Pearson, Spearman) of error with r0, θ0, h̄ and ground fraction."""
    col = asterism_column(entry, asterism, ["query", "asterism"])

    def run() -> dict[str, Any]:
        errors = entry.db.errors.total_nm[:, col]
        params = {c: entry.parameters[c].to_numpy() for c in
                  ("r0_m", "theta0_arcsec", "heff_m", "gl_fraction")}
        d = density_2d(params[x], errors, x, bins=bins, log_x=log_x)
        return {"asterism_arcmin": float(entry.db.errors.asterisms_arcmin[col]),
                "density": d.to_dict(),
                "correlations": [c.to_dict() for c in correlations(errors, params)]}

    payload = _cached(entry, ("density", col, x, bins, log_x), run)
    return _result(out_models.DensityResult, entry, "density", payload)


@router.get("/percentiles", operation_id="percentile_shift")
def percentiles(
    entry: EntryDep,
    a: Annotated[float, Query(description="first Θ in arcmin")],
    b: Annotated[float, Query(description="second Θ in arcmin")],
    n_named: Annotated[int, Query(ge=0, le=200)] = 10,
    full: Annotated[bool, Query(description="false: the named profiles only, without every "
                                            "profile's two percentiles")] = True,
) -> out_models.PercentileShiftResult:
    """Percentile of every profile at asterism ``a`` against ``b``; the profiles that change rank
    most are named."""
    asterism_column(entry, a, ["query", "a"])
    asterism_column(entry, b, ["query", "b"])

    def run() -> dict[str, Any]:
        errs = entry.db.errors
        res = percentile_shift(errs.total_nm, errs.asterisms_arcmin, a, b, n_named=n_named,
                               ids=entry.db.profiles.ids.tolist())
        return dict(res.to_dict(full=full))

    payload = _cached(entry, ("pct", a, b, n_named, full), run)
    return _result(out_models.PercentileShiftResult, entry, "percentiles", payload)


@router.get("/pairs", operation_id="similar_pairs")
def pairs(
    entry: EntryDep,
    asterism: Annotated[float, Query(description="Θ in arcmin")],
    r0_rtol: Annotated[float, Query(gt=0, le=0.5)] = 0.02,
    theta0_rtol: Annotated[float, Query(gt=0, le=0.5)] = 0.02,
    n_pairs: Annotated[int, Query(ge=1, le=200)] = 20,
) -> out_models.PairsResult:
    """Pairs of profiles with nearly equal r0 and θ0 but very different tomographic error."""
    col = asterism_column(entry, asterism, ["query", "asterism"])

    def run() -> dict[str, Any]:
        p = entry.parameters
        res = similar_pairs(p["r0_m"].to_numpy(), p["theta0_arcsec"].to_numpy(),
                            entry.db.errors.total_nm[:, col], r0_rtol, theta0_rtol, n_pairs,
                            ids=entry.db.profiles.ids.tolist())
        return dict(res.to_dict())

    key = ("pairs", col, r0_rtol, theta0_rtol, n_pairs)
    return _result(out_models.PairsResult, entry, "pairs", _cached(entry, key, run))


@router.post(
    "/select", operation_id="select_profiles",
    openapi_extra=contract.json_body(SelectRequest, "target percentiles, weights, how many"),
)
async def select(entry: EntryDep, request: Request) -> out_models.SelectResult:
    """Single profiles nearest to given percentiles of error, r0 and θ0 at once, ranked."""
    obj = await contract.body_json(request)
    try:
        req = work.parse_select(obj)
    except InvalidRequest as exc:
        raise contract.unprocessable(exc) from None
    return await run_in_threadpool(_select, entry, req)


def _select(entry: DatabaseEntry, req: SelectRequest) -> out_models.SelectResult:
    if req.asterisms_arcmin is None:
        cols = _columns(entry, None, ["body", "asterisms_arcmin"])
    else:
        cols = [asterism_column(entry, a, ["body", "asterisms_arcmin", k])
                for k, a in enumerate(req.asterisms_arcmin)]
    p = entry.parameters
    errs = entry.db.errors
    out = select_profiles(
        errs.total_nm[:, cols], p["r0_m"].to_numpy(), p["theta0_arcsec"].to_numpy(),
        errs.asterisms_arcmin[cols],
        targets={"error": req.error_pct, "r0": req.r0_pct, "theta0": req.theta0_pct},
        weights={str(k): v for k, v in req.weights.items()} if req.weights else None,
        n=min(req.n, len(entry.db)), joint=req.joint, ids=entry.db.profiles.ids.tolist(),
    )
    payload = {"selections": [s.to_dict() for s in out]}
    return _result(out_models.SelectResult, entry, "select", payload)
