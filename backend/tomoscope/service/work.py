"""Jobs, selections and studies: their requests validated and their work bounded.

The same models and bounds as a tomography request (:mod:`tomoscope.service.models`,
:mod:`tomoscope.service.bounds`); the database a request runs on is the caller's (the web
service's registry), passed in as arrays and a system.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from tomoscope.fourier.refined import FINEST_OF_REFINED
from tomoscope.fourier.system import SystemConfig
from tomoscope.service import bounds
from tomoscope.service.errors import InvalidRequest, Loc, from_validation_error
from tomoscope.service.limits import Limits
from tomoscope.service.models import JobRequest, SelectRequest
from tomoscope.service.tomography import build_system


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


JOB_FIELDS = bounds.Fields(system=("system",), asterisms=("asterisms_arcmin",))
"""A job's costly fields: the database (its profiles and altitudes) is not the request's to
change, so a stretched layer is put on the LGS altitude and the time on the system."""


def plan_job(req: JobRequest, base: SystemConfig, heights_m: NDArray[np.float64],
             n_profiles: int, built_asterisms: list[float] | None, limits: Limits) -> JobPlan:
    """The full system, the asterisms and the work of a job; :class:`InvalidRequest` if bad.

    A job is one engine call over the database, in the engine's chunks: its memory is held to
    a request's, its time to a job's."""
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
    total = bounds.estimate(heights_m, system, ast, n_profiles=n_profiles)
    bounds.check(total, heights_m, limits, JOB_FIELDS, max_seconds=limits.max_job_seconds,
                 what=f"the job ({n_profiles} profiles × {len(asterisms)} asterisms)")
    return JobPlan(system, asterisms, total)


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
                loc: Loc, what: str, plan: bool = True,
                asterism_loc: Loc | None = None,
                finest_share: float = FINEST_OF_REFINED) -> bounds.Estimate:
    """Bound a study's engine work: ``n_evaluations`` profiles on the database's grid at
    ``asterisms_arcmin``; refused naming ``loc`` (the query parameter that sets its size) when
    the count drives the cost, else the system's field that does."""
    est = bounds.estimate(heights_m, system, np.atleast_1d(np.asarray(asterisms_arcmin, float)),
                          n_profiles=n_evaluations, plan=plan, finest_share=finest_share)
    bounds.check(est, heights_m, limits, bounds.Fields(
        system=("system",), profiles=loc, asterisms=asterism_loc, profiles_noun="evaluations"),
        what=what)
    return est


def build_check(heights_m: NDArray[np.float64], n_profiles: int, system: SystemConfig,
                asterisms_arcmin: Any, limits: Limits, fields: bounds.Fields,
                chunk_size: int | None = None, what: str = "the build") -> bounds.Estimate:
    """Bound a database build (``n_profiles`` on the grid ``heights_m``, in the engine's chunks):
    its memory to a request's, its time to a job's; refused naming the field that drives it."""
    from tomoscope.database.build import DEFAULT_CHUNK_SIZE

    est = bounds.estimate(heights_m, system, np.atleast_1d(np.asarray(asterisms_arcmin, float)),
                          n_profiles=n_profiles,
                          chunk=DEFAULT_CHUNK_SIZE if chunk_size is None else chunk_size)
    bounds.check(est, heights_m, limits, fields, max_seconds=limits.max_job_seconds, what=what)
    return est
