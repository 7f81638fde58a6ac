"""The API documentation pages in Chromium: /docs (Swagger UI) and /redoc render from the
server's own files, every request they make goes to the server's own origin, and the page's
Content-Security-Policy blocks nothing (ReDoc's bundle holds one CDN address, its logo)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import pytest
from served import Served

from tomoscope.api.app import create_app
from tomoscope.api.settings import Settings

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def docs_server(api_db_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    s = Settings(db_path=api_db_path, state_dir=tmp_path_factory.mktemp("docs"))
    with Served(create_app(s)) as served:
        yield served


@pytest.fixture(scope="module")
def chromium() -> Iterator[object]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's Chromium (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def _visit(browser, base: str, path: str, ready: str):  # type: ignore[no-untyped-def]
    """Open ``base + path`` with every request intercepted: the foreign ones are recorded and
    aborted. Returns the page, the own-origin URLs, the foreign URLs and the console errors."""
    own = urlsplit(base)[:2]
    ours: list[str] = []
    foreign: list[str] = []
    errors: list[str] = []
    page = browser.new_page()

    def route(r) -> None:  # type: ignore[no-untyped-def]
        url = r.request.url
        if urlsplit(url)[:2] == own:
            ours.append(url)
            r.continue_()
        else:
            foreign.append(url)
            r.abort()

    page.route("**/*", route)
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(base + path)
    page.wait_for_selector(ready, timeout=60_000)
    page.wait_for_load_state("networkidle")
    return page, ours, foreign, errors


def test_swagger_ui_loads_only_from_the_server(chromium, docs_server):
    page, ours, foreign, errors = _visit(chromium, docs_server.url, "/docs", ".opblock")
    try:
        assert foreign == []
        assert errors == []
        assert any(u.endswith("/swagger-ui-bundle.js") for u in ours)
        assert any(u.endswith("/openapi.json") for u in ours)
        assert page.locator(".opblock").count() >= 20  # every operation is listed
    finally:
        page.close()


def test_redoc_loads_only_from_the_server(chromium, docs_server):
    page, ours, foreign, errors = _visit(chromium, docs_server.url, "/redoc",
                                         "[data-section-id]")
    try:
        assert foreign == []
        assert errors == [], errors  # a blocked image would be a CSP violation here
        assert any(u.endswith("/redoc.standalone.js") for u in ours)
        assert any(u.endswith("/openapi.json") for u in ours)
        assert "tomoscope" in page.locator("h1").first.inner_text()
        logo = page.locator("img[alt='redocly logo']")
        assert logo.count() == 1 and logo.get_attribute("src").startswith("data:image/svg+xml")
    finally:
        page.close()
