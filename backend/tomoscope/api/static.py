"""Static files: the dashboard and its plotly.js (the offline API docs: :mod:`.docs_pages`).

plotly.js is ``frontend/vendor/plotly-tomoscope.min.js``, plotly.js with the trace types the
dashboard draws (built by tools/plotly-bundle from the wheel's plotly.js release), or the
plotly wheel's full ``plotly/package_data/plotly.min.js`` when that file is absent or the
``plotly_bundle`` setting says ``full``.

Vendored assets carry their version in the URL and are cached for a year; the dashboard's own
files are revalidated on every load (their names carry no version).

The dashboard's ``index.html`` is served rendered: the comment :data:`HEAD_MARKER` in its head is
replaced by the versioned plotly.js ``<script defer>`` and by ``<link rel=preload>`` hints for the
API answers the first paint is drawn from, so that the browser fetches all of them while it is
still parsing the page instead of after a ``/health`` round trip. Served unrendered (by another
static server), the page still works: it then asks ``/health`` where plotly.js is.
"""

from __future__ import annotations

import asyncio
import hashlib
import html
import logging
import re
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, Response
from starlette.staticfiles import StaticFiles
from starlette.types import Message, Scope

from tomoscope.api.http import Precompressed, accepts_gzip, etag_matches
from tomoscope.api.registry import DEFAULT_ID, DatabaseEntry
from tomoscope.api.state import DashboardAssets, state_of
from tomoscope.cache import MemoryCache

log = logging.getLogger("tomoscope.api")

IMMUTABLE = "public, max-age=31536000, immutable"
HEAD_MARKER = "<!-- tomoscope:head -->"

_NO_FRONTEND = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>tomoscope</title></head><body><h1>tomoscope</h1>
<p>The dashboard files are not installed with this server. The API is at
<a href="/api/v1/health">/api/v1</a>, its documentation at <a href="/docs">/docs</a>.</p>
</body></html>
"""


def plotly_js() -> tuple[Path, str]:
    """plotly.min.js shipped in the plotly wheel, and the plotly.js version it is."""
    import plotly
    from plotly.offline import get_plotlyjs_version

    path = Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"
    return path, get_plotlyjs_version()


PARTIAL_PLOTLY = Path("vendor") / "plotly-tomoscope.min.js"
_BANNER = re.compile(rb"plotly\.js v(\d+\.\d+\.\d+[\w.-]*) \(partial bundle")


def dashboard_plotly_js(frontend_dir: Path, bundle: str = "partial") -> tuple[Path, str, str]:
    """The plotly.js the dashboard gets: (file, plotly.js version, ``"partial"`` or ``"full"``).

    The partial bundle's version is read from its banner; a file without one is not used."""
    if bundle == "partial":
        path = Path(frontend_dir) / PARTIAL_PLOTLY
        try:
            with open(path, "rb") as fh:
                m = _BANNER.search(fh.read(512))
        except OSError:
            m = None
        if m is not None:
            return path, m.group(1).decode(), "partial"
    path, version = plotly_js()
    return path, version, "full"


def dashboard_assets(frontend_dir: Path, bundle: str = "partial",
                     cache: MemoryCache | None = None) -> DashboardAssets:
    """The plotly.js the dashboard is served, its versioned URL and its gzip form (kept in
    ``cache``, the app's one cache)."""
    path, version, kind = dashboard_plotly_js(frontend_dir, bundle)
    suffix = "-tomoscope" if kind == "partial" else ""
    return DashboardAssets(path, version, kind, f"/vendor/plotly-{version}{suffix}.min.js",
                           Precompressed(path, cache))


def first_paint_preloads(app: FastAPI, entry: DatabaseEntry | None) -> list[str]:
    """API paths the dashboard's first paint is drawn from, for the default database ``entry``.

    The page draws the default database unless its address names another (``#db=``, which the
    server does not see); with no default database, or one without errors, nothing but the list
    of databases is preloaded.
    """
    paths = [str(app.url_path_for("list_databases"))]
    if entry is not None and entry.has_errors:
        large = len(entry.db) >= state_of(app).settings.large_database_profiles
        # a large database's first paint is drawn from its aggregates and decimated points
        paths += [str(app.url_path_for("get_table", db=DEFAULT_ID))
                  + ("?points=auto" if large else ""),
                  str(app.url_path_for("get_comparisons", db=DEFAULT_ID))]
    return paths


def render_index(template: str, plotly_url: str, preloads: list[str]) -> str:
    """``index.html`` with :data:`HEAD_MARKER` replaced by the preloads and the plotly script.

    The preloads are ``as="fetch"`` with ``crossorigin``: the page's own ``fetch()`` calls
    (mode cors, same-origin credentials) then take the preloaded answers instead of asking again.
    plotly.js is a ``defer`` script: it downloads in parallel with everything else and runs
    before the page's module script (deferred scripts and module scripts run in document order),
    so ``window.Plotly`` is there when the page needs it.
    """
    lines = [f'<link rel="preload" href="{html.escape(p)}" as="fetch" crossorigin>'
             for p in preloads]
    lines.append(f'<script defer fetchpriority="high" src="{html.escape(plotly_url)}" '
                 'id="plotly-js"></script>')
    return template.replace(HEAD_MARKER, "\n  ".join(lines), 1)


class ImmutableStatic(StaticFiles):
    """Static files under a versioned URL: cached for a year."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        resp = await super().get_response(path, scope)
        if resp.status_code == 200:
            resp.headers["Cache-Control"] = IMMUTABLE
        return resp


class FrontendStatic(StaticFiles):
    """The dashboard's files; StaticFiles refuses paths that leave the folder (``..``, links)."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        resp = await super().get_response(path, scope)
        resp.headers.setdefault("Cache-Control", "no-cache")
        return resp


def plotly_versioned(request: Request) -> Response:
    """plotly.js at its versioned URL: gzip built once, cached for a year."""
    assets = state_of(request.app).assets
    if accepts_gzip(request):
        return Response(assets.plotly_gzip.gzip_bytes(), media_type="text/javascript",
                        headers={"Cache-Control": IMMUTABLE, "Content-Encoding": "gzip",
                                 "Vary": "Accept-Encoding"})
    return FileResponse(assets.plotly_path, media_type="text/javascript",
                        headers={"Cache-Control": IMMUTABLE, "Vary": "Accept-Encoding"})


def dashboard(request: Request) -> Response:
    """``index.html``, rendered (:func:`render_index`), with an ETag."""
    state = state_of(request.app)
    index = Path(state.settings.frontend_dir) / "index.html"
    # Read on every request (8 kB): an edited index.html is served without a restart.
    body = render_index(index.read_text(encoding="utf-8"), state.assets.plotly_url,
                        first_paint_preloads(request.app, state.registry.get(DEFAULT_ID))
                        ).encode()
    etag = '"' + hashlib.sha256(body).hexdigest()[:32] + '"'
    headers = {"ETag": etag, "Cache-Control": "no-cache"}
    if etag_matches(request, etag):
        return Response(status_code=304, headers=headers)
    return HTMLResponse(body, headers=headers)


def no_frontend() -> HTMLResponse:
    """The page at ``/`` of a server installed without the dashboard's files."""
    return HTMLResponse(_NO_FRONTEND)


def mount_static(app: FastAPI, frontend_dir: Path, assets: DashboardAssets) -> None:
    """The dashboard at ``/`` and plotly.js at its versioned URL (``assets.plotly_url``)."""
    app.add_api_route(assets.plotly_url, plotly_versioned, methods=["GET"],
                      include_in_schema=False)
    if (frontend_dir / "index.html").is_file():
        for path in ("/", "/index.html"):
            app.add_api_route(path, dashboard, methods=["GET", "HEAD"], include_in_schema=False)
        app.mount("/", FrontendStatic(directory=frontend_dir, html=True), name="frontend")
    else:
        app.add_api_route("/", no_frontend, methods=["GET"], include_in_schema=False)


async def warm_first_paint(app: FastAPI) -> None:
    """Build once what the dashboard's first paint asks for, before anyone asks: its preloads
    and plotly.js, asked of the app itself (gzip accepted, as a browser does), so that the
    answers and their gzip forms are in the cache when the first page loads."""
    state = state_of(app)
    paths = [*first_paint_preloads(app, state.registry.get(DEFAULT_ID)), state.assets.plotly_url]
    for path in paths:
        try:
            status = await _get(app, path)
        except Exception:  # the requests themselves will report it, with their context
            log.warning("could not prepare the dashboard's first answer %s", path, exc_info=True)
            continue
        if status != 200:
            log.warning("could not prepare the dashboard's first answer %s (%d)", path, status)


async def _get(app: FastAPI, target: str) -> int:
    """The status of ``GET target`` (a path and its query) answered by the whole app, as a
    browser on a served host."""
    path, _, query = target.partition("?")
    scope: Scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "GET",
        "scheme": "http", "path": path, "raw_path": path.encode(),
        "query_string": query.encode(),
        "root_path": "", "client": None, "server": None,
        "headers": [(b"host", _served_host(state_of(app).settings.served_hosts).encode()),
                    (b"accept-encoding", b"gzip")],
    }
    status = 0
    asked = False

    async def receive() -> Message:
        nonlocal asked
        if asked:
            await asyncio.Event().wait()  # a client that stays: never disconnects
        asked = True
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message: Message) -> None:
        nonlocal status
        if message["type"] == "http.response.start":
            status = int(message["status"])

    await app(scope, receive, send)
    return status


def _served_host(allowed: list[str]) -> str:
    """A host name the server answers (the first of its allow-list, a pattern filled in)."""
    for name in allowed:
        if "*" not in name:
            return f"[{name}]" if ":" in name else name
    first = allowed[0] if allowed else "*"
    return "localhost" if first == "*" else "warm-up" + first[1:]
