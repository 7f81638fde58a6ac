"""Jobs, selections and studies: their requests validated and their work bounded.

The same models and bounds as a tomography request (:mod:`tomoscope.service.models`,
:mod:`tomoscope.service.bounds`); the database a request runs on is the caller's (the web
service's registry), passed in as arrays and a system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from tomoscope.fourier.system import SystemConfig
from tomoscope.service import bounds
from tomoscope.service.errors import InvalidRequest, Loc, from_validation_error
from tomoscope.service.limits import Limits
from tomoscope.service.models import JobRequest, SelectRequest
from tomoscope.service.tomography import build_system

JOB_CHUNK = 1024
"""Profiles the engine holds at once in a job (its chunk): what the memory bound counts."""


def _validate(model: Any, obj: Any) -> Any:
    if not isinstance(obj, dict):
        raise InvalidRequest.one((), "must be a JSON object", "model_type")
    try:
        return model.model_validate(obj)
    except ValidationError as exc:
        raise from_validation_error(exc) from None


def parse_job(obj: Any) -> JobRequest:
    """The job request's own fields (the database it names is looked up by the caller)."""
    return _validate(JobRequest, obj)  # type: ignore[no-any-return]


@dataclass(frozen=True)
class JobPlan:
    system: SystemConfig
    asterisms_arcmin: list[float]
    estimate: bounds.Estimate
    chunk_estimate: bounds.Estimate


def _blame_database_work(est: bounds.Estimate, heights_m: NDArray[np.float64],
                         system: SystemConfig, asterism_loc: Loc) -> tuple[Loc, str]:
    """The field of a request on a database that drives its cost: the database's altitudes
    are not in the request, so a stretched layer blames the LGS altitude."""
    loc, why = bounds.blame(est, heights_m, system, ("database",), ("system",),
                            asterism_loc=asterism_loc)
    if loc and loc[0] == "database":
        if system.lgs_altitude_m is not None and est.driver == "height":
            return ("system", "lgs_altitude_m"), why
        return ("database",), why
    return loc, why


def plan_job(req: JobRequest, base: SystemConfig, heights_m: NDArray[np.float64],
             n_profiles: int, built_asterisms: list[float] | None, limits: Limits) -> JobPlan:
    """The full system, the asterisms and the work of a job; :class:`InvalidRequest` if bad."""
    system = build_system(req.system, base)
    if req.asterisms_arcmin is not None:
        asterisms = [float(a) for a in req.asterisms_arcmin]
    elif built_asterisms:
        asterisms = [float(a) for a in built_asterisms]
    else:
        asterisms = [system.asterism_diameter_arcmin]
    loc: Loc = ("asterisms_arcmin",)
    if len(asterisms) > limits.max_asterisms:
        raise InvalidRequest.one(loc, (
            f"{len(asterisms)} asterisms, more than the limit of {limits.max_asterisms}"),
            "too_long")
    for k, a in enumerate(asterisms):
        if not 0 <= a <= limits.max_asterism_arcmin:
            raise InvalidRequest.one((*loc, k), (
                f"must be within [0, {limits.max_asterism_arcmin:g}] arcmin"))
    if len(set(asterisms)) != len(asterisms):
        raise InvalidRequest.one(loc, "duplicate asterism diameters")
    ast = np.asarray(asterisms, dtype=float)
    worst = (*loc, int(np.argmax(ast)))
    chunk = bounds.estimate(heights_m, system, ast, n_profiles=min(n_profiles, JOB_CHUNK))
    total = bounds.estimate(heights_m, system, ast, n_profiles=n_profiles)
    where, why = _blame_database_work(chunk, heights_m, system, worst)
    bounds.check(chunk, limits, where, why, max_seconds=math.inf)
    where, why = _blame_database_work(total, heights_m, system, worst)
    if total.driver == "profiles":
        where, why = ("database",), f"{n_profiles} profiles × {len(asterisms)} asterisms"
    bounds.check(bounds.Estimate(0, total.seconds, total.table_samples, total.sensed_layers,
                                 total.profiles, total.driver, total.driver_layer,
                                 total.stretched_max_m),
                 limits, where, why, max_seconds=limits.max_job_seconds)
    return JobPlan(system, asterisms, total, chunk)


def parse_select(obj: Any) -> SelectRequest:
    req: SelectRequest = _validate(SelectRequest, obj)
    if req.weights is not None:
        merged = {"error": 1.0, "r0": 1.0, "theta0": 1.0, **req.weights}
        if not any(w > 0 for w in merged.values()):
            raise InvalidRequest.one(("weights",), (
                "at least one weight must be > 0 (a weight left out counts 1)"))
    return req


def study_check(heights_m: NDArray[np.float64], system: SystemConfig,
                asterisms_arcmin: Any, n_evaluations: int, limits: Limits,
                loc: Loc, what: str, plan: bool = True) -> bounds.Estimate:
    """Bound a study's engine work: ``n_evaluations`` profiles on the database's grid at
    ``asterisms_arcmin``; refused naming ``loc`` (the query parameter that sets its size)."""
    est = bounds.estimate(heights_m, system, np.atleast_1d(np.asarray(asterisms_arcmin, float)),
                          n_profiles=n_evaluations, plan=plan)
    bounds.check(est, limits, loc, what)
    return est
