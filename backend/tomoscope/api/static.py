"""Static files: the dashboard, its plotly.js, offline API docs.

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

import gzip
import hashlib
import html
import importlib.metadata
import re
from collections.abc import Callable
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, Response
from starlette.staticfiles import StaticFiles
from starlette.types import Scope

from tomoscope.api.registry import DEFAULT_ID
from tomoscope.cache import MemoryCache

IMMUTABLE = "public, max-age=31536000, immutable"
HEAD_MARKER = "<!-- tomoscope:head -->"

_DOCS_HTML = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>tomoscope API</title>
<link rel="stylesheet" href="{base}/swagger-ui.css">
</head><body><div id="swagger-ui"></div>
<script src="{base}/swagger-ui-bundle.js"></script>
<script src="/docs/init.js"></script>
</body></html>
"""

# An external file, not an inline script: the Content-Security-Policy allows only the
# service's own script files.
_DOCS_INIT = """window.ui = SwaggerUIBundle({
  url: "/openapi.json", dom_id: "#swagger-ui", deepLinking: true,
  presets: [SwaggerUIBundle.presets.apis], layout: "BaseLayout"
});
"""

_REDOC_HTML = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>tomoscope API</title></head>
<body><redoc spec-url="/openapi.json"></redoc>
<script src="{base}/redoc.standalone.js"></script></body></html>
"""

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


def docs_assets() -> tuple[Path, str]:
    """Swagger UI and ReDoc files shipped in the fastapi-offline wheel, and its version."""
    import fastapi_offline

    return (
        Path(fastapi_offline.__file__).resolve().parent / "static",
        importlib.metadata.version("fastapi-offline"),
    )


STATIC_CACHE_BYTES = 64 * 1024 * 1024
"""Bound of the gzip forms kept when no cache is given (plotly.js's is ~1.4 MB)."""
_STATIC_CACHE = MemoryCache(STATIC_CACHE_BYTES)


class Precompressed:
    """The gzip form of one immutable file (or of bytes made from it), compressed on first use
    and kept in ``cache``.

    plotly.min.js is ~4.8 MB; compressing it per request (as a middleware would) costs more CPU
    than the transfer it saves on a fast link, compressing it once costs ~0.3 s.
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


REDOC_LOGO_URL = "https://cdn.redoc.ly/redoc/logo-mini.svg"
"""The one address of another origin in ReDoc's bundle: the logo beside "API docs by Redocly"."""
REDOC_LOGO = ("data:image/svg+xml,%3Csvg xmlns='http://www.w3.org/2000/svg' width='16' "
              "height='16'/%3E")
"""Served instead: an empty image of the same size, inline (the page loads nothing else)."""


def offline_redoc(path: Path) -> bytes:
    """ReDoc's standalone bundle with its CDN logo replaced by :data:`REDOC_LOGO`."""
    text = path.read_bytes()
    return text.replace(REDOC_LOGO_URL.encode(), REDOC_LOGO.encode())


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


def first_paint_preloads(app: FastAPI, api_prefix: str) -> list[str]:
    """API paths the dashboard's first paint is drawn from, for the default database.

    The page draws the default database unless its address names another (``#db=``, which the
    server does not see); with no default database, or one without errors, nothing is preloaded.
    """
    registry = getattr(app.state, "registry", None)
    entry = registry.get(DEFAULT_ID) if registry is not None else None
    paths = [f"{api_prefix}/databases"]
    if entry is not None and entry.has_errors:
        settings = getattr(app.state, "settings", None)
        large = settings is not None and len(entry.db) >= settings.large_database_profiles
        # a large database's first paint is drawn from its aggregates and decimated points
        paths += [f"{api_prefix}/databases/{DEFAULT_ID}/table" + ("?points=auto" if large else ""),
                  f"{api_prefix}/databases/{DEFAULT_ID}/comparisons"]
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


def mount_static(app: FastAPI, frontend_dir: Path, api_prefix: str = "/api/v1",
                 cache: MemoryCache | None = None, plotly_bundle: str = "partial") -> None:
    """Mount the dashboard at ``/``, plotly.js at its versioned URL and the API docs pages.

    ``app.state.plotly_gzip`` is the :class:`Precompressed` plotly.js (warm it with
    ``.gzip_bytes()`` before the first page load to spare that page the compression). The gzip
    forms are kept in ``cache`` (the app's one cache; default: one of this module).
    """
    js_path, js_version, js_kind = dashboard_plotly_js(frontend_dir, plotly_bundle)
    suffix = "-tomoscope" if js_kind == "partial" else ""
    plotly_url = f"/vendor/plotly-{js_version}{suffix}.min.js"
    plotly_gz = Precompressed(js_path, cache)
    app.state.plotly_version = js_version
    app.state.plotly_bundle = js_kind
    app.state.plotly_url = plotly_url
    app.state.plotly_gzip = plotly_gz

    @app.get(plotly_url, include_in_schema=False)
    def plotly_versioned(request: Request) -> Response:
        if accepts_gzip(request):
            return Response(plotly_gz.gzip_bytes(), media_type="text/javascript",
                            headers={"Cache-Control": IMMUTABLE, "Content-Encoding": "gzip",
                                     "Vary": "Accept-Encoding"})
        return FileResponse(js_path, media_type="text/javascript",
                            headers={"Cache-Control": IMMUTABLE, "Vary": "Accept-Encoding"})

    try:
        assets, docs_version = docs_assets()
    except ImportError:  # documentation pages need the fastapi-offline wheel
        assets, docs_version = None, ""
    if assets is not None:
        base = f"/vendor/docs-{docs_version}"
        redoc_js = Precompressed(assets / "redoc.standalone.js", cache,
                                 lambda: offline_redoc(assets / "redoc.standalone.js"))

        # before the mount of the folder: this route answers for the file
        @app.get(f"{base}/redoc.standalone.js", include_in_schema=False)
        def redoc_bundle(request: Request) -> Response:
            headers = {"Cache-Control": IMMUTABLE, "Vary": "Accept-Encoding"}
            if accepts_gzip(request):
                return Response(redoc_js.gzip_bytes(), media_type="text/javascript",
                                headers={**headers, "Content-Encoding": "gzip"})
            return Response(redoc_js.raw_bytes(), media_type="text/javascript",
                            headers=headers)

        app.mount(base, ImmutableStatic(directory=assets), name="docs-assets")

        @app.get("/docs", include_in_schema=False)
        def docs() -> HTMLResponse:
            return HTMLResponse(_DOCS_HTML.format(base=base))

        @app.get("/docs/init.js", include_in_schema=False)
        def docs_init() -> Response:
            return Response(_DOCS_INIT, media_type="text/javascript")

        @app.get("/redoc", include_in_schema=False)
        def redoc() -> HTMLResponse:
            return HTMLResponse(_REDOC_HTML.format(base=base))

    index = frontend_dir / "index.html"
    if index.is_file():
        def dashboard(request: Request) -> Response:
            # Read on every request (8 kB): an edited index.html is served without a restart.
            body = render_index(index.read_text(encoding="utf-8"), plotly_url,
                                first_paint_preloads(request.app, api_prefix)).encode()
            etag = '"' + hashlib.sha256(body).hexdigest()[:32] + '"'
            headers = {"ETag": etag, "Cache-Control": "no-cache"}
            if etag_matches(request, etag):
                return Response(status_code=304, headers=headers)
            return HTMLResponse(body, headers=headers)

        for path in ("/", "/index.html"):
            app.add_api_route(path, dashboard, methods=["GET", "HEAD"], include_in_schema=False)
        app.mount("/", FrontendStatic(directory=frontend_dir, html=True), name="frontend")
    else:
        @app.get("/", include_in_schema=False)
        def no_frontend() -> HTMLResponse:
            return HTMLResponse(_NO_FRONTEND)
