"""The FastAPI application: ``create_app(settings)`` wires settings, databases, jobs and routes."""

from __future__ import annotations

import asyncio
import gc
import json
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.middleware.gzip import GZipMiddleware
from fastapi.responses import JSONResponse
from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from tomoscope import __version__
from tomoscope.api import services
from tomoscope.api.jobs import Busy, EnginePool, JobManager
from tomoscope.api.registry import DEFAULT_ID, DatabaseRegistry
from tomoscope.api.routers import (
    databases,
    health,
    jobs,
    profiles,
    studies,
    tomography,
    uploads,
    whatif,
)
from tomoscope.api.settings import Settings
from tomoscope.api.static import accepts_gzip_header, mount_static
from tomoscope.api.uploads import UploadStore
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
    and keep-alive, no proxy headers (the token check must see the real peer)."""
    import uvicorn

    return uvicorn.Config(app, host=settings.host, port=settings.port, log_level=log_level,
                          proxy_headers=False, timeout_keep_alive=settings.keep_alive_s,
                          lifespan="on")


def create_app(settings: Settings | None = None) -> FastAPI:
    """The web service: dashboard at ``/``, REST API at ``/api/v1``, docs at ``/docs``.

    The default database is read here, so a bad ``db_path`` fails at start with a message
    naming the file rather than on the first request.
    """
    settings = settings or Settings()
    state_dir = settings.resolved_state_dir()
    state_dir.mkdir(parents=True, exist_ok=True)

    registry = DatabaseRegistry(loader=services.load_database_file)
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

    app = FastAPI(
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

    for r in (health.router, databases.router, profiles.router, tomography.router,
              jobs.router, uploads.router, studies.router, whatif.router):
        app.include_router(r, prefix=API_PREFIX)
    _add_analyses(app)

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

    @app.exception_handler(Exception)
    async def internal(request: Request, exc: Exception) -> JSONResponse:
        # Never a traceback to the client: it is in the server's log.
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "internal server error"}, status_code=500)

    mount_static(app, settings.frontend_dir, API_PREFIX)

    # Compresses what is not compressed already: the table and plotly.js carry their own gzip
    # form (built once), server-sent events are left alone. Level 6: level 9 costs about twice
    # the CPU for ~1 % smaller answers.
    app.add_middleware(Compression, minimum_size=1024, compresslevel=6)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.add_middleware(SecurityHeaders)
    return app


def warm_first_paint(app: FastAPI) -> None:
    """Build once what the dashboard's first paint asks for, before anyone asks.

    The default database's table as JSON and gzip (~1 s for 10 000 profiles), its comparison
    profiles and the gzip form of plotly.js: otherwise the first page load after a start waits
    for all of them.
    """
    try:
        entry = app.state.registry.get(DEFAULT_ID)
        if entry is not None and entry.has_errors:
            entry.table_bytes(True)
            databases.comparisons_bytes(entry)
        app.state.plotly_gzip.gzip_bytes()
    except Exception:  # the requests themselves will report it, with their context
        log.warning("could not prepare the dashboard's first answers", exc_info=True)


def _add_analyses(app: FastAPI) -> None:
    """The analyses' routes, where the analysis functions they call are installed."""
    try:
        from tomoscope.api.routers import analyses
    except ImportError as exc:  # pragma: no cover - depends on the installation
        log.warning("analysis routes unavailable: %s", exc)
        return
    app.include_router(analyses.router, prefix=API_PREFIX)
