"""Studies that need new engine evaluations (docs/design.md#analyses, items 2, 5 and 7).

Thin wrappers over :mod:`tomoscope.analysis.scaling` (error against asterism diameter and its
power-law fit, Farley et al. 2019 §4.1), :mod:`tomoscope.analysis.averaging` (what averaging
does to the error, §4.4) and :mod:`tomoscope.analysis.compression_sweep` (error against the
number of equivalent layers, Fusco et al. 1999). Unlike the other analyses these call the
engine, so they run on the engine pool (503 + Retry-After when it is full, like ``POST
/tomography``), are cancelled at the engine's next chunk when their client goes away (499),
and their answers are kept in memory per database and parameters (databases never change).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request

from tomoscope.analysis.averaging import averaging_study
from tomoscope.analysis.compression_sweep import MAX_UNION_LAYERS, compression_sweep
from tomoscope.analysis.scaling import (
    DEFAULT_DIAMETERS_ARCMIN,
    RESIDUAL_THRESHOLD,
    asterism_scaling,
)
from tomoscope.api import contract, engine_pool
from tomoscope.api.deps import EnginePoolDep, EntryDep, SettingsDep, asterism_column, unprocessable
from tomoscope.api.registry import DatabaseEntry, finite_list
from tomoscope.fourier import SystemConfig, tomographic_error
from tomoscope.fourier.plan import COMPRESSED_FINEST_SHARE
from tomoscope.service import work
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.limits import Limits
from tomoscope.service.results import (
    AveragedStats,
    AveragingResult,
    CompressedProfile,
    CompressionResult,
    ScalingFitOut,
    ScalingItem,
    ScalingResult,
)

router = APIRouter(prefix="/databases/{db}", tags=["studies"])
T = TypeVar("T")

MAX_SCALING_IDS = 8
"""Profiles per scaling request: each costs one engine evaluation per sampled diameter."""
COMPRESSION_N_LAYERS = (1, 2, 4, 8, 16)
"""Default N of the compression sweep: enough to show the error settling, cheap to evaluate."""
COMPRESSION_SAMPLE = 100
"""Default random sample of the compression sweep (seeded), ~1 % of the default database: the
engine's cost grows with Θ (the sweep at Θ = 4′ costs ~6× that at 1′), and 100 profiles keep
the first request within seconds at every built Θ; ask for more with ``sample``."""
COMPRESSION_RTOL = 1e-2
"""Engine accuracy target of the compression sweep: 1 % (the engine's default is 0.2 %). It makes
the sweep ~2.5× cheaper and moves its percentiles by < 0.5 % (measured on the default database at
Θ = 2′), far less than the sampling scatter of percentiles over a few hundred profiles."""
MAX_COMPRESSION_SAMPLE = 1000
MAX_COMPRESSION_N = 12


# --- cache -------------------------------------------------------------------------------------


Cancel = Callable[[], bool]
"""Asked by the engine between chunks: true once the request's client has gone."""


async def _cached(request: Request, pool: Any, entry: DatabaseEntry, key: tuple[Any, ...],
                  fn: Callable[[Cancel], Any], nbytes: int) -> Any:
    """``fn(cancelled)``'s result, computed once per database and key on the engine pool with
    its estimated memory ``nbytes`` reserved in the server's memory gate, and cancelled at the
    engine's next chunk when the client goes away (499; nothing is kept). Concurrent requests
    for the same key wait for the first one's result; when the first is cancelled, the next
    computes it under its own client's cancellation."""
    key = ("studies", *key)
    hit = entry.cache.get(key)
    if hit is not None:  # a cached answer takes no engine thread
        return hit

    def compute(cancelled: Cancel) -> Any:
        return entry.cache.get_or_compute(key, lambda: fn(cancelled))

    return await engine_pool.run_engine(request, pool, nbytes, compute)


def _evaluator(system: SystemConfig, cancelled: Cancel | None,
               rtol: float | None = None) -> Callable[..., Any]:
    """The analyses' engine evaluator (total error), with the request's cancellation."""
    extra: dict[str, Any] = {} if rtol is None else {"rtol": rtol}

    def evaluate(heights_m: Any, cn2dh: Any, asterisms_arcmin: Any) -> Any:
        res = tomographic_error(heights_m, cn2dh, system, asterisms_arcmin,
                                cancelled=cancelled, **extra)
        return np.asarray(res.total_nm, dtype=float)

    return evaluate


def _list(values: Any) -> list[Any]:
    return finite_list(np.asarray(values, dtype=float))


def _num(value: Any) -> float | None:
    v = float(value)
    return v if np.isfinite(v) else None


# --- scaling -----------------------------------------------------------------------------------


def _scaling_targets(entry: DatabaseEntry, ids: str | None) -> list[tuple[str, str, str]]:
    """(id, name, kind) of the profiles asked for; default: the comparison profiles."""
    comparisons = {c.name: c for c in entry.db.comparisons}
    if ids is None:
        if not comparisons:
            raise unprocessable(["query", "ids"], "this database has no comparison profiles: "
                                "name profile ids")
        return [(c.name, c.name, c.kind) for c in entry.db.comparisons[:MAX_SCALING_IDS]]
    wanted = list(dict.fromkeys(s.strip() for s in ids.split(",") if s.strip()))
    if not wanted:
        raise unprocessable(["query", "ids"], "no id given")
    if len(wanted) > MAX_SCALING_IDS:
        raise unprocessable(["query", "ids"], f"more than {MAX_SCALING_IDS} ids")
    out = []
    for w in wanted:
        if w in comparisons:
            out.append((w, w, comparisons[w].kind))
            continue
        try:
            entry.db.index_of(w)
        except KeyError:
            raise HTTPException(
                404, f"unknown profile id {w!r} in database {entry.id!r}") from None
        out.append((w, w, "profile"))
    return out


def _scaling(entry: DatabaseEntry, targets: list[tuple[str, str, str]],
             cancelled: Cancel | None = None) -> ScalingResult:

    db = entry.db
    theta = np.asarray(DEFAULT_DIAMETERS_ARCMIN, dtype=float)
    comparisons = {c.name: c for c in db.comparisons}
    ev = _evaluator(db.system, cancelled)
    # Database profiles share one altitude grid: one engine call for all of them.
    rows = [db.index_of(i) for i, _, kind in targets if kind == "profile"]
    fits: dict[str, tuple[Any, int]] = {}
    if rows:
        f = asterism_scaling(db.profiles.heights_m, db.profiles.cn2dh[rows], db.system, theta,
                             evaluate=ev)
        for k, (i, _, _) in enumerate(t for t in targets if t[2] == "profile"):
            fits[i] = (f, k)
    for i, _, kind in targets:
        if kind != "profile":
            c = comparisons[i]
            fits[i] = (asterism_scaling(c.heights_m, c.cn2dh, db.system, theta, evaluate=ev), 0)
    items = []
    for i, name, kind in targets:
        f, k = fits[i]
        items.append(ScalingItem(
            id=i, name=name, kind=kind, total_nm=_list(f.errors_nm[k]),
            fit=ScalingFitOut(
                alpha=_num(f.alpha[k]), beta=_num(f.beta[k]),
                sigma0_nm2=_num(f.sigma0_nm[k] ** 2),
                model_nm=_list(f.model_nm(theta)[k]), residual=_list(f.residual[k]),
                max_abs_residual=_num(f.max_abs_residual[k]), flagged=bool(f.flag[k]),
            ),
        ))
    return ScalingResult(database=entry.id, asterisms_arcmin=theta.tolist(),
                         threshold=RESIDUAL_THRESHOLD, items=items)


def _bound_scaling(entry: DatabaseEntry, targets: list[tuple[str, str, str]],
                   limits: Limits) -> int:
    """Refuse a scaling study over the limits; its peak memory (its calls run one by one)."""

    db = entry.db
    comparisons = {c.name: c for c in db.comparisons}
    n_rows = sum(1 for t in targets if t[2] == "profile")
    loc = ("query", "ids")
    seconds = 0.0
    peak = 0
    # the quadrature plans of the 17 diameters are made once and shared by the calls
    plan = True
    if n_rows:
        est = work.study_check(db.profiles.heights_m, db.system, DEFAULT_DIAMETERS_ARCMIN,
                               n_rows, limits, loc, "the profiles asked for")
        seconds, peak, plan = est.seconds, est.bytes, False
    for i, _, kind in targets:
        if kind != "profile":
            c = comparisons[i]
            est = work.study_check(np.asarray(c.heights_m, dtype=float), db.system,
                                   DEFAULT_DIAMETERS_ARCMIN, 1, limits, loc,
                                   f"comparison profile {i}", plan=plan)
            seconds += est.seconds
            peak = max(peak, est.bytes)
            plan = False
    _check_total(seconds, limits, loc)
    return peak


def _check_total(seconds: float, limits: Limits, loc: tuple[str, ...]) -> None:
    if seconds > limits.max_request_seconds:
        raise unprocessable(list(loc), (
            f"the study would take about {seconds:.3g} s, over the limit of "
            f"{limits.max_request_seconds:g} s per request"), "work_limit")


@router.get("/scaling", operation_id="asterism_scaling")
async def scaling(
    request: Request,
    entry: EntryDep,
    pool: EnginePoolDep,
    ids: Annotated[str | None, Query(
        max_length=2000,
        description=f"comma-separated profile ids or comparison-profile names, at most "
                    f"{MAX_SCALING_IDS} (default: the comparison profiles)")] = None,
) -> ScalingResult:
    """Total error at Θ = 0 … 4 arcmin (17 diameters) of chosen profiles, and the fit of
    σ² = α Θ^β + σ0² to each (Farley et al. 2019, §4.1), for the database's system."""
    targets = _scaling_targets(entry, ids)
    nbytes = _bound(lambda: _bound_scaling(entry, targets, contract.limits(request)))
    key = ("scaling", tuple(t[0] for t in targets))
    return await _cached(request, pool, entry, key,  # type: ignore[no-any-return]
                         lambda cancelled: _scaling(entry, targets, cancelled), nbytes)


# --- averaging ---------------------------------------------------------------------------------


def _averaging(entry: DatabaseEntry, col: int, n: int,
               cancelled: Cancel | None = None) -> AveragingResult:

    db, p = entry.db, entry.parameters
    a = float(db.errors.asterisms_arcmin[col])
    s = averaging_study(db.profiles.heights_m, db.profiles.cn2dh, db.errors.total_nm[:, col], a,
                        r0_m=p["r0_m"].to_numpy(), theta0_arcsec=p["theta0_arcsec"].to_numpy(),
                        n=n, system=db.system, evaluate=_evaluator(db.system, cancelled),
                        ids=db.profiles.ids.tolist())

    def stats(kind: str) -> AveragedStats:
        st = s.stats[kind]
        return AveragedStats(total_nm=_list(st["error_nm"]), r0_m=_list(st["r0_m"]),
                             theta0_arcsec=_list(st["theta0_arcsec"]),
                             gl_fraction=_list(st["gl_fraction"]))

    return AveragingResult(
        database=entry.id, asterism_arcmin=a, n=s.n.tolist(), ids=list(s.ids or []),
        distance=_list(s.distance), mean=stats("mean"), median=stats("median"),
        member_error_nm=_list(s.member_error_nm),
        member_median_error_nm=_list(s.member_median_error_nm),
        reference_total_cn2dh=s.reference_total_cn2dh,
    )


@router.get("/averaging", operation_id="averaging_study")
async def averaging(
    request: Request,
    entry: EntryDep,
    pool: EnginePoolDep,
    asterism: Annotated[float, Query(description="Θ in arcmin, one the database was built at")],
    n: Annotated[int, Query(ge=1, le=100, description="profiles averaged")] = 50,
) -> AveragingResult:
    """The ``n`` profiles nearest to the joint median of r0, θ0 and error, averaged cumulatively
    (mean, and normalised median): the averages' error, r0, θ0 and ground fraction against N
    (Farley et al. 2019, §4.4)."""
    col = asterism_column(entry, asterism, ["query", "asterism"])
    n = min(n, len(entry.db))
    est = _bound(lambda: work.study_check(
        entry.db.profiles.heights_m, entry.db.system, asterism, 2 * n, contract.limits(request),
        ("query", "n"), f"averaging {n} profiles"))
    return await _cached(request, pool, entry,  # type: ignore[no-any-return]
                         ("averaging", col, n),
                         lambda cancelled: _averaging(entry, col, n, cancelled), est.bytes)


# --- compression -------------------------------------------------------------------------------


def _n_layers(text: str | None, n_input: int) -> list[int]:
    if text is None:
        return [n for n in COMPRESSION_N_LAYERS if n <= n_input] or [1]
    loc = ["query", "n_layers"]
    try:
        values = sorted({int(s) for s in text.split(",") if s.strip()})
    except ValueError:
        raise unprocessable(loc, "comma-separated integers expected") from None
    if not values:
        raise unprocessable(loc, "no value given")
    if len(values) > MAX_COMPRESSION_N:
        raise unprocessable(loc, f"more than {MAX_COMPRESSION_N} values")
    if values[0] < 1 or values[-1] > n_input:
        raise unprocessable(loc, f"each N must be in 1 … {n_input} (the database's layers)")
    return values


def _compression(entry: DatabaseEntry, asterism: float, ns: list[int], sample: int, seed: int,
                 method: str, profile: str | None = None,
                 cancelled: Cancel | None = None) -> CompressionResult:

    db = entry.db
    ev = _evaluator(db.system, cancelled, rtol=COMPRESSION_RTOL)
    s = compression_sweep(db.profiles.heights_m, db.profiles.cn2dh, [asterism], n_layers=ns,
                          sample=sample, seed=seed, method=method, evaluate=ev)
    one = None
    if profile is not None:
        # the one profile compressed the same way (its percentiles are its own error)
        row = db.index_of(profile)
        p = compression_sweep(db.profiles.heights_m, db.profiles.cn2dh[[row]], [asterism],
                              n_layers=ns, sample=None, method=method, evaluate=ev)
        one = CompressedProfile(id=profile, error_nm=_list(p.error_percentiles_nm[:, 1, 0]),
                                full_nm=_num(p.reference_percentiles_nm[1, 0]))
    keys = [f"{q:g}" for q in s.percentiles]
    return CompressionResult(
        database=entry.id, asterism_arcmin=asterism, method=s.method,
        n_layers=s.n_layers.tolist(),
        percentiles_nm={k: _list(s.error_percentiles_nm[:, i, 0]) for i, k in enumerate(keys)},
        ratio_percentiles={k: _list(s.ratio_percentiles[:, i, 0]) for i, k in enumerate(keys)},
        full_nm=_list(s.reference_percentiles_nm[:, 0]),
        sample_size=int(s.sample_index.size), n_database=s.n_database, seed=seed,
        elapsed_s=s.elapsed_s, profile=one,
    )


def _bound_compression(entry: DatabaseEntry, asterism: float, ns: list[int], sample: int,
                       limits: Limits) -> int:
    """The sample's uncompressed errors (one call), then for each N the calls the sweep makes
    (:func:`tomoscope.analysis.compression_sweep.evaluate_ragged`: MAX_UNION_LAYERS // N
    compressed profiles per call on the union of their altitudes, each call its own grid),
    counted on an evenly spaced grid up to the database's top altitude with the refinement
    of compressed profiles (COMPRESSED_FINEST_SHARE); returns the peak memory (the calls run
    one by one)."""
    h = entry.db.profiles.heights_m
    loc = ("query", "sample")
    what = f"a sample of {sample} profiles at {asterism:g} arcmin"
    whole = work.study_check(h, entry.db.system, asterism, sample, limits, loc, what)
    seconds, peak = whole.seconds, whole.bytes
    top = float(h.max())
    for n in ns:
        if n >= h.size:  # the profiles as they are: the database's grid, one call
            seconds += whole.seconds
            continue
        per_call = min(sample, max(1, MAX_UNION_LAYERS // n))
        layers = min(MAX_UNION_LAYERS, per_call * n)
        grid = np.linspace(0.0, top, layers) if layers > 1 else np.array([top])
        one = work.study_check(grid, entry.db.system, asterism, per_call, limits, loc, what,
                               finest_share=COMPRESSED_FINEST_SHARE)
        seconds += -(-sample // per_call) * one.seconds
        peak = max(peak, one.bytes)
    _check_total(seconds, limits, loc)
    return peak


def _bound(check: Callable[[], T]) -> T:
    try:
        return check()
    except InvalidRequest as exc:
        raise contract.unprocessable(exc, ()) from None


@router.get("/compression", operation_id="compression_sweep")
async def compression(
    request: Request,
    entry: EntryDep,
    pool: EnginePoolDep,
    settings: SettingsDep,
    asterism: Annotated[float, Query(description="Θ in arcmin")],
    n_layers: Annotated[str | None, Query(
        max_length=200, description="comma-separated N (default "
        + ",".join(map(str, COMPRESSION_N_LAYERS)) + ")")] = None,
    sample: Annotated[int, Query(ge=1, le=MAX_COMPRESSION_SAMPLE,
                                 description="seeded random sample of profiles")
                      ] = COMPRESSION_SAMPLE,
    seed: Annotated[int, Query(ge=0, le=2**32 - 1)] = 0,
    method: Literal["equal-height", "equal-turbulence"] = "equal-height",
    profile: Annotated[str | None, Query(
        max_length=200, description="a profile id: its own error compressed the same way")] = None,
) -> CompressionResult:
    """10/50/90 % of the error of a seeded random sample of profiles, each compressed to N
    equivalent layers (Fusco et al. 1999; r0 and θ0 kept exact), against N (engine accuracy
    target 1 %)."""
    if not (np.isfinite(asterism) and 0 <= asterism <= settings.max_asterism_arcmin):
        raise unprocessable(["query", "asterism"],
                            f"must be in 0 … {settings.max_asterism_arcmin:g} arcmin")
    ns = _n_layers(n_layers, int(entry.db.profiles.heights_m.size))
    sample = min(sample, len(entry.db))
    if profile is not None:
        try:
            entry.db.index_of(profile)
        except KeyError:
            raise HTTPException(
                404, f"unknown profile id {profile!r} in database {entry.id!r}") from None
    n_bound = sample + (1 if profile is not None else 0)
    nbytes = _bound(lambda: _bound_compression(entry, float(asterism), ns, n_bound,
                                               contract.limits(request)))
    key = ("compression", float(asterism), tuple(ns), sample, seed, method, profile)
    return await _cached(request, pool, entry, key,  # type: ignore[no-any-return]
                         lambda cancelled: _compression(entry, float(asterism), ns, sample,
                                                        seed, method, profile, cancelled),
                         nbytes)
