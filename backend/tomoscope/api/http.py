"""HTTP mechanics the middleware and the routers share: the app path, JSON answers sent from a
middleware, the methods table (HEAD, 405), the body size limit, compression, gzip and ETags of
answers built once, and the error bodies (422, 499-less disconnects, 503, 507, 500)."""

from __future__ import annotations

import asyncio
import gzip
import json
import logging
import math
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.gzip import GZipMiddleware
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from tomoscope.api.engine_pool import Busy
from tomoscope.api.jobs import STORAGE_FULL
from tomoscope.cache import MemoryCache
from tomoscope.database import store

log = logging.getLogger("tomoscope.api")

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

def app_path(scope: Scope) -> str:
    """The request's path inside the app (``root_path``, when the app is mounted, taken off)."""
    root = scope.get("root_path", "")
    path: str = scope["path"]
    return path[len(root):] if root and path.startswith(root) else path


async def send_json(send: Send, status: int, detail: Any,
                    headers: Iterable[tuple[str, str]] = ()) -> None:
    """A complete ``{"detail": ...}`` JSON answer, sent from a middleware."""
    body = json.dumps({"detail": detail}, ensure_ascii=True).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode("latin-1"), v.encode("latin-1")) for k, v in headers]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


class MethodTable:
    """The methods of every route by path: HEAD is answered wherever GET is (as GET, its body
    left out), and a method a path does not take gets 405 with the ``Allow`` header of that
    path (the static files mounted at ``/`` would otherwise answer it, with their own)."""

    def __init__(self, app: ASGIApp, routes: list[tuple[re.Pattern[str], frozenset[str]]],
                 cors: bool) -> None:
        self.app = app
        self.routes = routes
        self.cors = cors

    def allowed(self, path: str) -> set[str] | None:
        methods: set[str] = set()
        for regex, m in self.routes:
            if regex.match(path):
                methods |= m
        if not methods:
            return None
        if "GET" in methods:
            methods.add("HEAD")
        return methods

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = app_path(scope)
        methods = self.allowed(path)
        method = scope["method"]
        if methods is None or method in methods - {"HEAD"}:
            await self.app(scope, receive, send)
            return
        if method == "HEAD" and "GET" in methods:
            await self.app({**scope, "method": "GET"}, receive, _bodiless(send))
            return
        if method == "OPTIONS" and self.cors:
            await self.app(scope, receive, send)  # CORS preflight: the CORS middleware's
            return
        allow = ", ".join(sorted(methods))
        await send_json(send, 405, f"method {method} not allowed here (allowed: {allow})",
                        [("allow", allow)])


def _bodiless(send: Send) -> Send:
    """``send`` that passes the head of an answer (its Content-Length included) and no body."""

    async def head_only(message: Message) -> None:
        if message["type"] == "http.response.body":
            message = {**message, "body": b""}
        await send(message)

    return head_only


def route_methods(routers: Iterable[APIRouter], prefix: str, app: FastAPI
                  ) -> list[tuple[re.Pattern[str], frozenset[str]]]:
    """(path regex, methods) of the routes of ``routers`` mounted at ``prefix`` and of the
    application's own routes (the dashboard's pages, the docs)."""
    out = []
    pairs = [(prefix, r) for router in routers for r in router.routes]
    pairs += [("", r) for r in app.router.routes]
    for pre, route in pairs:
        if isinstance(route, APIRoute) and route.methods:
            regex, _, _ = compile_path(pre + route.path)
            out.append((regex, frozenset(route.methods)))
    return out


class _TooLarge(Exception):
    pass


class BodySizeLimit:
    """413 for request bodies over ``max_bytes``, by Content-Length or by counting the stream."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def _reject(self, send: Send) -> None:
        body = json.dumps({"detail": f"request body larger than {self.max_bytes} bytes"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                try:
                    too_big = int(v) > self.max_bytes
                except ValueError:
                    too_big = False
                if too_big:
                    await self._reject(send)
                    return
        seen = 0
        started = False
        rejected = False

        async def counting_receive() -> Message:
            nonlocal seen, rejected, started
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes and not rejected:
                    # Answer now: the framework may turn an error raised while reading the
                    # body into a 400 of its own, which is then dropped below.
                    rejected = True
                    if not started:
                        started = True
                        await self._reject(send)
                    raise _TooLarge()
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal started
            if rejected:
                return
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except _TooLarge:
            pass


class Compression(GZipMiddleware):
    """Starlette's gzip middleware, bypassed for clients that refuse gzip (``gzip;q=0``).

    Starlette's own test is a substring search for "gzip" in Accept-Encoding.
    """

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and not accepts_gzip_header(
                Headers(scope=scope).get("accept-encoding", "")):
            await self.app(scope, receive, send)
            return
        await super().__call__(scope, receive, send)


def accepts_gzip(request: Request) -> bool:
    """Whether the client takes gzip: listed in Accept-Encoding (or ``*``) and not with q=0."""
    return accepts_gzip_header(request.headers.get("accept-encoding", ""))


def accepts_gzip_header(value: str) -> bool:
    """:func:`accepts_gzip` for the raw header value (RFC 9110 section 12.5.3)."""
    for part in value.lower().split(","):
        name, _, params = part.strip().partition(";")
        if name.strip() in ("gzip", "*"):
            q = params.strip()
            return not (q.startswith("q=") and _float(q[2:]) == 0.0)
    return False


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return 1.0


def etag_matches(request: Request, etag: str) -> bool:
    """``If-None-Match`` names ``etag`` (a list, ``*`` and weak forms ``W/"..."`` included).

    Weak comparison, as RFC 9110 section 13.1.2 asks for If-None-Match: a proxy that compressed
    the answer may have marked the tag weak.
    """
    header = request.headers.get("if-none-match")
    if not header:
        return False
    bare = etag.removeprefix("W/")
    for tag in header.split(","):
        tag = tag.strip()
        if tag == "*" or tag.removeprefix("W/") == bare:
            return True
    return False


STATIC_CACHE_BYTES = 64 * 1024 * 1024
"""Bound of the gzip forms kept when no cache is given (plotly.js's is ~1.4 MB)."""
_STATIC_CACHE = MemoryCache(STATIC_CACHE_BYTES)


class Precompressed:
    """The gzip form of one immutable file (or of bytes made from it), compressed on first use
    and kept in ``cache``.

    plotly.min.js is ~4.8 MB; compressing it per request (as a middleware would) costs more CPU
    than the transfer it saves on a fast link; compressed once, it costs nothing more.
    """

    def __init__(self, path: Path, cache: MemoryCache | None = None,
                 content: Callable[[], bytes] | None = None) -> None:
        self.path = path
        self.cache = cache if cache is not None else _STATIC_CACHE
        self._content = content or path.read_bytes

    def raw_bytes(self) -> bytes:
        return self.cache.get_or_compute(("static", str(self.path), "raw"), self._content)

    def gzip_bytes(self) -> bytes:
        return self.cache.get_or_compute(
            ("static", str(self.path), "gzip"),
            lambda: gzip.compress(self._content(), compresslevel=6, mtime=0))


def _json_safe_scalar(v: Any) -> bool:
    if v is None or isinstance(v, bool):
        return True
    if isinstance(v, int):
        return abs(v) < 2**63
    if isinstance(v, float):
        return math.isfinite(v)
    return isinstance(v, str) and len(v) <= 200


MAX_VALIDATION_ERRORS = 50
"""Validation errors listed in one 422 (the first ones)."""


def validation_body(errors: list[Any]) -> bytes:
    """The 422 body for request validation errors: ``loc``, ``msg``, ``type`` of each, the
    rejected value only when it is a short JSON scalar (an echoed 7 MB list, NaN or a lone
    surrogate would cost seconds or could not be written), at most
    :data:`MAX_VALIDATION_ERRORS` of them."""
    detail = []
    for e in errors[:MAX_VALIDATION_ERRORS]:
        item: dict[str, Any] = {
            "loc": [x if isinstance(x, (int, str)) else str(x) for x in e.get("loc", ())],
            "msg": str(e.get("msg", "")),
            "type": str(e.get("type", "")),
        }
        if "input" in e and _json_safe_scalar(e["input"]):
            item["input"] = e["input"]
        ctx = e.get("ctx")
        if isinstance(ctx, dict):
            item["ctx"] = {str(k): v if _json_safe_scalar(v) else str(v)[:200]
                           for k, v in ctx.items()}
        detail.append(item)
    return json.dumps({"detail": detail}, ensure_ascii=True, allow_nan=False).encode()


class AnsweredErrors:
    """Keeps an exception that was answered already (the error middleware sends its 500, logs
    and raises again) from reaching uvicorn, which would close the connection at once: the
    client could then see a reset instead of the 500."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        answered = False

        async def tracking_send(message: Message) -> None:
            nonlocal answered
            await send(message)
            if message["type"] == "http.response.body" and not message.get("more_body", False):
                answered = True

        try:
            await self.app(scope, receive, tracking_send)
        except Exception:
            if not answered:
                raise



def add_error_answers(app: FastAPI) -> None:
    """The answers of errors: 422 bodies without echoed input, 503/429 with Retry-After, a
    damaged database file named, a client gone before its body was read, a full storage (507),
    and never a traceback (500)."""

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> Response:
        # Built off the event loop: a large invalid body does not hold up other requests.
        body = await asyncio.to_thread(validation_body, list(exc.errors()))
        return Response(body, status_code=422, media_type="application/json")

    @app.exception_handler(Busy)
    async def busy(request: Request, exc: Busy) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=exc.status_code,
                            headers={"Retry-After": str(exc.retry_after)})

    @app.exception_handler(store.DatabaseError)
    async def damaged(request: Request, exc: store.DatabaseError) -> JSONResponse:
        # A database file on the server that does not load (damaged after the start): the
        # client learns which file and why, not the server's directories.
        log.error("database file unusable on %s %s: %s", request.method, request.url.path, exc)
        reason = str(exc).removeprefix(f"{exc.path}: ")
        return JSONResponse({"detail": f"database file {exc.path.name}: {reason}"},
                            status_code=500)

    @app.exception_handler(ClientDisconnect)
    async def gone(request: Request, exc: ClientDisconnect) -> Response:
        # the client closed the connection before its body was read: nothing to answer
        log.info("client disconnected before its request was read: %s %s", request.method,
                 request.url.path)
        return Response(status_code=400)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        if isinstance(exc.__cause__, ClientDisconnect):  # FastAPI's 400 for a form cut short
            return await gone(request, exc.__cause__)
        return await http_exception_handler(request, exc)

    @app.exception_handler(OSError)
    async def storage(request: Request, exc: OSError) -> Response:
        if exc.errno in STORAGE_FULL:
            # the writers are atomic and the queue, store and registry change only after a
            # write succeeded: nothing was kept of this request
            log.warning("storage full on %s %s: %s", request.method, request.url.path,
                        exc.strerror)
            return JSONResponse({"detail": f"the server's storage is full ({exc.strerror}): "
                                 "nothing was stored; retry once space is freed"},
                                status_code=507)
        return await internal(request, exc)

    @app.exception_handler(Exception)
    async def internal(request: Request, exc: Exception) -> JSONResponse:
        # Never a traceback to the client: it is in the server's log. The security headers
        # are added by TomoscopeApp's outermost middleware.
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "internal server error"}, status_code=500)
