"""The live what-if's server side: warm-up, progress events, cancellation and shutdown, the
stratified sample and the percentile track."""

from __future__ import annotations

import asyncio
import json
import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from scipy import stats
from served import wait_job

from tomoscope.api import jobs as jobs_module
from tomoscope.api.app import create_app
from tomoscope.api.changed import Changed
from tomoscope.api.routers import whatif
from tomoscope.api.routers.whatif import track_groups
from tomoscope.database import build
from tomoscope.fourier import engine, tomographic_error

API = "/api/v1"


class CountedChunks:
    """Counts the chunks a build evaluates; each waits for ``step`` to be released, so a test
    decides when the next one may run. (The build passes its tolerance to every chunk; the
    comparison profiles, evaluated after the build, are called without it and not counted.)"""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, chunk: int) -> None:
        self.calls = 0
        self.step = threading.Semaphore(0)
        real = build.evaluate_chunk

        def counted(*args, **kwargs):
            if len(args) + len(kwargs) < 5:
                return real(*args, **kwargs)
            self.calls += 1
            assert self.step.acquire(timeout=60), "the test never released this chunk"
            return real(*args, **kwargs)

        monkeypatch.setattr(build, "evaluate_chunk", counted)
        monkeypatch.setattr(jobs_module, "JOB_CHUNK_SIZE", chunk)


def test_health_says_warm_once_the_kernels_are_compiled(settings_for, monkeypatch):
    release = threading.Event()
    real = engine.warm_up

    def held(*args, **kwargs):
        release.wait(60)
        return real(*args, **kwargs)

    monkeypatch.setattr(engine, "warm_up", held)
    with TestClient(create_app(settings_for())) as c:
        h = c.get(f"{API}/health").json()
        assert h["status"] == "ok" and h["warm"] is False and h["warm_up_s"] is None
        release.set()
        t0 = time.monotonic()
        while not (h := c.get(f"{API}/health").json())["warm"]:
            assert time.monotonic() - t0 < 600, "never warm"
            time.sleep(0.05)
        assert h["warm_up_s"] >= 0


def test_changed_wakes_an_awaiting_task_from_another_thread():
    changed = Changed()

    async def scenario() -> tuple[int, float, int]:
        seen = changed.version
        threading.Timer(0.05, changed.notify).start()
        t0 = time.monotonic()
        v = await changed.wait(seen, timeout=30)
        woke = time.monotonic() - t0
        # no change: the wait ends at its timeout with the version unchanged
        same = await changed.wait(v, timeout=0.05)
        return v - seen, woke, same - v

    bumped, woke, unchanged = asyncio.run(scenario())
    assert bumped == 1 and unchanged == 0
    assert woke < 20  # woken by the notification, not by the 30 s timeout


def test_a_cancelled_what_if_stops_its_work(settings_for, api_db, monkeypatch):
    chunk = 8
    n_chunks = -(-len(api_db) // chunk)
    assert n_chunks >= 4
    counted = CountedChunks(monkeypatch, chunk)
    with TestClient(create_app(settings_for())) as c:
        jid = c.post(f"{API}/jobs", json={"system": {"n_lgs": 3, "noise_rad2": 2.0},
                                          "asterisms": [3.0]}).json()["id"]
        counted.step.release()  # the first chunk runs
        t0 = time.monotonic()
        while c.get(f"{API}/jobs/{jid}").json()["progress"] == 0:
            assert time.monotonic() - t0 < 300
            time.sleep(0.02)
        assert c.delete(f"{API}/jobs/{jid}").json()["status"] in ("running", "cancelled")
        for _ in range(n_chunks):  # let every chunk run that still would
            counted.step.release()
        job = wait_job(c, jid, timeout=300)
        assert job["status"] == "cancelled" and job["result_database"] is None
        assert counted.calls <= 2 < n_chunks  # the chunk under way when cancelled, no more
        assert 0 < job["progress"] < 0.95


def test_shutdown_stops_a_running_build_at_its_next_chunk_and_it_resumes(settings_for,
                                                                          api_db, monkeypatch):
    chunk = 8
    s = settings_for()
    counted = CountedChunks(monkeypatch, chunk)
    body = {"system": {"noise_rad2": 1.7}, "asterisms": [2.0]}
    with TestClient(create_app(s)) as c:
        jid = c.post(f"{API}/jobs", json=body).json()["id"]
        counted.step.release()
        t0 = time.monotonic()
        while c.get(f"{API}/jobs/{jid}").json()["progress"] == 0:
            assert time.monotonic() - t0 < 300
            time.sleep(0.02)
        app_jobs = c.app.state.tomoscope.jobs  # type: ignore[attr-defined]
    # leaving the client ran the shutdown: the build stops at its next chunk
    counted.step.release()
    app_jobs._executor.shutdown(wait=True)
    assert counted.calls == 2
    record = json.loads((s.resolved_state_dir() / "jobs" / f"{jid}.json").read_text())
    assert record["status"] == "running"  # not cancelled: the next start resumes it
    for _ in range(10_000):
        counted.step.release()
    with TestClient(create_app(s)) as c:
        job = wait_job(c, jid, timeout=300)
        assert job["status"] == "done"
    n_chunks = -(-len(api_db) // chunk)
    assert counted.calls == 2 + n_chunks - 2  # the first two chunks were kept, not redone


def test_job_events_are_pushed_by_a_real_server(live):
    """Over uvicorn: the stream is framed as server-sent events (sse-starlette), starts with
    the job's state, carries progress events with a time estimate and ends with ``end``."""
    r = live.post(f"{API}/jobs", json={"system": {"n_lgs": 5, "noise_rad2": 0.3},
                                       "asterisms": [2.5]})
    assert r.status_code in (200, 202)
    jid = r.json()["id"]
    events = []
    with live.stream("GET", f"{API}/jobs/{jid}/events", timeout=300) as s:
        assert s.headers["content-type"].startswith("text/event-stream")
        name = None
        for line in s.iter_lines():
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                events.append((name, json.loads(line.split(":", 1)[1])))
    names = [n for n, _ in events]
    assert names[0] == "progress" and names[-1] == "end"
    assert events[-1][1]["status"] == "done"
    progress = [d for n, d in events if n == "progress"]
    assert all("eta_s" in d for d in progress)
    assert [d["progress"] for d in progress] == sorted(d["progress"] for d in progress)
    assert progress[-1]["status"] == "done" and progress[-1]["result_database"]


def test_sample_is_stratified_and_its_percentile_agrees_with_the_whole_database(client, api_db):
    pid = str(api_db.profiles.ids[7])
    system = {"n_lgs": 3, "noise_rad2": 2.0}
    r = client.post(f"{API}/databases/default/whatif/sample",
                    json={"system": system, "asterism_arcmin": 2.7, "profile": pid,
                          "sample": 32})
    assert r.status_code == 200, r.text
    s = r.json()
    assert s["sample"] is True and s["n_sample"] == 32 and len(s["total_nm"]) == 32
    assert len(set(s["ids"])) == 32
    sc = api_db.system.replace(n_lgs=3, noise_rad2=2.0)
    full = tomographic_error(api_db.profiles.heights_m, api_db.profiles.cn2dh, sc, [2.7])
    tot = full.total_nm[:, 0]
    row = 7
    # The selected profile's own error is computed, not estimated.
    assert np.isclose(s["selected"]["total_nm"], tot[row], rtol=1e-2)
    # The sample's errors are those of the profiles it names.
    index = {str(i): k for k, i in enumerate(api_db.profiles.ids)}
    np.testing.assert_allclose(s["total_nm"], tot[[index[i] for i in s["ids"]]], rtol=1e-2)
    # One profile per stratum of the built errors: the sample spans their range evenly.
    col = int(np.argmin(np.abs(api_db.errors.asterisms_arcmin - 2.7)))
    built = api_db.errors.total_nm[:, col]
    ranks = np.array([stats.percentileofscore(built, built[index[i]], kind="mean")
                      for i in s["ids"]])
    assert np.all(np.abs(np.sort(ranks) - (np.arange(32) + 0.5) * 100 / 32) <= 100 / 32 + 1)
    truth = stats.percentileofscore(tot, tot[row], kind="mean")
    est, se = s["selected"]["percentile"], s["selected"]["percentile_se"]
    assert se > 0 and abs(est - truth) <= 4 * se + 100 / 32


def test_a_sample_as_large_as_the_database_is_not_labelled_a_sample(client, api_db):
    n = len(api_db)
    r = client.post(f"{API}/databases/default/whatif/sample",
                    json={"asterism_arcmin": 2, "profile": str(api_db.profiles.ids[0]),
                          "sample": max(16, n)})
    assert r.status_code == 200, r.text
    s = r.json()
    assert s["n_sample"] == n and sorted(s["ids"]) == sorted(map(str, api_db.profiles.ids))
    assert s["sample"] is False and s["median_se_nm"] == 0 and s["selected"]["percentile_se"] == 0

def test_sample_and_track_name_bad_fields(client):
    url = f"{API}/databases/default/whatif"
    r = client.post(f"{url}/sample", json={"asterism_arcmin": 2, "profile": "nope"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "profile"]
    r = client.post(f"{url}/sample", json={"asterism_arcmin": 2, "system": {"n_lgs": 0}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:3] == ["body", "system", "n_lgs"]
    r = client.post(f"{url}/sample", json={"asterism_arcmin": 99})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "asterism_arcmin"]
    r = client.post(f"{url}/track", json={"profile": "x", "diameters_arcmin": [1, 1]})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "diameters_arcmin"]
    # the request contract's strict numbers, as for /tomography and /jobs
    for bad in (True, "2", None):
        r = client.post(f"{url}/sample", json={"asterism_arcmin": bad})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "asterism_arcmin"]
    # an integral float is a count (what numpy-based clients send), a fraction is not
    r = client.post(f"{url}/sample", json={"asterism_arcmin": 2, "sample": 100.5})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "sample"]
    r = client.post(f"{url}/track", json={"profile": "x", "diameters_arcmin": [1, 11]})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "diameters_arcmin", 1]


def test_percentile_track_is_the_rank_over_the_whole_database(client, api_db):
    pid = str(api_db.profiles.ids[3])
    diam = [0.5, 2.0, 6.0]
    r = client.post(f"{API}/databases/default/whatif/track",
                    json={"profile": pid, "diameters_arcmin": diam, "system": {"n_lgs": 4}})
    assert r.status_code == 200, r.text
    t = r.json()
    sc = api_db.system.replace(n_lgs=4)
    full = tomographic_error(api_db.profiles.heights_m, api_db.profiles.cn2dh, sc, diam).total_nm
    np.testing.assert_allclose(t["total_nm"], full[3], rtol=1e-2)
    for k in range(3):
        # ranks from an independent evaluation: equal unless a neighbour sits within the
        # engine's accuracy of the selected profile, then at most one rank apart
        want = 100.0 * (np.sum(full[:, k] < full[3, k]) + 0.5) / full.shape[0]
        assert abs(t["percentile"][k] - want) <= 100.0 / full.shape[0] + 1e-9
    assert t["database_p10_nm"][0] <= t["database_median_nm"][0] <= t["database_p90_nm"][0]
    # The tomographic error grows with the asterism (docs/design.md, its opening).
    assert t["database_median_nm"][0] < t["database_median_nm"][1] < t["database_median_nm"][2]

    # the same track streamed: one point per diameter, smallest first, equal to the answer
    with client.stream("POST", f"{API}/databases/default/whatif/track",
                       headers={"Accept": "text/event-stream"},
                       json={"profile": pid, "diameters_arcmin": diam[::-1],
                             "system": {"n_lgs": 4}}) as s:
        assert s.status_code == 200 and s.headers["content-type"].startswith("text/event-stream")
        events = sse_events(s.iter_lines())
    assert [n for n, _ in events] == ["point"] * 3 + ["result"]
    points = [d for _, d in events[:3]]
    assert [p["diameter_arcmin"] for p in points] == sorted(diam)
    result = events[-1][1]
    assert result["diameters_arcmin"] == diam[::-1]
    for p in points:
        k = p["index"]
        for f in ("total_nm", "percentile", "database_p10_nm", "database_median_nm",
                  "database_p90_nm"):
            assert p[f] == result[f][k]
            # the JSON answer of the first request, diameters in the other order
            np.testing.assert_allclose(p[f], t[f][diam.index(p["diameter_arcmin"])],
                                       rtol=1e-12)


def sse_events(lines) -> list[tuple[str | None, object]]:
    """(event, decoded data) of a server-sent event stream."""
    events, name = [], None
    for line in lines:
        if line.startswith("event:"):
            name = line.split(":", 1)[1].strip()
        elif line.startswith("data:"):
            events.append((name, json.loads(line.split(":", 1)[1])))
    return events


def test_track_groups_put_the_smallest_diameter_first_and_alone():
    d = [float(x) for x in np.round(np.linspace(0.5, 6.0, 12), 3)]
    groups = track_groups(d[::-1])
    flat = [d[::-1][k] for g in groups for k in g]
    assert flat == sorted(d) and len(groups[0]) == 1
    assert 2 < len(groups) < len(d)  # shared tables, and points before the last


def test_a_track_whose_client_goes_stops_at_the_next_chunk(live, api_db, monkeypatch):
    """Over uvicorn: the client reads the first point of a streamed track and closes the
    stream; the engine call under way then stops at its next chunk and none follows."""
    calls: list[list[float]] = []
    stopped: list[BaseException] = []
    held = threading.Semaphore(0)
    asked: list = []
    real = whatif.tomographic_error

    def counted(*args, **kwargs):
        calls.append(list(args[3]))
        asked.append(kwargs["cancelled"])
        if len(calls) > 1:
            assert held.acquire(timeout=60), "the test never released the second group"
        try:
            return real(*args, **kwargs)
        except BaseException as exc:
            stopped.append(exc)
            raise

    monkeypatch.setattr(whatif, "tomographic_error", counted)
    pid = str(api_db.profiles.ids[0])
    with live.stream("POST", f"{API}/databases/default/whatif/track",
                     headers={"Accept": "text/event-stream"},
                     json={"profile": pid}, timeout=120) as s:
        first = None
        for line in s.iter_lines():
            if line.startswith("data:"):
                first = json.loads(line.split(":", 1)[1])
                break
        t0 = time.monotonic()
        while len(calls) < 2:  # the second group's call is under way (held)
            assert time.monotonic() - t0 < 60
            time.sleep(0.01)
    assert first is not None and first["diameter_arcmin"] == 0.5 and first["index"] == 0
    t0 = time.monotonic()
    while not asked[-1]():  # the server has seen the client go
        assert time.monotonic() - t0 < 30, "the server never saw the client go"
        time.sleep(0.02)
    held.release()
    t0 = time.monotonic()
    while not stopped:
        assert time.monotonic() - t0 < 60
        time.sleep(0.02)
    assert isinstance(stopped[0], engine.Cancelled)
    assert len(calls) == 2 < len(track_groups(list(whatif.TRACK_DIAMETERS)))

