"""``POST /tomography``: the tomographic error of profiles sent in the request.

Same body, same validation and same answer as ``tomoscope tomo``: both call
:mod:`tomoscope.service.tomography` (parse, bound, evaluate in batches); this adapter adds the
engine pool, the memory ceiling and the HTTP shape of errors (422 naming the field in ``loc``,
``["body", "system", "n_lgs"]``, or ``["body", 3, "profile", "cn2dh", 0]`` for a list item).

The body's schema is a union of the named component ``TomographyRequest`` and an array of it:
client generators (openapi-python-client, openapi-generator) need the object named, not inlined,
to generate the call. ``GET /tomography/example`` answers a ready request of that component,
which is what puts it among the schema's components.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool

from tomoscope.api import contract
from tomoscope.api.deps import LARGE_ENGINE_WORK, EnginePoolDep
from tomoscope.api.engine_pool import run_engine
from tomoscope.atmosphere.reference import reference_profile
from tomoscope.service import tomography as service
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.models import ProfileIn, SystemIn, TomographyRequest
from tomoscope.service.results import TomographyResult

router = APIRouter(tags=["tomography"])

_REQUEST_REF = {"$ref": "#/components/schemas/TomographyRequest"}
BODY: dict[str, Any] = {"requestBody": {
    "required": True,
    "description": "the JSON request of `tomoscope tomo`: one request or a list of them",
    "content": {"application/json": {"schema": {
        "anyOf": [_REQUEST_REF, {"type": "array", "items": _REQUEST_REF, "minItems": 1}],
        "title": "TomographyBody"}}}}}


@router.post(
    "/tomography",
    operation_id="tomography",
    openapi_extra=BODY,
    dependencies=[LARGE_ENGINE_WORK],
    responses={422: {"description": "bad input or over a work limit; `loc` names the field"}},
)
async def tomography(request: Request, pool: EnginePoolDep,
                     ) -> TomographyResult | list[TomographyResult]:
    """Tomographic error (total, tomography, noise in nm) of one profile or a list of them.

    The body is the JSON request of ``tomoscope tomo``; a list is answered by a list, in order.
    A malformed request, or one whose estimated work exceeds the limits, gets 422 naming the
    field (``loc``), as the command's exit status 2 does.
    """
    obj = await contract.body_json(request)
    try:
        parsed = await run_in_threadpool(service.parse, obj, contract.limits(request))
    except InvalidRequest as exc:
        raise contract.unprocessable(exc) from None
    results = await run_engine(request, pool, parsed.estimated_bytes,
                               lambda cancelled: service.evaluate(parsed, cancelled=cancelled))
    return results if parsed.many else results[0]


@router.get("/tomography/example", operation_id="tomography_example",
            response_model=TomographyRequest, response_model_exclude_unset=True)
def tomography_example() -> TomographyRequest:
    """A request to start from: ESO's 35-layer median profile (r0 and fractions) on the
    reference system at Θ = 2′. ``POST /tomography`` takes it as it is, or a list of such."""
    p = reference_profile("eso35-median")
    return TomographyRequest(
        profile=ProfileIn(heights_m=p.heights_m.tolist(), cn2dh=p.cn2dh.tolist()),
        system=SystemIn(asterism_diameter_arcmin=2.0))
