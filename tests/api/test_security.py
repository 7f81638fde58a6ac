"""The server's defences over a real uvicorn server: the token on every route that runs the engine
(for an app configured as on 0.0.0.0), the Host allow-list, the Origin check, bounded JSON
bodies, the security headers on a 500, and 422 answers that do not echo what they refuse.

The app is configured for the address a deployment would give (``host="0.0.0.0"``) while uvicorn
listens on a free loopback port: the checks depend on the app's settings, not on the socket.
"""

from __future__ import annotations

import ast
import inspect
import json
import textwrap
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from fastapi.routing import APIRoute
from served import Served

from tomoscope.api.app import api_routers, create_app
from tomoscope.api.security import SECURITY_HEADERS, declared
from tomoscope.api.settings import LOOPBACK_HOSTS, Settings
from tomoscope.fourier import levels

API = "/api/v1"
TOKEN_OPERATIONS = frozenset(route.operation_id for router, deps in api_routers()
                             for route in router.routes
                             if isinstance(route, APIRoute) and declared(route, deps))
"""The operations whose routes declare that they run the engine (the guard's one list)."""
TOKEN = "s3cret-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@contextmanager
def served(db_path: Path, state: Path, **kw: object) -> Iterator[Served]:
    settings = Settings(db_path=db_path, state_dir=state, **kw)  # type: ignore[arg-type]
    with Served(create_app(settings)) as s:
        yield s


@pytest.fixture(scope="module")
def public(api_db_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """An app configured as on 0.0.0.0 with a token."""
    with served(api_db_path, tmp_path_factory.mktemp("public"), host="0.0.0.0",
                token=TOKEN) as s:
        yield s


def _upload_file(api_db) -> dict[str, tuple[str, bytes, str]]:  # type: ignore[no-untyped-def]
    h = api_db.profiles.heights_m
    lines = ["id," + ",".join(f"{x:g}" for x in h)]
    for i in range(2):
        lines.append(f"u{i}," + ",".join(f"{v:.6e}" for v in api_db.profiles.cn2dh[i]))
    return {"file": ("p.csv", ("\n".join(lines) + "\n").encode(), "text/csv")}


def _engine_requests(api_db) -> dict[str, dict[str, object]]:  # type: ignore[no-untyped-def]
    """One valid request per guarded operation (httpx.Client.request keyword arguments)."""
    pid = str(api_db.profiles.ids[0])
    db = f"{API}/databases/default"
    return {
        "tomography": {"method": "POST", "url": f"{API}/tomography",
                       "json": {"profile": {"heights_m": [0.0, 8000.0],
                                            "cn2dh": [2e-13, 1e-13]}}},
        "create_job": {"method": "POST", "url": f"{API}/jobs",
                       "json": {"system": {"n_lgs": 4}, "asterisms_arcmin": [2.0]}},
        "cancel_job": {"method": "DELETE", "url": f"{API}/jobs/0123abcd"},
        "upload_profiles": {"method": "POST", "url": f"{API}/uploads",
                            "files": _upload_file(api_db)},
        "asterism_scaling": {"method": "GET", "url": f"{db}/scaling", "params": {"ids": pid}},
        "averaging_study": {"method": "GET", "url": f"{db}/averaging",
                            "params": {"asterism": 1.0, "n": 3}},
        "compression_sweep": {"method": "GET", "url": f"{db}/compression",
                              "params": {"asterism": 1.0, "sample": 3, "n_layers": "2"}},
        "get_median_profile": {"method": "GET", "url": f"{db}/median-profile"},
        "scaling_fit": {"method": "GET", "url": f"{db}/scaling-fit", "params": {"ids": pid}},
        "explain_profile": {"method": "GET", "url": f"{db}/profiles/{pid}/explain"},
        "whatif_sample": {"method": "POST", "url": f"{db}/whatif/sample",
                          "json": {"asterism_arcmin": 2.0, "sample": 16}},
        "percentile_track": {"method": "POST", "url": f"{db}/whatif/track",
                             "json": {"profile": pid, "diameters_arcmin": [1.0, 2.0]}},
        # an unknown profile: past the token it is a 404, and no TipTop run starts
        "tiptop_budget": {"method": "POST", "url": f"{db}/profiles/no-such-profile/tiptop"},
    }


def test_every_engine_operation_needs_the_token_off_loopback(public, api_db):
    requests = _engine_requests(api_db)
    assert set(requests) == TOKEN_OPERATIONS
    with public.client() as c:
        for op, req in requests.items():
            for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN}):
                r = c.request(**req, headers=headers)  # type: ignore[arg-type]
                assert r.status_code == 401, (op, headers, r.status_code, r.text)
                assert r.headers["www-authenticate"] == "Bearer"
                assert r.json()["detail"] == "missing or wrong bearer token"
                for name, value in SECURITY_HEADERS:
                    assert r.headers[name.decode()] == value.decode()
        before = levels.PLANS.hits + levels.PLANS.misses
        for op, req in requests.items():
            r = c.request(**req, headers=AUTH)  # type: ignore[arg-type]
            expected = 404 if op in ("cancel_job", "tiptop_budget") else (200, 201, 202)
            assert r.status_code in ((expected,) if isinstance(expected, int) else expected), \
                (op, r.status_code, r.text)
        # with the token the work was done (the engine asked its plan cache)
        assert levels.PLANS.hits + levels.PLANS.misses > before


def _engine_calls(fn) -> set[str]:  # type: ignore[no-untyped-def]
    """The calls of ``fn``'s body that run engine work: ``run_engine``, anything given the engine
    pool (``pool.run``, a study's cache), a job's ``jobs.submit`` or ``jobs.cancel``."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    found = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
        owner = getattr(f.value, "id", "") if isinstance(f, ast.Attribute) else ""
        if name == "run_engine" or (owner, name) in (("pool", "run"), ("jobs", "submit"),
                                                     ("jobs", "cancel")):
            found.add(f"{owner}.{name}" if owner else name)
        elif any(isinstance(arg, ast.Name) and arg.id == "pool" for arg in node.args):
            found.add(f"{name}(pool)")
    return found


def test_every_route_that_runs_the_engine_declares_it():
    """A route whose handler takes the engine pool or calls what runs engine work (or starts or
    stops a job) declares ENGINE_WORK, so the guard asks it for the token; and every route that
    declares it does one of those (the declaration is not a list kept by hand)."""
    checked = 0
    for router, deps in api_routers():
        for route in router.routes:
            if not isinstance(route, APIRoute):
                continue
            calls = _engine_calls(route.endpoint)
            takes_pool = any(p.annotation == "EnginePoolDep"
                             for p in inspect.signature(route.endpoint).parameters.values())
            runs = bool(calls) or takes_pool
            assert runs == (declared(route, deps) is not None), (route.operation_id, calls)
            checked += runs
    assert checked == len(TOKEN_OPERATIONS) > 10


def test_the_schema_names_the_token_on_exactly_those_operations(public):
    with public.client() as c:
        doc = c.get("/openapi.json").json()
    assert doc["components"]["securitySchemes"]["bearerToken"]["scheme"] == "bearer"
    secured = {op["operationId"] for item in doc["paths"].values() for op in item.values()
               if "security" in op}
    assert secured == TOKEN_OPERATIONS


def _fill(path: str, api_db) -> str:  # type: ignore[no-untyped-def]
    return (path.replace("{db}", "default")
            .replace("{profile_id}", str(api_db.profiles.ids[0]))
            .replace("{job_id}", "0123abcd"))


QUERY = {"asterism": 1.0, "a": 1.0, "b": 2.0}


def test_no_open_operation_runs_the_engine(public, api_db):
    """Every operation the schema lists and the token does not guard, called with valid
    parameters: none of them asks the engine for anything (its plan cache counts every
    evaluation), while a guarded one does."""
    with public.client() as c:
        # the server's warm-up (kernels, the speed measure, priming) runs the engine in the
        # background: over before the counts are compared
        deadline = time.monotonic() + 300
        while not c.get(f"{API}/health").json().get("warm"):
            assert time.monotonic() < deadline, "the engine did not warm up"
            time.sleep(0.2)
        doc = c.get("/openapi.json").json()
        called = []
        for path, item in doc["paths"].items():
            for method, op in item.items():
                if op["operationId"] in TOKEN_OPERATIONS:
                    continue
                query = {**QUERY, "id": str(api_db.profiles.ids[0])}
                params = {p["name"]: query[p["name"]] for p in op.get("parameters", [])
                          if p["in"] == "query" and p.get("required")}
                kw: dict[str, object] = {"params": params}
                if method == "post":
                    kw["json"] = {}
                before = levels.PLANS.hits + levels.PLANS.misses
                r = c.request(method.upper(), _fill(path, api_db), **kw)  # type: ignore[arg-type]
                assert r.status_code < 500, (path, r.status_code, r.text)
                assert levels.PLANS.hits + levels.PLANS.misses == before, path
                called.append((method, path, r.status_code))
        assert len(called) >= 15
        assert sum(code == 200 for _, _, code in called) >= 12, called
        before = levels.PLANS.hits + levels.PLANS.misses
        r = c.get(f"{API}/databases/default/averaging", params={"asterism": 2.0, "n": 2},
                  headers=AUTH)
        assert r.status_code == 200
        assert levels.PLANS.hits + levels.PLANS.misses > before


def test_without_a_configured_token_off_loopback_no_work_is_accepted(api_db_path, tmp_path,
                                                                     api_db):
    with served(api_db_path, tmp_path / "state", host="0.0.0.0") as s, s.client() as c:
        for op, req in _engine_requests(api_db).items():
            r = c.request(**req, headers=AUTH)  # type: ignore[arg-type]
            assert r.status_code == 403, (op, r.status_code)
            assert "no token is configured" in r.json()["detail"]
        assert c.get(f"{API}/databases/default/table").status_code == 200


@pytest.fixture(scope="module")
def local(api_db_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """A loopback server with the default Host allow-list (no token needed)."""
    with served(api_db_path, tmp_path_factory.mktemp("local"),
                allowed_hosts=list(LOOPBACK_HOSTS)) as s:
        yield s


def test_default_allowed_hosts_are_the_loopback_names():
    assert Settings.model_fields["allowed_hosts"].default_factory() == list(LOOPBACK_HOSTS)  # type: ignore[call-arg, misc]
    assert Settings(host="0.0.0.0", allowed_hosts=["a.example"]).served_hosts == ["a.example"]
    assert Settings(host="10.1.2.3", allowed_hosts=[]).served_hosts == ["10.1.2.3"]
    with pytest.raises(ValueError, match="allowed_hosts"):
        Settings(allowed_hosts=["evil.*.example"])


@pytest.mark.parametrize("host", ["evil.example", "evil.example:{port}", "127.0.0.1.evil.example",
                                  "localhost.", "", "localhost:80x", "[::1]evil"])
def test_a_foreign_host_is_refused(local, host):
    """DNS rebinding: a page of evil.example whose name now resolves to 127.0.0.1."""
    host = host.format(port=local.port)
    if host == "localhost.":  # the same name with the root's dot: served
        with local.client() as c:
            assert c.get(f"{API}/health", headers={"Host": host}).status_code == 200
        return
    with local.client() as c:
        for method, url in (("GET", f"{API}/health"), ("GET", f"{API}/databases/default/table"),
                            ("GET", "/"), ("POST", f"{API}/tomography")):
            r = c.request(method, url, headers={"Host": host})
            assert r.status_code == 400, (host, url, r.status_code)
            assert "allowed_hosts" in r.json()["detail"]
            assert r.headers["x-frame-options"] == "DENY"


@pytest.mark.parametrize("host", ["127.0.0.1:{port}", "localhost:{port}", "LOCALHOST",
                                  "[::1]:{port}", "127.0.0.1"])
def test_loopback_names_are_served(local, host):
    with local.client() as c:
        r = c.get(f"{API}/health", headers={"Host": host.format(port=local.port)})
        assert r.status_code == 200


def test_configured_hosts(api_db_path, tmp_path):
    with served(api_db_path, tmp_path / "s", allowed_hosts=["tomo.example.org", "*.obs.example"]
                ) as s, s.client() as c:
        for host, code in (("tomo.example.org", 200), ("a.b.obs.example:8443", 200),
                           ("obs.example", 400), ("localhost", 400), ("evil.example", 400)):
            assert c.get(f"{API}/health", headers={"Host": host}).status_code == code, host


def test_a_cross_origin_upload_is_refused(local, api_db):
    with local.client() as c:
        n_before = len(c.get(f"{API}/databases").json())
        evil = {"Origin": "http://evil.example"}
        r = c.post(f"{API}/uploads", files=_upload_file(api_db), headers=evil)
        assert r.status_code == 403 and "evil.example" in r.json()["detail"]
        assert len(c.get(f"{API}/databases").json()) == n_before
        for origin in ("null", "http://127.0.0.1", f"http://127.0.0.1:{local.port + 1}",
                       f"http://localhost.evil.example:{local.port}", "file://"):
            r = c.post(f"{API}/databases/default/select", json={"n": 1},
                       headers={"Origin": origin})
            assert r.status_code == 403, origin
        r = c.post(f"{API}/jobs", json={"asterisms_arcmin": [1.0]},
                   headers={"Sec-Fetch-Site": "cross-site"})
        assert r.status_code == 403
        # the server's own page, and clients that send no Origin
        own = {"Origin": local.url, "Sec-Fetch-Site": "same-origin"}
        r = c.post(f"{API}/uploads", files=_upload_file(api_db), headers=own)
        assert r.status_code == 201, r.text
        assert c.post(f"{API}/databases/default/select", json={"n": 1}).status_code == 200
        # reads stay open to other origins (what CORS then lets a page read is another matter)
        assert c.get(f"{API}/health", headers=evil).status_code == 200


def test_an_engine_get_from_another_site_is_refused(local):
    with local.client() as c:
        r = c.get(f"{API}/databases/default/compression", params={"asterism": 1.0},
                  headers={"Sec-Fetch-Site": "cross-site", "Origin": "http://evil.example"})
        assert r.status_code == 403
        r = c.get(f"{API}/databases/default/compression",
                  params={"asterism": 1.0, "sample": 2, "n_layers": "1"},
                  headers={"Sec-Fetch-Site": "same-origin"})
        assert r.status_code == 200


def test_listed_cors_origins_may_post(api_db_path, tmp_path):
    with served(api_db_path, tmp_path / "s", cors_origins=["https://tools.example.org"]
                ) as s, s.client() as c:
        ok = {"Origin": "https://tools.example.org"}
        r = c.post(f"{API}/databases/default/select", json={"n": 1}, headers=ok)
        assert r.status_code == 200
        assert r.headers["access-control-allow-origin"] == "https://tools.example.org"
        r = c.post(f"{API}/databases/default/select", json={"n": 1},
                   headers={"Origin": "https://tools.example.org.evil.example"})
        assert r.status_code == 403


def test_a_500_carries_the_security_headers(api_db_path, tmp_path, monkeypatch):
    app = create_app(Settings(db_path=api_db_path, state_dir=tmp_path / "s"))

    def boom() -> None:
        raise RuntimeError("forced")

    app.add_api_route("/boom", boom)
    app.router.routes.insert(0, app.router.routes.pop())  # before the dashboard's mount at /

    import tomoscope.api.routers.analyses as analyses

    def broken(*a: object, **k: object) -> None:
        raise ZeroDivisionError("forced in an analysis")

    monkeypatch.setattr(analyses, "error_distribution", broken)  # where the route finds it
    with Served(app) as s, s.client() as c:
        for url in ("/boom", f"{API}/databases/default/distribution"):
            r = c.get(url)
            assert r.status_code == 500
            assert r.json() == {"detail": "internal server error"}
            assert "forced" not in r.text
            for name, value in SECURITY_HEADERS:
                assert r.headers[name.decode()] == value.decode(), (url, name)


def test_small_json_routes_bound_their_bodies(local):
    big = json.dumps({"asterisms_arcmin": [1.0] * 1_500_000}).encode()  # 7.5 MB
    assert len(big) > 7_000_000
    with local.client() as c:
        t0 = time.monotonic()
        r = c.post(f"{API}/databases/default/select", content=big,
                   headers={"Content-Type": "application/json"})
        assert r.status_code == 413 and "65536" in r.json()["detail"]
        # a body just over the bound without Content-Length (chunked) is refused as well
        chunks = [b'{"n": 1, "pad": "', b"x" * 70_000, b'"}']
        r = c.post(f"{API}/databases/default/select", content=iter(chunks),
                   headers={"Content-Type": "application/json"})
        assert r.status_code == 413
        r = c.post(f"{API}/jobs", content=big, headers={"Content-Type": "application/json"})
        assert r.status_code == 413
        assert time.monotonic() - t0 < 60  # a hang would hit the client timeout instead
        assert c.get(f"{API}/health").status_code == 200


def test_a_large_invalid_body_is_refused_without_echoing_it(local):
    body = {"profile": {"heights_m": ["x"] * 200_000, "cn2dh": [1e-13]}}
    with local.client() as c:
        r = c.post(f"{API}/tomography", json=body)
    assert r.status_code == 422
    detail = r.json()["detail"]
    assert 1 <= len(detail) <= 50
    assert len(r.content) < 50_000
    assert all(set(e) <= {"loc", "msg", "type", "input", "ctx"} for e in detail)
    assert detail[0]["loc"][0] == "body"
