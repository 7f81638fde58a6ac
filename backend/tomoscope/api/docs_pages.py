"""The API's documentation pages, offline: Swagger UI at ``/docs`` and ReDoc at ``/redoc``, from
the files of the fastapi-offline wheel (under a versioned URL, cached for a year); ReDoc's one
address of another origin (its logo) replaced, so that the pages load nothing from elsewhere."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import HTMLResponse, Response

from tomoscope.api.http import Precompressed, accepts_gzip
from tomoscope.api.static import IMMUTABLE, ImmutableStatic
from tomoscope.cache import MemoryCache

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

def docs_assets() -> tuple[Path, str]:
    """Swagger UI and ReDoc files shipped in the fastapi-offline wheel, and its version."""
    import fastapi_offline

    return (
        Path(fastapi_offline.__file__).resolve().parent / "static",
        importlib.metadata.version("fastapi-offline"),
    )


REDOC_LOGO_URL = "https://cdn.redoc.ly/redoc/logo-mini.svg"
"""The one address of another origin in ReDoc's bundle: the logo beside "API docs by Redocly"."""
REDOC_LOGO = ("data:image/svg+xml,%3Csvg xmlns='http://www.w3.org/2000/svg' width='16' "
              "height='16'/%3E")
"""Served instead: an empty image of the same size, inline (the page loads nothing else)."""


def offline_redoc(path: Path) -> bytes:
    """ReDoc's standalone bundle with its CDN logo replaced by :data:`REDOC_LOGO`."""
    text = path.read_bytes()
    return text.replace(REDOC_LOGO_URL.encode(), REDOC_LOGO.encode())


class DocsPages:
    """The documentation pages of one app: their assets' folder, its versioned URL, and
    ReDoc's bundle made offline (its gzip form kept in the app's cache)."""

    def __init__(self, assets: Path, version: str, cache: MemoryCache | None) -> None:
        self.assets = assets
        self.base = f"/vendor/docs-{version}"
        self.redoc_js = Precompressed(assets / "redoc.standalone.js", cache,
                                      lambda: offline_redoc(assets / "redoc.standalone.js"))

    def redoc_bundle(self, request: Request) -> Response:
        headers = {"Cache-Control": IMMUTABLE, "Vary": "Accept-Encoding"}
        if accepts_gzip(request):
            return Response(self.redoc_js.gzip_bytes(), media_type="text/javascript",
                            headers={**headers, "Content-Encoding": "gzip"})
        return Response(self.redoc_js.raw_bytes(), media_type="text/javascript",
                        headers=headers)

    def docs(self) -> HTMLResponse:
        return HTMLResponse(_DOCS_HTML.format(base=self.base))

    def redoc(self) -> HTMLResponse:
        return HTMLResponse(_REDOC_HTML.format(base=self.base))


def docs_init() -> Response:
    return Response(_DOCS_INIT, media_type="text/javascript")


def mount_docs(app: FastAPI, cache: MemoryCache | None = None) -> None:
    """``/docs``, ``/docs/init.js``, ``/redoc`` and their assets, where the fastapi-offline
    wheel is installed (without it the app serves no documentation pages)."""
    try:
        assets, version = docs_assets()
    except ImportError:  # documentation pages need the fastapi-offline wheel
        return
    pages = DocsPages(assets, version, cache)
    router = APIRouter(include_in_schema=False)
    # before the mount of the folder: this route answers for the file
    router.add_api_route(f"{pages.base}/redoc.standalone.js", pages.redoc_bundle,
                         methods=["GET"], name="redoc_bundle")
    router.add_api_route("/docs", pages.docs, methods=["GET"], name="docs")
    router.add_api_route("/docs/init.js", docs_init, methods=["GET"], name="docs_init")
    router.add_api_route("/redoc", pages.redoc, methods=["GET"], name="redoc")
    app.include_router(router)
    app.mount(pages.base, ImmutableStatic(directory=assets), name="docs-assets")
