"""Static files: the dashboard, plotly.js from the plotly wheel, offline API docs.

Vendored assets carry their version in the URL and are cached for a year; the dashboard's own
files are revalidated on every load (their names carry no version).
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse, Response
from starlette.staticfiles import StaticFiles
from starlette.types import Scope

IMMUTABLE = "public, max-age=31536000, immutable"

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


def docs_assets() -> tuple[Path, str]:
    """Swagger UI and ReDoc files shipped in the fastapi-offline wheel, and its version."""
    import fastapi_offline

    return (
        Path(fastapi_offline.__file__).resolve().parent / "static",
        importlib.metadata.version("fastapi-offline"),
    )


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


def mount_static(app: FastAPI, frontend_dir: Path) -> None:
    js_path, js_version = plotly_js()
    plotly_url = f"/vendor/plotly-{js_version}.min.js"
    app.state.plotly_version = js_version
    app.state.plotly_url = plotly_url

    @app.get(plotly_url, include_in_schema=False)
    def plotly_versioned() -> FileResponse:
        return FileResponse(js_path, media_type="text/javascript",
                            headers={"Cache-Control": IMMUTABLE})

    try:
        assets, docs_version = docs_assets()
    except ImportError:  # documentation pages need the fastapi-offline wheel
        assets, docs_version = None, ""
    if assets is not None:
        base = f"/vendor/docs-{docs_version}"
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

    if (frontend_dir / "index.html").is_file():
        app.mount("/", FrontendStatic(directory=frontend_dir, html=True), name="frontend")
    else:
        @app.get("/", include_in_schema=False)
        def no_frontend() -> HTMLResponse:
            return HTMLResponse(_NO_FRONTEND)
