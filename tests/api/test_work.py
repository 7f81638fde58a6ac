"""Endpoints that start work or take input: tomography, jobs, uploads; limits and security."""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from served import wait_job

from tomoscope.api import jobs as jobs_module
from tomoscope.api.app import create_app
from tomoscope.fourier import tomographic_error
from tomoscope.fourier.system import SystemConfig

API = "/api/v1"


# -- tomography --------------------------------------------------------------------------------
TWO_LAYERS = {"heights_m": [0.0, 10_000.0], "cn2dh": [3e-13, 1e-13]}


def test_tomography_matches_the_engine(client):
    body = {"profile": TWO_LAYERS, "system": {"asterism_diameter_arcmin": 1.5, "noise_rad2": 0.5}}
    r = client.post(f"{API}/tomography", json=body)
    assert r.status_code == 200, r.text
    got = r.json()
    system = SystemConfig(asterism_diameter_arcmin=1.5, noise_rad2=0.5)
    ref = tomographic_error(np.array(TWO_LAYERS["heights_m"]), np.array(TWO_LAYERS["cn2dh"]),
                            system)
    assert got["tomo_nm"] == pytest.approx(float(ref.total_nm[0]), rel=1e-9)
    assert got["noise_nm"] == pytest.approx(float(ref.noise_nm[0]), rel=1e-9)
    r0 = (0.423 * (2 * np.pi / 500e-9) ** 2 * 4e-13) ** -0.6
    assert got["r0_m"] == pytest.approx(r0)
    r = client.post(f"{API}/tomography", json=[body, body])
    assert r.status_code == 200 and len(r.json()) == 2


@pytest.mark.parametrize(
    "body, loc",
    [
        ({"profile": {"heights_m": [1000.0, 0.0], "cn2dh": [1e-13, 1e-13]}}, "heights_m"),
        ({"profile": {**TWO_LAYERS, "cn2dh": [-1e-13, 1e-13]}}, "cn2dh"),
        ({"profile": TWO_LAYERS, "system": {"n_lgs": 0}}, "n_lgs"),
        ({"profile": TWO_LAYERS, "system": {"asterism_diameter_arcmin": 30}},
         "asterism_diameter_arcmin"),
        ({"profile": TWO_LAYERS, "system": {"pupil": 3}}, "pupil"),
        ({"profile": {"heights_m": "high"}}, "heights_m"),
        ({}, "profile"),
    ],
)
def test_tomography_bad_input_names_the_field(client, body, loc):
    r = client.post(f"{API}/tomography", json=body)
    assert r.status_code == 422, r.text
    assert any(loc in map(str, d["loc"]) for d in r.json()["detail"]), r.json()


def test_tomography_layer_limit(settings_for):
    s = settings_for(max_layers=3)
    with TestClient(create_app(s)) as c:
        prof = {"heights_m": [0.0, 1.0, 2.0, 3.0], "cn2dh": [1e-13] * 4}
        r = c.post(f"{API}/tomography", json={"profile": prof})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "profile", "heights_m"]


def test_body_over_the_limit_is_413(settings_for):
    s = settings_for(max_body_bytes=1000)
    with TestClient(create_app(s)) as c:
        r = c.post(f"{API}/tomography", content=b"[" + b"1," * 2000 + b"1]",
                   headers={"content-type": "application/json"})
        assert r.status_code == 413
        # Without a Content-Length the stream is counted.
        r = c.post(f"{API}/tomography", content=iter([b"x" * 600, b"x" * 600]),
                   headers={"content-type": "application/json"})
        assert r.status_code == 413


# -- jobs --------------------------------------------------------------------------------------
def test_job_computes_the_database_of_another_system(client, api_db):
    req = {"database": "default", "system": {"noise_rad2": 4.0}, "asterisms": [1.0, 3.0]}
    r = client.post(f"{API}/jobs", json=req)
    assert r.status_code in (200, 202), r.text
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "done", job
    assert job["progress"] == 1.0
    db_id = job["result_database"]
    t = client.get(f"{API}/databases/{db_id}/table").json()
    assert t["asterisms_arcmin"] == [1.0, 3.0]
    assert t["ids"] == api_db.profiles.ids.tolist()
    system = api_db.system.replace(noise_rad2=4.0)
    # The engine's adaptive quadrature is accurate to a few 1e-3 (its stated tolerance), and
    # two evaluations of one profile in different batches agree to that, not to rounding.
    ref = tomographic_error(api_db.profiles.heights_m, api_db.profiles.cn2dh, system, [1.0, 3.0])
    np.testing.assert_allclose(t["total_nm"]["3"], ref.total_nm[:, 1], rtol=1e-2)
    # More noise never lowers the error (docs/design.md#exact-limits).
    assert np.all(np.array(t["total_nm"]["1"]) >= api_db.errors.total_nm[:, 0])
    listed = {d["id"]: d for d in client.get(f"{API}/databases").json()}
    assert listed[db_id]["source"] == "job" and listed[db_id]["system"]["noise_rad2"] == 4.0
    # its name says the system it was computed for, not only the database it came from
    name = listed[db_id]["name"]
    assert name.startswith(f"{listed['default']['name']} / ") and "noise 4 rad²" in name
    assert "Θ 1, 3′" in name
    # The same request again is answered from the cache at once.
    again = client.post(f"{API}/jobs", json=req)
    assert again.status_code == 200
    assert again.json()["status"] == "done" and again.json()["cached"]
    assert again.json()["result_database"] == db_id


class Gate:
    """Holds every build until opened, so queue and cancellation tests see a running job."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.opened = threading.Event()
        real = jobs_module.build_for_system

        def held(*args, **kwargs):
            self.opened.wait(60)
            return real(*args, **kwargs)

        monkeypatch.setattr(jobs_module, "build_for_system", held)


def test_full_queue_is_429_with_retry_after(settings_for, monkeypatch):
    gate = Gate(monkeypatch)
    s = settings_for(job_queue_length=1)
    with TestClient(create_app(s)) as c:
        first = c.post(f"{API}/jobs", json={"system": {"noise_rad2": 2.0}, "asterisms": [1]})
        assert first.status_code == 202
        second = c.post(f"{API}/jobs", json={"system": {"noise_rad2": 3.0}, "asterisms": [1]})
        assert second.status_code == 429
        assert int(second.headers["retry-after"]) > 0
        # The same request as the running one is not a new job: it is that job.
        same = c.post(f"{API}/jobs", json={"system": {"noise_rad2": 2.0}, "asterisms": [1]})
        assert same.json()["id"] == first.json()["id"]
        gate.opened.set()
        assert wait_job(c, first.json()["id"])["status"] == "done"


def test_cancel_a_running_job(settings_for, monkeypatch):
    gate = Gate(monkeypatch)
    with TestClient(create_app(settings_for())) as c:
        jid = c.post(f"{API}/jobs", json={"system": {"noise_rad2": 2.5}}).json()["id"]
        r = c.delete(f"{API}/jobs/{jid}")
        assert r.status_code == 200
        gate.opened.set()
        job = wait_job(c, jid)
        assert job["status"] == "cancelled" and job["result_database"] is None
        assert c.delete(f"{API}/jobs/{'0' * 20}").status_code == 404
        assert c.get(f"{API}/jobs/{'0' * 20}").status_code == 404


def test_job_events_stream_progress_until_the_end(client):
    jid = client.post(f"{API}/jobs", json={"system": {"noise_rad2": 1.5}, "asterisms": [2]}
                      ).json()["id"]
    with client.stream("GET", f"{API}/jobs/{jid}/events") as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        text = "".join(r.iter_text())
    events = [b for b in text.split("\n\n") if b.strip()]
    assert events[0].startswith("event: progress")
    assert events[-1].startswith("event: end") and '"done"' in events[-1]


@pytest.mark.parametrize(
    "body, loc",
    [
        ({"database": "nope"}, ["body", "database"]),
        ({"system": {"n_lgs": 0}}, ["body", "system", "n_lgs"]),
        ({"system": {"dm_pitch": 1}}, ["body", "system", "dm_pitch"]),
        # the key the client sent is named ('asterisms' is accepted for 'asterisms_arcmin')
        ({"asterisms": [1, 20]}, ["body", "asterisms", 1]),
        ({"asterisms_arcmin": [1, 20]}, ["body", "asterisms_arcmin", 1]),
        ({"asterisms": []}, ["body", "asterisms"]),
        ({"asterisms": [1, 1]}, ["body", "asterisms_arcmin"]),
        ({"asterisms": [True, False]}, ["body", "asterisms", 0]),
        ({"system": {"outer_scale_m": 1e300}}, ["body", "system", "outer_scale_m"]),
        ({"system": {"wavelength_m": 1e-300}}, ["body", "system", "wavelength_m"]),
        ({"system": {"n_lgs": "6"}}, ["body", "system", "n_lgs"]),
        ({"system": {"dm_pitch_m": 1e-4}}, ["body", "system", "dm_pitch_m"]),
        ({"system": {"lgs_altitude_m": 24_750.001}}, ["body", "system", "lgs_altitude_m"]),
    ],
)
def test_bad_job_requests_name_the_field(client, body, loc):
    r = client.post(f"{API}/jobs", json=body)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail[0]["loc"] == loc
    # every problem is about the field named (no spurious "should be a valid list" beside it)
    assert all(d["loc"][:2] == loc[:2] for d in detail), detail


def test_unfinished_jobs_are_queued_again_after_a_restart(settings_for):
    import json

    s = settings_for()
    jobs_dir = s.resolved_state_dir() / "jobs"
    jobs_dir.mkdir(parents=True)
    # What a server killed in the middle of a job leaves on disk: a record saying "running".
    record = {"id": "0123abcd", "database": "default", "status": "running", "progress": 0.4,
              "system": SystemConfig(noise_rad2=0.7).to_dict(), "asterisms_arcmin": [2.0],
              "created": time.time()}
    (jobs_dir / "0123abcd.json").write_text(json.dumps(record))
    with TestClient(create_app(s)) as c:
        job = wait_job(c, "0123abcd", timeout=300)
        assert job["status"] == "done"
        t = c.get(f"{API}/databases/{job['result_database']}/system").json()
        assert t["noise_rad2"] == 0.7


# -- uploads -----------------------------------------------------------------------------------
def wide_csv(api_db, rows: slice) -> bytes:
    h = api_db.profiles.heights_m
    lines = ["id," + ",".join(f"{x:g}" for x in h)]
    for i in range(*rows.indices(len(api_db))):
        j = api_db.profiles.cn2dh[i]
        lines.append(f"u{i}," + ",".join(repr(float(v)) for v in j))
    return ("\n".join(lines) + "\n").encode()


def test_upload_becomes_a_database_with_errors(client, api_db, settings):
    data = wide_csv(api_db, slice(0, 5))
    files = {"file": ("../../../../tmp/evil.csv", data, "text/csv")}
    r = client.post(f"{API}/uploads", files=files)
    assert r.status_code == 201, r.text
    up = r.json()
    assert up["n_profiles"] == 5 and up["has_errors"]
    t = client.get(f"{API}/databases/{up['id']}/table").json()
    assert t["ids"] == [f"u{i}" for i in range(5)]
    # Same profiles, same system: the same errors as the engine gives for them.
    ref = tomographic_error(api_db.profiles.heights_m, api_db.profiles.cn2dh[:5], api_db.system,
                            api_db.asterisms_arcmin)
    np.testing.assert_allclose(t["total_nm"]["1"], ref.total_nm[:, 0], rtol=1e-2)
    state = settings.resolved_state_dir()
    names = [p.name for p in state.rglob("*") if p.is_file()]
    assert not any("evil" in n for n in names)


def test_upload_takes_every_format_name_of_the_readers(client):
    from tomoscope.atmosphere.formats import READ_FORMATS

    op = client.get("/openapi.json").json()["paths"][f"{API}/uploads"]["post"]
    param = next(p for p in op["parameters"] if p["name"] == "format")
    assert set(param["schema"]["enum"]) == {"auto", "csv", "fits", "ini", *READ_FORMATS}
    ini = Path(__file__).parents[1] / "atmosphere" / "data" / "ltao_4lgs.ini"
    r = client.post(f"{API}/uploads", params={"format": "tiptop-ini"},
                    files={"file": ("ltao.ini", ini.read_bytes(), "text/plain")})
    assert r.status_code == 201, r.text
    assert r.json()["n_profiles"] == 1 and r.json()["n_layers"] == 3


def test_upload_errors_name_row_and_column(client, api_db):
    data = wide_csv(api_db, slice(0, 3)).decode().splitlines()
    cells = data[2].split(",")
    cells[4] = "banana"
    data[2] = ",".join(cells)
    files = {"file": ("p.csv", ("\n".join(data) + "\n").encode(), "text/csv")}
    r = client.post(f"{API}/uploads", files=files)
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == ["body", "file"]
    assert d["row"] is not None and d["column"] is not None
    assert "banana" in d["msg"] or str(d["row"]) in d["msg"]


def test_upload_over_the_size_limit_is_413(settings_for, api_db):
    s = settings_for(max_body_bytes=2000)
    with TestClient(create_app(s)) as c:
        r = c.post(f"{API}/uploads", files={"file": ("p.csv", wide_csv(api_db, slice(0, 5)))})
    assert r.status_code == 413


def test_upload_profile_limit(settings_for, api_db):
    s = settings_for(max_profiles_per_upload=2)
    with TestClient(create_app(s)) as c:
        r = c.post(f"{API}/uploads", files={"file": ("p.csv", wide_csv(api_db, slice(0, 5)))})
    assert r.status_code == 422 and "limit" in r.json()["detail"][0]["msg"]


def test_large_upload_holds_profiles_until_a_job(settings_for, api_db):
    s = settings_for(small_upload_profiles=2)
    with TestClient(create_app(s)) as c:
        r = c.post(f"{API}/uploads", files={"file": ("p.csv", wide_csv(api_db, slice(0, 4)))})
        assert r.status_code == 201, r.text
        up = r.json()
        assert not up["has_errors"] and up["n_profiles"] == 4
        assert c.get(f"{API}/databases/{up['id']}/profiles").json()["total"] == 4
        jid = c.post(f"{API}/jobs", json={"database": up["id"], "asterisms": [1]}).json()["id"]
        job = wait_job(c, jid)
        assert job["status"] == "done"
        t = c.get(f"{API}/databases/{job['result_database']}/table").json()
        ref = tomographic_error(api_db.profiles.heights_m, api_db.profiles.cn2dh[:4],
                                api_db.system, [1.0])
        np.testing.assert_allclose(t["total_nm"]["1"], ref.total_nm[:, 0], rtol=1e-2)


# -- security ----------------------------------------------------------------------------------
def test_token_guards_work_off_loopback(settings_for, api_db):
    s = settings_for(host="0.0.0.0", token="s3cret")
    with TestClient(create_app(s)) as c:
        assert c.get(f"{API}/databases/default/table").status_code == 200
        body = {"system": {"noise_rad2": 1.1}, "asterisms": [1]}
        assert c.post(f"{API}/jobs", json=body).status_code == 401
        bad = {"Authorization": "Bearer nope"}
        assert c.post(f"{API}/jobs", json=body, headers=bad).status_code == 401
        files = {"file": ("p.csv", wide_csv(api_db, slice(0, 2)))}
        assert c.post(f"{API}/uploads", files=files).status_code == 401
        good = {"Authorization": "Bearer s3cret"}
        assert c.post(f"{API}/jobs", json=body, headers=good).status_code == 202
    s = settings_for(sub="b", host="0.0.0.0")
    with TestClient(create_app(s)) as c:
        assert c.post(f"{API}/jobs", json=body).status_code == 403


def test_security_headers_and_static_files(session_client):
    r = session_client.get("/")
    assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "default-src 'self'" in csp
    assert "unsafe-inline" not in csp.split("script-src")[1].split(";")[0]
    assert r.headers["x-content-type-options"] == "nosniff"
    url = session_client.get(f"{API}/health").json()["plotly_url"]
    js = session_client.get(url)
    assert js.status_code == 200 and js.content.lstrip().startswith(b"/**")
    assert "immutable" in js.headers["cache-control"]
    for bad in ("/..%2f..%2fpyproject.toml", "/js/../../pyproject.toml", "/%2e%2e/README.md"):
        r = session_client.get(bad)
        assert r.status_code == 404, bad


def test_docs_render_from_local_files_only(session_client):
    import re

    html = session_client.get("/docs").text
    srcs = re.findall(r'(?:src|href)="([^"]+)"', html)
    assert srcs and all(s.startswith("/") and not s.startswith("//") for s in srcs)
    for s in srcs:
        assert session_client.get(s).status_code == 200, s
    schema = session_client.get("/openapi.json").json()
    ops = [op for path in schema["paths"].values() for op in path.values()]
    assert all("operationId" in op for op in ops)
    assert len({op["operationId"] for op in ops}) == len(ops)


def test_cors_is_closed_unless_configured(session_client, settings_for):
    h = {"Origin": "http://example.org", "Access-Control-Request-Method": "GET"}
    r = session_client.options(f"{API}/health", headers=h)
    assert "access-control-allow-origin" not in r.headers
    s = settings_for(cors_origins=["http://example.org"])
    with TestClient(create_app(s)) as c:
        r = c.get(f"{API}/health", headers={"Origin": "http://example.org"})
        assert r.headers["access-control-allow-origin"] == "http://example.org"
        r = c.get(f"{API}/health", headers={"Origin": "http://other.org"})
        assert "access-control-allow-origin" not in r.headers


def test_internal_errors_carry_no_traceback(settings, monkeypatch):
    # An unexpected exception inside a route (a damaged database file has its own answer,
    # tests/api/test_faults.py): the client gets a bare 500, the log gets the traceback.
    from tomoscope.api.routers import profiles as profiles_router

    secret = str(settings.resolved_state_dir())

    def broken(entry, i):
        raise RuntimeError(f"unexpected failure under {secret}")

    monkeypatch.setattr(profiles_router, "_detail", broken)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        pid = c.get(f"{API}/databases/default/profiles?limit=1").json()["items"][0]["id"]
        r = c.get(f"{API}/databases/default/profiles/{pid}")
    assert r.status_code == 500
    assert r.json() == {"detail": "internal server error"}
    assert "Traceback" not in r.text and secret not in r.text


def test_upload_file_name_never_reaches_the_file_system(client, settings):
    r = client.post(f"{API}/uploads", files={"file": ("/etc/passwd", io.BytesIO(b"id,0\nx,-1\n"))})
    assert r.status_code == 422
    assert "/etc/passwd" not in r.text
