"""What the dashboard's first paint is served with: the rendered index.html (plotly.js script and
preloads), compression, ETags and revalidation, caching headers, and the work done at start."""

from __future__ import annotations

import gzip
import json
import re
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace

import pytest
from fastapi.testclient import TestClient

from tomoscope.api.app import create_app
from tomoscope.api.http import accepts_gzip, etag_matches
from tomoscope.api.static import (
    HEAD_MARKER,
    PARTIAL_PLOTLY,
    first_paint_preloads,
    plotly_js,
    render_index,
)

API = "/api/v1"
GZIP = {"Accept-Encoding": "gzip"}
IDENTITY = {"Accept-Encoding": "identity"}


class _Head(HTMLParser):
    """The <script> and <link> elements of a page, as attribute dicts."""

    def __init__(self) -> None:
        super().__init__()
        self.scripts: list[dict[str, str | None]] = []
        self.links: list[dict[str, str | None]] = []
        self.inline_script = False
        self._in_script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "script":
            self.scripts.append(dict(attrs))
            self._in_script = True
        elif tag == "link":
            self.links.append(dict(attrs))

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._in_script = False

    def handle_data(self, data: str) -> None:
        if self._in_script and data.strip():
            self.inline_script = True


def parse(html: str) -> _Head:
    p = _Head()
    p.feed(html)
    return p


def test_index_names_the_plotly_url_health_reports(session_client: TestClient) -> None:
    plotly_url = session_client.get(f"{API}/health").json()["plotly_url"]
    r = session_client.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    page = parse(r.text)
    assert HEAD_MARKER not in r.text
    plotly = [s for s in page.scripts if s.get("src") == plotly_url]
    assert len(plotly) == 1, page.scripts
    # defer: downloaded while the page parses, run before the module script in document order
    assert "defer" in plotly[0] and plotly[0].get("id") == "plotly-js"
    srcs = [s.get("src") for s in page.scripts]
    assert srcs.index(plotly_url) < srcs.index("/js/app.js")
    # the Content-Security-Policy allows no inline script: every script is a file
    assert not page.inline_script and all(s.get("src") for s in page.scripts)
    assert session_client.get("/index.html").text == r.text


def test_index_preloads_what_the_first_paint_fetches(session_client: TestClient) -> None:
    page = parse(session_client.get("/").text)
    preloads = [link for link in page.links if link.get("rel") == "preload"]
    hrefs = [link["href"] for link in preloads]
    assert hrefs == [f"{API}/databases", f"{API}/databases/default/table",
                     f"{API}/databases/default/comparisons"]
    for link in preloads:
        # as=fetch with crossorigin (anonymous): the mode and credentials of the page's fetch()
        assert link.get("as") == "fetch" and "crossorigin" in link
        assert session_client.get(str(link["href"])).status_code == 200
    modules = {link["href"] for link in page.links if link.get("rel") == "modulepreload"}
    imported = set()
    for js in Path(session_client.app.state.tomoscope.settings.frontend_dir, "js").glob("*.js"):
        imported |= {f"/js/{m}" for m in re.findall(r'from "\./([\w-]+\.js)"', js.read_text())}
    # the page's own module scripts (app.js, which the views import back) are fetched at once
    entry = {str(sc["src"]) for sc in page.scripts if sc.get("type") == "module"}
    assert entry == {"/js/app.js"}, page.scripts
    assert imported and imported - entry <= modules, imported - entry - modules


def test_index_revalidates_with_its_etag(session_client: TestClient) -> None:
    r = session_client.get("/")
    etag = r.headers["etag"]
    assert r.headers["cache-control"] == "no-cache"
    for tag in (etag, f"W/{etag}", f'"other", {etag}'):
        again = session_client.get("/", headers={"If-None-Match": tag})
        assert again.status_code == 304 and again.content == b"", tag
    assert session_client.get("/", headers={"If-None-Match": '"other"'}).status_code == 200


def test_table_is_gzipped_cacheable_and_revalidates(session_client: TestClient, api_db) -> None:  # noqa: ANN001
    url = f"{API}/databases/default/table"
    plain = session_client.get(url, headers=IDENTITY)
    assert plain.status_code == 200 and "content-encoding" not in plain.headers
    body = plain.json()
    assert body["ids"] == [str(i) for i in api_db.profiles.ids]
    # the gzip form is the same JSON
    with session_client.stream("GET", url, headers=GZIP) as r:
        raw = b"".join(r.iter_raw())
        assert r.headers["content-encoding"] == "gzip"
        assert "accept-encoding" in r.headers["vary"].lower()
    assert json.loads(gzip.decompress(raw)) == body
    etag = plain.headers["etag"]
    assert re.fullmatch(r'"[0-9a-f]{32}"', etag)
    assert plain.headers["cache-control"] == "no-cache"
    again = session_client.get(url, headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""
    assert again.headers["etag"] == etag
    assert session_client.get(url, headers={"If-None-Match": '"stale"'}).status_code == 200


def test_comparisons_are_gzipped_and_revalidate(session_client: TestClient, api_db) -> None:  # noqa: ANN001
    url = f"{API}/databases/default/comparisons"
    plain = session_client.get(url, headers=IDENTITY)
    assert [c["name"] for c in plain.json()] == [c.name for c in api_db.comparisons]
    for got, c in zip(plain.json(), api_db.comparisons, strict=True):
        assert got["cn2dh"] == pytest.approx(list(c.cn2dh.reshape(-1)), rel=1e-15)
        assert got["errors"][0]["total_nm"] == pytest.approx(float(c.errors.total_nm[0, 0]))
    with session_client.stream("GET", url, headers=GZIP) as r:
        raw = b"".join(r.iter_raw())
        assert r.headers["content-encoding"] == "gzip"
    assert json.loads(gzip.decompress(raw)) == plain.json()
    etag = plain.headers["etag"]
    assert session_client.get(url, headers={"If-None-Match": etag}).status_code == 304


def test_plotly_is_precompressed_and_immutable(session_client: TestClient) -> None:
    health = session_client.get(f"{API}/health").json()
    url = health["plotly_url"]
    frontend = Path(session_client.app.state.tomoscope.settings.frontend_dir)
    wheel_file = frontend / PARTIAL_PLOTLY  # the partial bundle, served by default
    assert health["plotly_bundle"] == "partial" and url.endswith("-tomoscope.min.js")
    # the same plotly.js release as the wheel's full bundle
    assert health["plotly_version"] == plotly_js()[1]
    with session_client.stream("GET", url, headers=GZIP) as r:
        raw = b"".join(r.iter_raw())
        assert r.headers["content-encoding"] == "gzip"
        assert r.headers["cache-control"] == "public, max-age=31536000, immutable"
        assert r.headers["content-type"].startswith("text/javascript")
    assert gzip.decompress(raw) == wheel_file.read_bytes()
    plain = session_client.get(url, headers=IDENTITY)
    assert "content-encoding" not in plain.headers
    assert plain.content == wheel_file.read_bytes()
    refused = session_client.get(url, headers={"Accept-Encoding": "gzip;q=0, identity"})
    assert "content-encoding" not in refused.headers


def test_other_answers_are_compressed_by_the_middleware(session_client: TestClient) -> None:
    frontend = Path(session_client.app.state.tomoscope.settings.frontend_dir)
    with session_client.stream("GET", "/js/app.js", headers=GZIP) as r:
        raw = b"".join(r.iter_raw())
        assert r.headers["content-encoding"] == "gzip"
    assert gzip.decompress(raw) == (frontend / "js" / "app.js").read_bytes()
    # small answers are not worth it
    small = session_client.get(f"{API}/health", headers=GZIP)
    assert "content-encoding" not in small.headers


def test_first_paint_answers_are_built_before_the_first_request(settings) -> None:  # noqa: ANN001
    app = create_app(settings)
    entry = app.state.tomoscope.registry.get("default")
    assert "table" not in entry.cache
    with TestClient(app):
        # the lifespan start built them: no request has been made yet
        assert {"table", "comparisons_bytes"} <= set(entry.cache.keys())


def test_accept_encoding_and_if_none_match_parsing() -> None:
    def req(**headers: str) -> SimpleNamespace:
        return SimpleNamespace(headers={k.replace("_", "-"): v for k, v in headers.items()})

    assert accepts_gzip(req(accept_encoding="gzip, deflate, br"))  # type: ignore[arg-type]
    assert accepts_gzip(req(accept_encoding="br;q=1.0, GZIP;q=0.5"))  # type: ignore[arg-type]
    assert accepts_gzip(req(accept_encoding="*"))  # type: ignore[arg-type]
    assert not accepts_gzip(req(accept_encoding="gzip;q=0"))  # type: ignore[arg-type]
    assert not accepts_gzip(req(accept_encoding="identity"))  # type: ignore[arg-type]
    assert not accepts_gzip(req())  # type: ignore[arg-type]
    tag = '"abc"'
    assert etag_matches(req(if_none_match='"x", "abc"'), tag)  # type: ignore[arg-type]
    assert etag_matches(req(if_none_match='W/"abc"'), tag)  # type: ignore[arg-type]
    assert etag_matches(req(if_none_match="*"), tag)  # type: ignore[arg-type]
    assert not etag_matches(req(if_none_match='"abcd"'), tag)  # type: ignore[arg-type]
    assert not etag_matches(req(), tag)  # type: ignore[arg-type]


def test_render_index_without_a_default_database(session_client) -> None:  # noqa: ANN001
    assert first_paint_preloads(session_client.app, None) == [f"{API}/databases"]
    html = render_index(f"<head>{HEAD_MARKER}</head>", "/vendor/p&q.js", [f"{API}/databases"])
    page = parse(html)
    assert [s.get("src") for s in page.scripts] == ["/vendor/p&q.js"]
    assert "p&amp;q" in html  # attribute values are escaped
    assert render_index("<head></head>", "/p.js", []) == "<head></head>"


def test_the_full_plotly_bundle_on_request(settings) -> None:  # noqa: ANN001
    app = create_app(settings.model_copy(update={"plotly_bundle": "full"}))
    with TestClient(app) as c:
        health = c.get(f"{API}/health").json()
        assert health["plotly_bundle"] == "full"
        body = c.get(health["plotly_url"], headers=IDENTITY).content
    assert body == plotly_js()[0].read_bytes()


def test_without_the_partial_bundle_the_full_one_is_served(settings, tmp_path) -> None:  # noqa: ANN001
    import shutil

    frontend = tmp_path / "frontend"
    shutil.copytree(settings.frontend_dir, frontend, ignore=shutil.ignore_patterns("vendor"))
    app = create_app(settings.model_copy(update={"frontend_dir": frontend}))
    with TestClient(app) as c:
        health = c.get(f"{API}/health").json()
    assert health["plotly_bundle"] == "full"
    assert health["plotly_url"] == f"/vendor/plotly-{plotly_js()[1]}.min.js"
