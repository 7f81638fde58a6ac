"""The FastAPI application: ``create_app(settings)`` wires settings, databases, jobs and routes."""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import math
import re
from collections.abc import AsyncIterator, Iterable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fastapi import APIRouter, FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.middleware.gzip import GZipMiddleware
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute
from starlette.datastructures import Headers
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from tomoscope import __version__
from tomoscope.api import services
from tomoscope.api.deps import token_refusal
from tomoscope.api.edge import edge_protocol
from tomoscope.api.jobs import STORAGE_FULL, Busy, EnginePool, JobManager
from tomoscope.api.registry import DEFAULT_ID, DatabaseRegistry
from tomoscope.api.routers import (
    databases,
    health,
    insight,
    jobs,
    profiles,
    studies,
    tiptop,
    tomography,
    uploads,
    whatif,
)
from tomoscope.api.settings import Settings
from tomoscope.api.static import accepts_gzip_header, mount_static
from tomoscope.api.uploads import UploadStore
from tomoscope.cache import MemoryCache
from tomoscope.database import store

log = logging.getLogger("tomoscope.api")

API_PREFIX = "/api/v1"

# The dashboard loads only its own scripts (no inline script, no other origin). 'unsafe-eval' is
# there for plotly.js: its WebGL traces (scattergl) compile their shaders' glue code with
# Function(). Styles may be inline: plotly.js and Swagger UI set them at run time.
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self' 'unsafe-eval'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self'; "
    "worker-src 'self' blob:; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; "
    "form-action 'self'"
)
SECURITY_HEADERS = [
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"cross-origin-resource-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=()"),
]


def app_path(scope: Scope) -> str:
    """The request's path inside the app (``root_path``, when the app is mounted, taken off)."""
    root = scope.get("root_path", "")
    path: str = scope["path"]
    return path[len(root):] if root and path.startswith(root) else path


class SecurityHeaders:
    """Adds :data:`SECURITY_HEADERS` to every HTTP response."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in SECURITY_HEADERS if k not in names]
                message["headers"] = [*message.get("headers", []), *extra]
            await send(message)

        await self.app(scope, receive, send_with_headers)


TOKEN_OPERATIONS = frozenset({
    # engine work started by a request
    "tomography", "create_job", "upload_profiles",
    "asterism_scaling", "averaging_study", "compression_sweep", "get_median_profile",
    "scaling_fit", "explain_profile", "whatif_sample", "percentile_track", "tiptop_budget",
    # and the one that stops it
    "cancel_job",
})
"""Operations that run the engine (or cancel its work): off loopback they need the token."""
LARGE_BODY_OPERATIONS = frozenset({"tomography", "upload_profiles"})
"""Operations whose bodies may be up to ``max_body_bytes``; every other body is bounded by
``max_json_body_bytes``."""
ENGINE_GET_OPERATIONS = frozenset({
    "asterism_scaling", "averaging_study", "compression_sweep", "get_median_profile",
    "scaling_fit", "explain_profile",
})
"""GETs that run the engine: refused when a browser says they come from another site."""
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


async def send_json(send: Send, status: int, detail: Any,
                    headers: Iterable[tuple[str, str]] = ()) -> None:
    """A complete ``{"detail": ...}`` JSON answer, sent from a middleware."""
    body = json.dumps({"detail": detail}, ensure_ascii=True).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.lower().encode("latin-1"), v.encode("latin-1")) for k, v in headers]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})


def host_and_port(header: str | None) -> tuple[str, str] | None:
    """Host (lower-case, without IPv6 brackets or a final dot) and port ('' if none) of a
    ``Host`` header; None when it is not one."""
    h = (header or "").strip().lower()
    if h.startswith("["):
        end = h.find("]")
        rest = h[end + 1:] if end > 0 else "?"
        if rest and not (rest[0] == ":" and rest[1:].isdigit()):
            return None
        name, port = h[1:end], rest[1:]
        if not re.fullmatch(r"[0-9a-f:.]+", name):
            return None
        return name, port
    name, sep, port = h.partition(":")
    if sep and not port.isdigit():
        return None
    name = name.rstrip(".")
    if not re.fullmatch(r"[a-z0-9._-]+", name):
        return None
    return name, port


def host_name(header: str | None) -> str | None:
    """The host of a ``Host`` header without its port (see :func:`host_and_port`)."""
    hp = host_and_port(header)
    return None if hp is None else hp[0]


def host_allowed(name: str, allowed: Iterable[str]) -> bool:
    for a in allowed:
        if a == "*" or a == name or (a.startswith("*.") and name.endswith(a[1:])):
            return True
    return False


def _authority(host: str, port: str) -> str:
    host = f"[{host}]" if ":" in host else host
    return host if port in ("", "80", "443") else f"{host}:{port}"


def origin_authority(origin: str) -> str | None:
    """``host[:port]`` of an http(s) origin (default ports left out), None for anything else
    (``null``, other schemes, malformed)."""
    try:
        parts = urlsplit(origin.strip().lower())
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in ("http", "https") or not parts.hostname or parts.path not in ("", "/"):
        return None
    return _authority(parts.hostname, "" if port is None else str(port))


def host_authority(header: str | None) -> str | None:
    """``host[:port]`` of a ``Host`` header, in the form :func:`origin_authority` gives."""
    hp = host_and_port(header)
    return None if hp is None else _authority(*hp)


class HostAllowList:
    """400 for a request whose ``Host`` is not one the server is meant to be reached by.

    A page of another site can make a browser send requests to a loopback server by having its
    own name resolve to 127.0.0.1 (DNS rebinding); the browser then sends that name as Host.
    """

    def __init__(self, app: ASGIApp, allowed: list[str]) -> None:
        self.app = app
        self.allowed = allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket"):
            hosts = [v for k, v in scope.get("headers", ()) if k == b"host"]
            if len(hosts) > 1:
                # which one a proxy or a cache took is anyone's guess: neither is trusted
                if scope["type"] == "http":
                    await send_json(send, 400, f"{len(hosts)} Host headers: a request has one")
                else:
                    await send({"type": "websocket.close", "code": 1008})
                return
            host = Headers(scope=scope).get("host")
            name = host_name(host)
            if name is None or not host_allowed(name, self.allowed):
                if scope["type"] == "http":
                    await send_json(send, 400, f"host {host!r} is not served here (the "
                                    "server's allowed_hosts: TOMOSCOPE_ALLOWED_HOSTS)")
                else:
                    await send({"type": "websocket.close", "code": 1008})
                return
        await self.app(scope, receive, send)


class OriginPolicy:
    """Which origins may send state-changing requests: the server's own (the ``Origin``
    header names the host and port of the ``Host`` header) and those of ``cors_origins``.

    A request without ``Origin`` (curl, the Python clients) passes unless ``Sec-Fetch-Site``
    says a browser sends it for another site.
    """

    def __init__(self, cors_origins: list[str]) -> None:
        self.allowed = {o.strip().lower().rstrip("/") for o in cors_origins}

    def refusal(self, headers: Headers) -> str | None:
        """Why the request is refused, or None."""
        origin = headers.get("origin")
        if origin is None:
            if headers.get("sec-fetch-site") == "cross-site":
                return "cross-site request refused"
            return None
        if origin.strip().lower().rstrip("/") in self.allowed:
            return None
        own = host_authority(headers.get("host"))
        if own is not None and origin_authority(origin) == own:
            return None
        return (f"request from origin {origin!r} refused: only the server's own pages and "
                "cors_origins (TOMOSCOPE_CORS_ORIGINS) may send it")


class OriginCheck:
    """403 for a state-changing request (anything but GET, HEAD, OPTIONS) that a browser sends
    from another origin (:class:`OriginPolicy`): a web page the user visits cannot make the
    server work."""

    def __init__(self, app: ASGIApp, policy: OriginPolicy) -> None:
        self.app = app
        self.policy = policy

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] not in SAFE_METHODS:
            why = self.policy.refusal(Headers(scope=scope))
            if why is not None:
                await send_json(send, 403, why)
                return
        await self.app(scope, receive, send)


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


@dataclass(frozen=True)
class RoutePolicy:
    """What is checked before one operation runs."""

    operation_id: str
    path: re.Pattern[str]
    methods: frozenset[str]
    token: bool
    max_body_bytes: int | None
    engine_get: bool


def route_policies(routers: Iterable[APIRouter], prefix: str, settings: Settings
                   ) -> list[RoutePolicy]:
    """The policies of the routes of ``routers`` mounted at ``prefix``; every operation named in
    :data:`TOKEN_OPERATIONS` must be among them (a renamed route must not lose its check)."""
    out = []
    for router in routers:
        for route in router.routes:
            if not isinstance(route, APIRoute) or route.operation_id is None:
                continue
            op, methods = route.operation_id, frozenset(route.methods or ())
            has_body = bool(methods - SAFE_METHODS - {"DELETE"})
            max_body = (None if op in LARGE_BODY_OPERATIONS or not has_body
                        else settings.max_json_body_bytes)
            token = op in TOKEN_OPERATIONS
            if not (token or max_body is not None or op in ENGINE_GET_OPERATIONS):
                continue
            regex, _, _ = compile_path(prefix + route.path)
            out.append(RoutePolicy(op, regex, methods, token, max_body,
                                   op in ENGINE_GET_OPERATIONS))
    missing = (TOKEN_OPERATIONS | ENGINE_GET_OPERATIONS) - {p.operation_id for p in out}
    if missing:
        raise RuntimeError(f"operations to guard not found among the routes: {sorted(missing)}")
    return out


class RouteGuard:
    """The checks of :class:`RoutePolicy`, made before the route reads its body or runs.

    Off loopback the token (401/403); a bounded body (413) for routes that take small JSON
    bodies, so that decoding and validating them costs the event loop little; for the GETs that
    run the engine, a browser request another site made (``Sec-Fetch-Site: cross-site``) is
    refused unless its origin is in ``cors_origins``.
    """

    def __init__(self, app: ASGIApp, settings: Settings, policies: list[RoutePolicy],
                 origins: OriginPolicy) -> None:
        self.app = app
        self.settings = settings
        self.policies = policies
        self.origins = origins
        self._limited = {p.max_body_bytes: BodySizeLimit(app, p.max_body_bytes)
                         for p in policies if p.max_body_bytes is not None}

    def match(self, method: str, path: str) -> RoutePolicy | None:
        for p in self.policies:
            if method in p.methods and p.path.match(path):
                return p
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = app_path(scope)
        method = "GET" if scope["method"] == "HEAD" else scope["method"]
        policy = self.match(method, path)
        if policy is None:
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        if policy.engine_get and headers.get("sec-fetch-site") == "cross-site" \
                and self.origins.refusal(headers) is not None:
            await send_json(send, 403, "cross-site request refused: this route runs the engine")
            return
        if policy.token:
            refusal = token_refusal(self.settings, headers.get("authorization"))
            if refusal is not None:
                await send_json(send, refusal.status_code, refusal.detail,
                                (refusal.headers or {}).items())
                return
        if policy.max_body_bytes is not None:
            await self._limited[policy.max_body_bytes](scope, receive, send)
            return
        await self.app(scope, receive, send)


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


class TomoscopeApp(FastAPI):
    """FastAPI with :class:`SecurityHeaders` outside everything else, the error middleware
    included: its 500 answers carry the headers too (and reach the client whole)."""

    def build_middleware_stack(self) -> ASGIApp:
        return SecurityHeaders(AnsweredErrors(super().build_middleware_stack()))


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


def _resolver(jobs_: JobManager, uploads_: UploadStore):  # type: ignore[no-untyped-def]
    def resolve(db_id: str) -> tuple[Path, str] | None:
        return jobs_.resolve(db_id) or uploads_.resolve(db_id)

    return resolve


def server_config(app: FastAPI, settings: Settings, log_level: str = "info") -> Any:
    """The uvicorn configuration ``tomoscope serve`` runs ``app`` with: the settings' address
    and keep-alive, no proxy headers (the token check must see the real peer), the HTTP edge's
    bounds (:mod:`tomoscope.api.edge`)."""
    import uvicorn

    return uvicorn.Config(
        app, host=settings.host, port=settings.port, log_level=log_level, proxy_headers=False,
        timeout_keep_alive=settings.keep_alive_s, lifespan="on",
        # the HTTP edge (tomoscope.api.edge): h11 always (httptools would ignore the bound on
        # the head), its head bounded, a deadline for it and a bound on connections
        http=edge_protocol(settings.head_timeout_s, settings.max_connections,
                           settings.max_header_bytes),
        h11_max_incomplete_event_size=settings.max_header_bytes)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The web service: dashboard at ``/``, REST API at ``/api/v1``, docs at ``/docs``.

    The default database is read here, so a bad ``db_path`` fails at start with a message
    naming the file rather than on the first request.
    """
    settings = settings or Settings()
    state_dir = settings.resolved_state_dir()
    state_dir.mkdir(parents=True, exist_ok=True)

    cache = MemoryCache(settings.cache_max_bytes)
    registry = DatabaseRegistry(loader=services.load_database_file, cache=cache)
    job_manager = JobManager(registry, state_dir, settings.job_queue_length)
    upload_store = UploadStore(registry, state_dir, settings.max_uploads)
    registry._resolver = _resolver(job_manager, upload_store)
    engine_pool = EnginePool(settings.engine_pool_size, settings.engine_queue_length)

    db_path = settings.db_path
    if db_path is None:
        shipped = services.default_database_path()
        if shipped.is_file():
            db_path = shipped
        else:
            log.warning("no database at %s: serving no default database", shipped)
    if db_path is not None:
        registry.add_file(DEFAULT_ID, Path(db_path), name=Path(db_path).stem, source="default")

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        resumed = job_manager.restore()
        upload_store.list_stored()
        if resumed:
            log.info("resumed %d unfinished job(s): %s", len(resumed), ", ".join(resumed))
        # Before the first request is accepted (~1 s with the shipped database): done in the
        # background instead, it would compete with the first page's requests for the GIL.
        await asyncio.to_thread(warm_first_paint, app)
        # What start-up made (the database, its cached answers) lives as long as the process:
        # out of the collector's generations, a full collection does not walk those objects in
        # the middle of a request (tens of milliseconds with the default database loaded).
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            job_manager.shutdown()
            engine_pool.shutdown()
            if getattr(app.state, "tiptop_jobs", None) is not None:
                app.state.tiptop_jobs.shutdown()

    app = TomoscopeApp(
        title="tomoscope",
        version=__version__,
        summary="Tomographic error of laser-tomography AO over turbulence-profile databases.",
        docs_url=None,
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.registry = registry
    app.state.jobs = job_manager
    app.state.uploads = upload_store
    app.state.engine_pool = engine_pool
    app.state.cache = cache

    routers = [health.router, databases.router, profiles.router, tomography.router,
               jobs.router, uploads.router, studies.router, insight.router,
               whatif.router, tiptop.router]
    for r in routers:
        app.include_router(r, prefix=API_PREFIX)
    analyses_router = _add_analyses(app)
    if analyses_router is not None:
        routers.append(analyses_router)
    policies = route_policies(routers, API_PREFIX, settings)
    if settings.token_required:
        _document_token(app, policies)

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

    mount_static(app, settings.frontend_dir, API_PREFIX, cache=cache,
                 plotly_bundle=settings.plotly_bundle)

    # Compresses what is not compressed already: the table and plotly.js carry their own gzip
    # form (built once), server-sent events are left alone. Level 6: level 9 costs about twice
    # the CPU for ~1 % smaller answers.
    # Outermost last: the Host allow-list sees a request first, then the methods (HEAD, 405),
    # the Origin check, CORS,
    # the body size limit, compression and the checks of the route the request goes to.
    # SecurityHeaders wraps all of them and the error middleware (TomoscopeApp).
    origins = OriginPolicy(settings.cors_origins)
    app.add_middleware(RouteGuard, settings=settings, policies=policies, origins=origins)
    app.add_middleware(Compression, minimum_size=1024, compresslevel=6)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.add_middleware(OriginCheck, policy=origins)
    app.add_middleware(MethodTable, routes=route_methods(routers, API_PREFIX, app),
                       cors=bool(settings.cors_origins))
    app.add_middleware(HostAllowList, allowed=settings.served_hosts)
    return app


def _document_token(app: FastAPI, policies: list[RoutePolicy]) -> None:
    """The schema says which operations need the bearer token (when this server asks for it)."""
    guarded = {p.operation_id for p in policies if p.token}
    openapi = app.openapi

    def schema() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        doc = openapi()
        doc.setdefault("components", {}).setdefault("securitySchemes", {})["bearerToken"] = {
            "type": "http", "scheme": "bearer",
            "description": "TOMOSCOPE_TOKEN; needed off loopback by the operations that run "
                           "the engine",
        }
        for item in doc.get("paths", {}).values():
            for op in item.values():
                if isinstance(op, dict) and op.get("operationId") in guarded:
                    op["security"] = [{"bearerToken": []}]
                    op.setdefault("responses", {}).update({
                        "401": {"description": "missing or wrong bearer token"},
                        "403": {"description": "no token configured: the server accepts no "
                                               "work"}})
        app.openapi_schema = doc
        return doc

    app.openapi = schema  # type: ignore[method-assign]


def warm_first_paint(app: FastAPI) -> None:
    """Build once what the dashboard's first paint asks for, before anyone asks.

    The default database's table as JSON and gzip (~1 s for 10 000 profiles), its comparison
    profiles and the gzip form of plotly.js: otherwise the first page load after a start waits
    for all of them.
    """
    try:
        entry = app.state.registry.get(DEFAULT_ID)
        if entry is not None and entry.has_errors:
            settings = app.state.settings
            if len(entry.db) >= settings.large_database_profiles:  # what ?points=auto sends
                databases.decimated_bytes(entry, settings.decimated_points)
            else:
                entry.table_bytes(True)
            databases.comparisons_bytes(entry)
        app.state.plotly_gzip.gzip_bytes()
    except Exception:  # the requests themselves will report it, with their context
        log.warning("could not prepare the dashboard's first answers", exc_info=True)


def _add_analyses(app: FastAPI) -> APIRouter | None:
    """The analyses' routes, where the analysis functions they call are installed."""
    try:
        from tomoscope.api.routers import analyses
    except ImportError as exc:  # pragma: no cover - depends on the installation
        log.warning("analysis routes unavailable: %s", exc)
        return None
    app.include_router(analyses.router, prefix=API_PREFIX)
    return analyses.router
