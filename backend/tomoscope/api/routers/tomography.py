"""``POST /tomography``: the tomographic error of profiles sent in the request.

Same body, same validation and same answer as ``tomoscope tomo``: both call
:mod:`tomoscope.service.tomography` (parse, bound, evaluate in batches); this adapter adds the
engine pool, the memory ceiling and the HTTP shape of errors (422 naming the field in ``loc``,
``["body", "system", "n_lgs"]``, or ``["body", 3, "profile", "cn2dh", 0]`` for a list item).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.concurrency import run_in_threadpool

from tomoscope.api import contract
from tomoscope.api.deps import EnginePoolDep
from tomoscope.service import tomography as service
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.models import TomographyRequest, TomographyResult

router = APIRouter(tags=["tomography"])


@router.post(
    "/tomography",
    operation_id="tomography",
    openapi_extra=contract.json_body(
        TomographyRequest | list[TomographyRequest],
        "the JSON request of `tomoscope tomo`: one request or a list of them"),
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
    results = await contract.run_engine(request, pool, parsed.estimated_bytes, service.evaluate,
                                        parsed)
    return results if parsed.many else results[0]
