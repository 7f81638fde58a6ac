"""The FastAPI application: ``create_app(settings)`` wires settings, databases, jobs and routes.

The rooms it wires: :mod:`.security` (headers, hosts, origins, the checks each route declares),
:mod:`.http` (methods, body limit, compression, error answers), :mod:`.state` (what routes use,
typed), :mod:`.engine_pool`, :mod:`.jobs`, :mod:`.tiptop_jobs`, :mod:`.uploads`, :mod:`.warmup`,
:mod:`.static` (the dashboard) and :mod:`.docs_pages`.
"""

from __future__ import annotations

import gc
import logging
import tempfile
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.types import ASGIApp

from tomoscope import __version__
from tomoscope.api.docs_pages import mount_docs
from tomoscope.api.edge import edge_protocol
from tomoscope.api.engine_pool import EnginePool
from tomoscope.api.http import (
    AnsweredErrors,
    BodySizeLimit,
    Compression,
    MethodTable,
    add_error_answers,
    route_methods,
)
from tomoscope.api.jobs import JobManager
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
from tomoscope.api.security import (
    ENGINE_WORK,
    HostAllowList,
    IncludedRouter,
    OriginCheck,
    OriginPolicy,
    RouteGuard,
    SecurityHeaders,
    document_token,
    route_policies,
)
from tomoscope.api.settings import Settings
from tomoscope.api.state import AppState
from tomoscope.api.static import dashboard_assets, mount_static, warm_first_paint
from tomoscope.api.tiptop_jobs import TipTopJobs
from tomoscope.api.uploads import UploadStore
from tomoscope.api.warmup import EngineWarmUp
from tomoscope.cache import MemoryCache
from tomoscope.database import store
from tomoscope.database.model import ErrorDatabase
from tomoscope.service.admission import MemoryGate
from tomoscope.service.limits import Limits

log = logging.getLogger("tomoscope.api")

API_PREFIX = "/api/v1"


class TomoscopeApp(FastAPI):
    """FastAPI with :class:`SecurityHeaders` outside everything else, the error middleware
    included: its 500 answers carry the headers too (and reach the client whole)."""

    def build_middleware_stack(self) -> ASGIApp:
        return SecurityHeaders(AnsweredErrors(super().build_middleware_stack()))


def load_served_database(path: Path) -> tuple[ErrorDatabase, bool]:
    """A database file as the registry serves it: ``(db, stale)``. A table computed by another
    engine version is still served (read-only use is what the store allows it for) but flagged
    ``stale`` in ``GET /databases``."""
    db = store.load_database(path, allow_stale=True)
    return db, bool(db.info.get("stale", False))


def server_config(app: FastAPI, settings: Settings, log_level: str = "info") -> Any:
    """The uvicorn configuration ``tomoscope serve`` runs ``app`` with: the settings' address
    and keep-alive, no proxy headers (the token check must see the real peer), the HTTP edge's
    bounds (:mod:`tomoscope.api.edge`)."""
    import uvicorn

    return uvicorn.Config(
        app, host=settings.host, port=settings.port, log_level=log_level, proxy_headers=False,
        timeout_keep_alive=settings.keep_alive_s, lifespan="on",
        # the HTTP edge (tomoscope.api.edge): h11 always (httptools would ignore the bound on
        # the head), its head bounded, deadlines for it and the body, a bound on connections
        http=edge_protocol(settings.head_timeout_s, settings.max_connections,
                           settings.max_header_bytes, settings.body_timeout_s),
        h11_max_incomplete_event_size=settings.max_header_bytes)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The web service: dashboard at ``/``, REST API at ``/api/v1``, docs at ``/docs``.

    The default database is read here, so a bad ``db_path`` fails at start with a message
    naming the file rather than on the first request.
    """
    settings = settings or Settings()
    state_dir = settings.resolved_state_dir()
    state_dir.mkdir(parents=True, exist_ok=True)
    state = _state(settings, state_dir)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # Python finds its temporary folder by writing and removing a probe file in it, on first
        # use: done here, before any request, a process killed while it spools an upload's body
        # (to an unnamed temporary file) leaves nothing behind in that folder.
        tempfile.gettempdir()
        state.warm_up.start()
        resumed = state.jobs.restore()
        state.uploads.list_stored()
        if resumed:
            log.info("resumed %d unfinished job(s): %s", len(resumed), ", ".join(resumed))
        # Before the first request is accepted: done in the background instead, it would
        # compete with the first page's requests for the GIL.
        await warm_first_paint(app)
        # What start-up made (the database, its cached answers) lives as long as the process:
        # out of the collector's generations, so that a full collection in the middle of a
        # request does not walk those objects.
        gc.collect()
        gc.freeze()
        try:
            yield
        finally:
            state.jobs.shutdown()
            state.engine_pool.shutdown()
            state.tiptop_jobs.shutdown()

    app = TomoscopeApp(
        title="tomoscope",
        version=__version__,
        summary="Tomographic error of laser-tomography AO over turbulence-profile databases.",
        docs_url=None,
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.tomoscope = state

    routers = api_routers()
    for router, included_with in routers:
        app.include_router(router, prefix=API_PREFIX, dependencies=list(included_with))
    add_error_answers(app)
    mount_docs(app, state.cache)
    mount_static(app, Path(settings.frontend_dir), state.assets)

    policies = route_policies(routers, API_PREFIX, settings)
    if settings.token_required:
        document_token(app, policies)
    # Outermost last: the Host allow-list sees a request first, then the methods (HEAD, 405),
    # the Origin check, CORS, the body size limit, compression and the checks of the route
    # the request goes to. SecurityHeaders wraps all of them and the error middleware
    # (TomoscopeApp). Compression leaves alone what is compressed already (the table and
    # plotly.js carry their own gzip form, built once) and server-sent events.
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
    app.add_middleware(MethodTable, routes=route_methods([r for r, _ in routers], API_PREFIX, app),
                       cors=bool(settings.cors_origins))
    app.add_middleware(HostAllowList, allowed=settings.served_hosts)
    return app


def _state(settings: Settings, state_dir: Path) -> AppState:
    """The application's state: the cache, the memory gate, the databases (the default one
    read now), the job queues, the engine pool and the dashboard's assets."""
    cache = MemoryCache(settings.cache_max_bytes)
    limits = Limits.from_settings(settings)
    stores: list[Callable[[str], tuple[Path, str] | None]] = []

    def stored_file(db_id: str) -> tuple[Path, str] | None:
        """The file of a job result or an upload, by its id (the stores below)."""
        for find in stores:
            found = find(db_id)
            if found is not None:
                return found
        return None

    registry = DatabaseRegistry(loader=load_served_database, resolver=stored_file, cache=cache)
    job_manager = JobManager(registry, state_dir, settings.job_queue_length)
    upload_store = UploadStore(registry, state_dir, settings.max_uploads)
    stores += [job_manager.resolve, upload_store.resolve]
    db_path = settings.db_path
    if db_path is None:
        shipped = store.default_database_path()
        if shipped.is_file():
            db_path = shipped
        else:
            log.warning("no database at %s: serving no default database", shipped)
    if db_path is not None:
        registry.add_file(DEFAULT_ID, Path(db_path), name=Path(db_path).stem, source="default")
    # from now on the databases the registry loads make room under the memory ceiling, and the
    # jobs reserve their builds' memory
    gate = MemoryGate(limits.memory_ceiling_bytes)
    gate.evictors.append(registry.evict_one)
    registry.gate = gate
    job_manager.gate = gate

    return AppState(
        settings=settings, limits=limits, cache=cache, gate=gate, registry=registry,
        jobs=job_manager, uploads=upload_store, tiptop_jobs=TipTopJobs(),
        engine_pool=EnginePool(settings.engine_pool_size, settings.engine_queue_length, gate),
        warm_up=EngineWarmUp(registry),
        assets=dashboard_assets(Path(settings.frontend_dir), settings.plotly_bundle, cache))


def api_routers() -> list[IncludedRouter]:
    """The API's routers (mounted at :data:`API_PREFIX`) and the dependencies each is included
    with; the analyses' where the analysis functions they call are installed."""
    engine = (ENGINE_WORK,)  # every route of the router runs the engine
    routers: list[IncludedRouter] = [
        (health.router, ()), (databases.router, ()), (profiles.router, ()),
        (tomography.router, ()), (jobs.router, ()), (uploads.router, ()),
        (studies.router, engine), (insight.router, ()), (whatif.router, engine),
        (tiptop.router, ())]
    try:
        from tomoscope.api.routers import analyses
    except ImportError as exc:  # pragma: no cover - depends on the installation
        log.warning("analysis routes unavailable: %s", exc)
    else:
        routers.append((analyses.router, ()))
    return routers
