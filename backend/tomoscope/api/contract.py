"""The web side of the request contract (tomoscope.service): bodies, limits, errors.

Request bodies of the routes that take one (tomography, jobs, select) are decoded and validated
here by the service layer, not by FastAPI: the same decoder and models as the command line, off
the event loop, and errors that never echo the input (a NaN or a lone surrogate cannot be
written as JSON). Their OpenAPI request schema is the models' own, inlined.
"""

from __future__ import annotations

from typing import Any, TypeVar

from fastapi import HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import TypeAdapter

from tomoscope.api.engine_pool import busy as busy  # the studies' 503 (they reserve themselves)
from tomoscope.api.state import state_of
from tomoscope.service.admission import MemoryGate
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.jsonio import decode_json
from tomoscope.service.limits import Limits

T = TypeVar("T")


def limits(request: Request) -> Limits:
    """The limits requests to this server are held to."""
    return state_of(request.app).limits


def memory_gate(request: Request) -> MemoryGate:
    """The server's one memory gate: every door that runs work reserves through it, and the
    databases the registry loads make room in it (least recently used out first)."""
    return state_of(request.app).gate


def unprocessable(exc: InvalidRequest, prefix: tuple[str, ...] = ("body",)) -> HTTPException:
    return HTTPException(422, exc.detail(prefix))


async def body_json(request: Request) -> Any:
    """The request's JSON body, decoded off the event loop (422 naming ``body`` if none)."""
    raw = await request.body()
    try:
        return await run_in_threadpool(decode_json, raw)
    except InvalidRequest as exc:
        raise unprocessable(exc) from None


def inline_schema(tp: Any) -> dict[str, Any]:
    """JSON schema of ``tp`` with its definitions inlined (for ``openapi_extra``)."""
    schema = TypeAdapter(tp).json_schema()
    defs = schema.pop("$defs", {})

    def resolve(node: Any) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                return resolve(defs[ref.removeprefix("#/$defs/")])
            return {k: resolve(v) for k, v in node.items()}
        if isinstance(node, list):
            return [resolve(v) for v in node]
        return node

    return resolve(schema)  # type: ignore[no-any-return]


def json_body(tp: Any, description: str) -> dict[str, Any]:
    """``openapi_extra`` declaring a required JSON request body of type ``tp``."""
    return {"requestBody": {"required": True, "description": description,
                            "content": {"application/json": {"schema": inline_schema(tp)}}}}
