"""Every door admits through the engine's plan, on a real server over the shipped database: the
what-if sliders' whole range answered, the refusals naming the field that drives the cost,
an upload whose build would not fit refused (not a 500), and requests whose clients gave up
cancelled at the engine's next chunk; the server answers ``POST /tomography`` afterwards, under
its memory ceiling."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from tests.api.conftest import make_settings
from tests.api.served import Served

from tomoscope.api.app import create_app
from tomoscope.database.store import default_database_path
from tomoscope.service.admission import resident_bytes
from tomoscope.service.limits import DEFAULT_LIMITS

API = "/api/v1"
ONE = {"profile": {"heights_m": [0, 5000, 12000], "cn2dh": [2e-13, 6e-14, 3e-14]}}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    # the server's own ceiling: the grid below checks the process stays under it
    settings = make_settings(Path(default_database_path()), tmp_path_factory.mktemp("adm"),
                             memory_ceiling_bytes=DEFAULT_LIMITS.memory_ceiling_bytes)
    with Served(create_app(settings)) as s:
        with s.client() as c:  # the kernels compiled before the timed requests
            deadline = time.monotonic() + 600
            while not c.get(f"{API}/health").json().get("warm"):
                assert time.monotonic() < deadline
                time.sleep(0.5)
        yield s


def test_the_what_if_sliders_whole_range_is_answered(server: Served) -> None:
    """1-12 guide stars, 0.5-6′, zenith 0-60°, LGS and NGS (the corners, and the cases the
    old bounds refused although they run in under a second), each answered 200."""
    grid: list[dict[str, Any]] = [
        {"asterism_arcmin": a, "system": {"n_lgs": k, "zenith_deg": z, "lgs_altitude_m": lgs}}
        for k in (1, 12) for a in (0.5, 6.0) for z in (0.0, 60.0) for lgs in (90e3, None)]
    grid += [{"asterism_arcmin": 6, "system": {"n_lgs": 12}},
             {"asterism_arcmin": 2, "system": {"n_lgs": 10, "zenith_deg": 45}},
             {"asterism_arcmin": 6, "system": {"n_lgs": 8, "zenith_deg": 60}},
             {"asterism_arcmin": 3, "system": {"n_lgs": 7, "lgs_altitude_m": 60e3}}]
    ceiling = server.app.state.tomoscope.settings.memory_ceiling_bytes
    with server.client() as c:
        for body in grid:
            r = c.post(f"{API}/databases/default/whatif/sample", json=body)
            assert r.status_code == 200, (body, r.text)
            assert resident_bytes() < ceiling
        assert c.post(f"{API}/tomography", json=ONE).status_code == 200


def test_refusals_name_the_field_that_drives_the_cost(server: Served) -> None:
    with server.client() as c:
        cases = [
            (f"{API}/jobs", {"system": {"n_lgs": 24, "dm_pitch_m": 0.1}},
             ["body", "system", "n_lgs"]),
            (f"{API}/databases/default/whatif/sample",
             {"asterism_arcmin": 6, "system": {"dm_pitch_m": 0.01, "n_lgs": 12}},
             ["body", "system", "dm_pitch_m"]),
            (f"{API}/tomography",
             {"profile": {"heights_m": [0, 5000, 89_999], "cn2dh": [1e-13, 5e-14, 1e-14]}},
             ["body", "profile", "heights_m", 2]),
        ]
        for url, body, loc in cases:
            t0 = time.monotonic()
            r = c.post(url, json=body)
            assert time.monotonic() - t0 < 1.0
            assert r.status_code == 422, r.text
            d = r.json()["detail"][0]
            assert d["loc"] == loc and d["type"] == "work_limit", d
            assert "over the limit" in d["msg"] or "LGS" in d["msg"], d["msg"]


def test_an_upload_whose_build_would_not_fit_is_refused(server: Served) -> None:
    """A 71-byte CSV with a layer 1 m under the LGS: its error table would need a χ table of
    10¹¹ samples. Refused naming the layer, before anything is allocated."""
    csv = b"id,0,5000,89999\np1,1e-13,5e-14,1e-14\n"
    with server.client() as c:
        r = c.post(f"{API}/uploads", files={"file": ("high.csv", csv, "text/csv")})
        assert r.status_code == 422, r.text
        d = r.json()["detail"][0]
        assert d["loc"] == ["body", "file"] and "below the LGS" in d["msg"], d
        assert c.post(f"{API}/tomography", json=ONE).status_code == 200


def test_requests_whose_clients_gave_up_are_cancelled(server: Served,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A whole-database track and a compression study of 300 profiles, one on each engine
    thread, whose clients leave after 0.5 s stop at the engine's next chunk (both end in
    Cancelled, and the study's answer is not kept): the engine pool is free again, and the next
    request is answered."""
    from tomoscope.api.routers import studies, whatif
    from tomoscope.fourier.engine import Cancelled

    ended: list[str] = []

    def watched(module: Any, name: str) -> None:
        real = getattr(module, name)

        def run(*args: Any, **kw: Any) -> Any:
            try:
                return real(*args, **kw)
            except Cancelled:
                ended.append(name)
                raise

        monkeypatch.setattr(module, name, run)

    watched(whatif, "_track")
    watched(studies, "_compression")
    # admitted whatever the machine's load now (the estimates scale with it): this is about
    # cancelling, not about the bound
    from dataclasses import replace

    from tomoscope.api import contract
    from tomoscope.service.limits import Limits

    state = server.app.state.tomoscope
    admitted = replace(Limits.from_settings(state.settings), max_request_seconds=3600.0)
    monkeypatch.setattr(contract, "limits", lambda request: admitted)
    with server.client() as c:
        pid = c.get(f"{API}/databases/default/profiles",
                    params={"limit": 1}).json()["items"][0]["id"]
    track = ("whatif/track", {"profile": pid, "system": {"n_lgs": 3}})  # ~11 chunks × 12 Θ
    # one call of the sample, then one per compressed profile and N: 1500 more chunks (4 s)
    study = {"asterism": 2, "sample": 300}

    def give_up(path: str, body: dict[str, Any] | None) -> None:
        with pytest.raises(httpx.TimeoutException):
            url = f"{server.url}{API}/databases/default/{path}"
            if body is None:
                httpx.get(url, params=study, timeout=0.5)
            else:
                httpx.post(url, json=body, timeout=0.5)

    threads = [threading.Thread(target=give_up, args=a)
               for a in (track, ("compression", None))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    pool = server.app.state.tomoscope.engine_pool
    t0 = time.monotonic()
    while pool._inflight and time.monotonic() - t0 < 40:
        time.sleep(0.05)
    assert pool._inflight == 0
    assert sorted(ended) == ["_compression", "_track"]
    entry = server.app.state.tomoscope.registry.get("default")
    assert not [k for k in entry.cache.keys() if "compression" in k]
    with server.client() as c:
        assert c.post(f"{API}/tomography", json=ONE).status_code == 200
