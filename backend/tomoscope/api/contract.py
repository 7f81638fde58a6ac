"""The web side of the request contract (tomoscope.service): bodies, limits, errors.

Request bodies of the routes that take one (tomography, jobs, select) are decoded and validated
here by the service layer, not by FastAPI: the same decoder and models as the command line, off
the event loop, and errors that never echo the input (a NaN or a lone surrogate cannot be
written as JSON). Their OpenAPI request schema is the models' own, inlined.
"""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from typing import Any, TypeVar

from fastapi import HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import TypeAdapter

from tomoscope.api.jobs import Busy, EnginePool
from tomoscope.fourier.engine import Cancelled
from tomoscope.service.admission import MemoryGate, Overloaded
from tomoscope.service.errors import InvalidRequest
from tomoscope.service.jsonio import decode_json
from tomoscope.service.limits import Limits

_STATE_LOCK = threading.RLock()


def limits(request: Request) -> Limits:
    state = request.app.state
    with _STATE_LOCK:
        if getattr(state, "limits", None) is None:
            state.limits = Limits.from_settings(state.settings)
        return state.limits  # type: ignore[no-any-return]


T = TypeVar("T")

DISCONNECT_POLL_S = 0.25
"""How often a request running engine work looks whether its client is still there."""


def memory_gate(request: Request) -> MemoryGate:
    """The server's one memory gate: every door that runs work reserves through it, and the
    databases the registry loads make room in it (least recently used out first)."""
    return gate_of(request.app.state)


def gate_of(state: Any) -> MemoryGate:
    with _STATE_LOCK:
        if getattr(state, "memory_gate", None) is None:
            gate = MemoryGate(Limits.from_settings(state.settings).memory_ceiling_bytes)
            registry = getattr(state, "registry", None)
            if registry is not None:
                gate.evictors.append(registry.evict_one)
                registry.gate = gate
            jobs = getattr(state, "jobs", None)
            if jobs is not None:
                jobs.gate = gate
            state.memory_gate = gate
        return state.memory_gate  # type: ignore[no-any-return]


def client_gone() -> HTTPException:
    """The answer to a request whose client went away (it reads none): its engine work was
    cancelled at its next chunk (499, the code proxies log for it)."""
    return HTTPException(499, "the client closed the request: its work was cancelled")


async def run_engine(request: Request, pool: EnginePool, nbytes: int,
                     fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args, cancelled=...)`` on the engine pool, with ``nbytes`` reserved in the memory
    gate (503 when it does not fit), cancelled at the engine's next chunk when the client goes
    away (the engine's ``cancelled`` callable then answers true)."""
    gate = memory_gate(request)
    gone = threading.Event()

    def work() -> T:
        with gate.reserve(nbytes):
            if gone.is_set():
                raise Cancelled()
            return fn(*args, cancelled=gone.is_set)

    task = asyncio.ensure_future(pool.run(work))
    try:
        while True:
            done, _ = await asyncio.wait({task}, timeout=DISCONNECT_POLL_S)
            if done:
                return task.result()
            if not gone.is_set() and await request.is_disconnected():
                gone.set()
    except Overloaded as exc:
        raise busy(exc) from None
    except Cancelled:
        raise client_gone() from None
    finally:
        if not task.done():
            gone.set()


def unprocessable(exc: InvalidRequest, prefix: tuple[str, ...] = ("body",)) -> HTTPException:
    return HTTPException(422, exc.detail(prefix))


def busy(exc: Overloaded) -> Busy:
    return Busy(str(exc), retry_after=exc.retry_after, status_code=503)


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
