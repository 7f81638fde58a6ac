"""Faults: the server killed (SIGKILL) in the middle of a job or an upload, damaged database files,
and the engine pool's back-pressure.

The SIGKILL tests run ``tomoscope serve`` as a real uvicorn subprocess. Its builds are paced
(:data:`BOOTSTRAP`: small chunks and a pause after each) so that the kill lands in the middle of
the work whatever the engine's speed; the numbers are the real engine's.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from tests.api.served import wait_job

from tomoscope.api.app import create_app
from tomoscope.api.jobs import job_id
from tomoscope.api.registry import DatabaseEntry
from tomoscope.api.settings import Settings
from tomoscope.cli.main import main as cli_main
from tomoscope.database.build import build_database
from tomoscope.database.model import ErrorDatabase
from tomoscope.database.store import DatabaseError, load_database, save_database

API = "/api/v1"
N_PROFILES = 24
CHUNK = 4
PACE_S = 0.4

BOOTSTRAP = r"""
import json, os, sys, time
import tomoscope.database.build as build

_build = build.build_database

def paced(*args, **kwargs):
    # Small chunks and a pause after each, so a SIGKILL lands mid-build; no comparison profiles
    # (they are computed after the chunks and would only make the test longer).
    kwargs["chunk_size"] = int(os.environ["FAULT_CHUNK"])
    kwargs["comparisons"] = False
    report = kwargs.get("progress")

    def progress(done, total):
        with open(os.environ["FAULT_PROGRESS_LOG"], "a") as fh:
            fh.write(json.dumps([done, total]) + "\n")
        if report is not None:
            report(done, total)
        time.sleep(float(os.environ["FAULT_PACE_S"]))

    kwargs["progress"] = progress
    return _build(*args, **kwargs)

build.build_database = paced
from tomoscope.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """``tomoscope serve`` in its own process on a free loopback port, builds paced."""

    def __init__(self, db_path: Path, state_dir: Path, log_dir: Path, name: str,
                 env: dict[str, str] | None = None) -> None:
        self.port = free_port()
        self.progress_log = log_dir / f"{name}.progress"
        self.out = log_dir / f"{name}.log"
        self.cmd = [sys.executable, "-c", BOOTSTRAP, "serve", "--db", str(db_path), "--port",
                    str(self.port), "--state-dir", str(state_dir), "--log-level", "info"]
        self.env = {**os.environ, "FAULT_CHUNK": str(CHUNK), "FAULT_PACE_S": str(PACE_S),
                    "FAULT_PROGRESS_LOG": str(self.progress_log), **(env or {})}
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> Server:
        with open(self.out, "wb") as log:
            self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=log,
                                         stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while True:
            try:
                httpx.get(f"{self.url}{API}/health", timeout=2)
                return self
            except httpx.TransportError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self.kill()
                    raise AssertionError(f"server did not start:\n{self.log()}") from None
                time.sleep(0.1)

    def __exit__(self, *exc: object) -> None:
        self.kill()

    def kill(self) -> int | None:
        """SIGKILL the server (no clean-up of any kind can run) and reap it."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
        return self.proc.wait(timeout=30)

    def log(self) -> str:
        return self.out.read_text(errors="replace") if self.out.exists() else ""

    def progress(self) -> list[tuple[int, int]]:
        if not self.progress_log.exists():
            return []
        lines = self.progress_log.read_text().splitlines()
        return [tuple(json.loads(s)) for s in lines if s.strip()]  # type: ignore[misc]


def wait_until(cond, timeout: float, what: str, server: Server | None = None):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while True:
        got = cond()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}\n{server.log() if server else ''}")
        time.sleep(0.05)


@pytest.fixture(scope="module")
def fault_db_path(make_small_profiles, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A database of a few dozen profiles at Θ = 2', built with the real engine."""
    profiles = make_small_profiles(N_PROFILES, 2, seed=11)
    db = build_database(profiles, None, (2.0,), comparisons=False)
    path = tmp_path_factory.mktemp("faultdb") / "small.npz"
    save_database(db, path)
    return path


@pytest.fixture(scope="module")
def fault_db(fault_db_path: Path) -> ErrorDatabase:
    return load_database(fault_db_path)


def assert_every_file_whole(state: Path) -> None:
    """Every database file in the state folder loads cleanly; every build chunk is a whole npz."""
    for path in sorted(state.rglob("*.npz")):
        if "work" in path.relative_to(state).parts:
            with np.load(path, allow_pickle=False) as z:
                # every member reads back whole (zipfile checks each one's CRC-32)
                assert all(z[name].size > 0 for name in z.files), path
        else:
            db = load_database(path)
            assert len(db) > 0, path


# -- SIGKILL during a job --------------------------------------------------------------------------
def test_sigkill_during_a_job_resumes_it_and_serves_only_whole_files(
        fault_db_path: Path, fault_db: ErrorDatabase, tmp_path: Path) -> None:
    state, logs = tmp_path / "state", tmp_path / "logs"
    logs.mkdir()
    body = {"system": {"noise_rad2": 0.9}, "asterisms_arcmin": [2.0]}
    n_chunks = -(-N_PROFILES // CHUNK)
    with Server(fault_db_path, state, logs, "first") as srv:
        r = httpx.post(f"{srv.url}{API}/jobs", json=body, timeout=30)
        assert r.status_code == 202, r.text
        jid = r.json()["id"]
        work = state / "work" / jid
        # Kill once two chunks are on disk: the job is then certainly running, not finished.
        wait_until(lambda: len(list(work.glob("chunk-*.npz"))) >= 2, 120, "two chunks", srv)
        assert srv.kill() == -signal.SIGKILL
    record = json.loads((state / "jobs" / f"{jid}.json").read_text())
    assert record["status"] == "running"
    result = state / "databases" / f"job-{jid}.npz"
    assert not result.exists()
    chunks_before = len(list(work.glob("chunk-*.npz")))
    assert 2 <= chunks_before < n_chunks
    assert_every_file_whole(state)
    # What a kill in the middle of writing the result would leave: the writer's temporary file.
    leftover = state / "databases" / f".job-{jid}.npz.k1ll3d.tmp"
    leftover.write_bytes(b"PK\x03\x04 half of a database")

    with Server(fault_db_path, state, logs, "second") as srv, \
            httpx.Client(base_url=srv.url, timeout=30) as c:
        job = c.get(f"{API}/jobs/{jid}").json()
        # The unfinished job is reported and queued again (docs/operations.md: resumed).
        assert job["status"] in ("queued", "running"), job
        assert not leftover.exists()
        if job["status"] != "done":
            # no part of the result is served before it is complete
            assert c.get(f"{API}/databases/job-{jid}").status_code == 404
            assert all(not d["id"].startswith("job-") for d in c.get(f"{API}/databases").json())
        wait_until(lambda: c.get(f"{API}/jobs/{jid}").json()["status"] in
                   ("done", "failed", "cancelled"), 180, "the resumed job", srv)
        job = c.get(f"{API}/jobs/{jid}").json()
        assert job["status"] == "done", job
        assert c.get(f"{API}/databases/{job['result_database']}/system").json()[
            "noise_rad2"] == 0.9
        # It resumed: its first progress report already counts the chunks finished before.
        first_done, total = srv.progress()[0]
        assert (first_done, total) == (chunks_before * CHUNK, N_PROFILES)
    assert not work.exists()
    assert_every_file_whole(state)
    # An uninterrupted build of the same inputs in this process gives the same numbers.
    direct = build_database(fault_db.profiles, fault_db.system.replace(noise_rad2=0.9), (2.0,),
                            comparisons=False)
    got = load_database(result)
    np.testing.assert_allclose(got.errors.total_nm, direct.errors.total_nm, rtol=1e-9)
    np.testing.assert_array_equal(got.profiles.cn2dh, fault_db.profiles.cn2dh)


# -- SIGKILL during an upload ----------------------------------------------------------------------
def csv_of(db: ErrorDatabase, n: int) -> bytes:
    lines = ["id," + ",".join(f"{x:g}" for x in db.profiles.heights_m)]
    for i in range(n):
        lines.append(f"u{i}," + ",".join(repr(float(v)) for v in db.profiles.cn2dh[i]))
    return ("\n".join(lines) + "\n").encode()


def files_under(d: Path) -> list[Path]:
    return sorted(p for p in d.rglob("*") if p.is_file()) if d.exists() else []


def test_sigkill_during_a_slow_upload_leaves_nothing_visible(
        fault_db_path: Path, fault_db: ErrorDatabase, tmp_path: Path) -> None:
    state, logs, tmpdir = tmp_path / "state", tmp_path / "logs", tmp_path / "tmpdir"
    logs.mkdir()
    tmpdir.mkdir()
    boundary = "faultboundary"
    head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
            f"filename=\"big.csv\"\r\nContent-Type: text/csv\r\n\r\n").encode()
    row = csv_of(fault_db, 1).split(b"\n", 1)[1]
    declared = 8 * 1024 * 1024  # under the 16 MiB limit: the server keeps reading
    sent = 0
    # The body is spooled to a temporary file (in TMPDIR) past 1 MiB: send 3 MiB of it slowly.
    with Server(fault_db_path, state, logs, "upload", env={"TMPDIR": str(tmpdir)}) as srv:
        with socket.create_connection(("127.0.0.1", srv.port), timeout=30) as sock:
            sock.sendall(
                f"POST {API}/uploads HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                f"Content-Type: multipart/form-data; boundary={boundary}\r\n"
                f"Content-Length: {declared}\r\n\r\n".encode() + head)
            while sent < 3 * 1024 * 1024:
                sock.sendall(row * 64)
                sent += len(row) * 64
                time.sleep(0.002)
            assert srv.kill() == -signal.SIGKILL
    uploads = state / "uploads"
    assert files_under(uploads) == []
    assert files_under(tmpdir) == []  # the spooled body went with the process
    # What a kill while the handler copies the body, or while the database is written, leaves:
    (uploads / "incoming" / "0f1e2d3c4b5a69788796a5b4c3d2e1f0.csv").write_bytes(
        csv_of(fault_db, 3)[:-40])
    (uploads / ".upload-00aa11bb22cc33dd.npz.k1ll3d.tmp").write_bytes(b"PK\x03\x04 half")
    # and a stored upload cut short (a full disk, a copy interrupted)
    whole = fault_db_path.read_bytes()
    (uploads / "upload-0123456789abcdef.npz").write_bytes(whole[: len(whole) // 2])

    with Server(fault_db_path, state, logs, "upload-again") as srv, \
            httpx.Client(base_url=srv.url, timeout=60) as c:
        assert [d["id"] for d in c.get(f"{API}/databases").json()] == ["default"]
        for bad in ("upload-00aa11bb22cc33dd", "upload-0123456789abcdef"):
            assert c.get(f"{API}/databases/{bad}").status_code == 404
        assert files_under(uploads / "incoming") == []
        assert sorted(p.name for p in files_under(uploads)) == [
            "upload-0123456789abcdef.npz.damaged"]
        assert "upload-0123456789abcdef.npz" in srv.log()  # the warning names the file
        # and the service takes uploads as before
        r = c.post(f"{API}/uploads", files={"file": ("x.csv", csv_of(fault_db, 3), "text/csv")})
        assert r.status_code == 201, r.text
        assert c.get(f"{API}/databases/{r.json()['id']}").json()["n_profiles"] == 3


def test_sigkill_while_an_upload_is_computed_stores_nothing(
        fault_db_path: Path, fault_db: ErrorDatabase, tmp_path: Path) -> None:
    state, logs = tmp_path / "state", tmp_path / "logs"
    logs.mkdir()
    errors: list[BaseException] = []

    def post(url: str) -> None:
        try:
            httpx.post(f"{url}{API}/uploads", timeout=120,
                       files={"file": ("p.csv", csv_of(fault_db, 12), "text/csv")})
        except httpx.TransportError as exc:  # the server dies under it
            errors.append(exc)

    with Server(fault_db_path, state, logs, "ingest") as srv:
        t = threading.Thread(target=post, args=(srv.url,))
        t.start()
        # the upload's errors are being computed (one chunk finished, more to come)
        wait_until(lambda: any(d > 0 for d, _ in srv.progress()), 120, "the upload's build", srv)
        assert srv.kill() == -signal.SIGKILL
        t.join(timeout=60)
    assert errors, "the client should have lost its connection"
    uploads = state / "uploads"
    assert files_under(uploads) == []  # killed before the database was written: nothing
    with Server(fault_db_path, state, logs, "ingest-again") as srv:
        assert [d["id"] for d in httpx.get(f"{srv.url}{API}/databases").json()] == ["default"]
        assert files_under(uploads) == []


# -- damaged database files ------------------------------------------------------------------------
def damaged_copy(src: Path, dst: Path, how: str) -> Path:
    raw = bytearray(src.read_bytes())
    if how == "truncated":
        raw = raw[: int(0.6 * len(raw))]
    else:
        # a flipped byte in the middle: inside some member's compressed data
        raw[len(raw) // 2] ^= 0x5A
    dst.write_bytes(bytes(raw))
    with pytest.raises(DatabaseError):  # the premise: the store refuses it
        load_database(dst)
    return dst


@pytest.mark.parametrize("how", ["truncated", "flipped"])
def test_damaged_database_named_by_the_cli(fault_db_path: Path, tmp_path: Path, how: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    bad = damaged_copy(fault_db_path, tmp_path / f"{how}.npz", how)
    for argv in (["table", "--db", str(bad)],
                 ["serve", "--db", str(bad), "--state-dir", str(tmp_path / "state")]):
        assert cli_main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(bad) in err, err
        assert "damaged" in err or "truncated" in err, err


@pytest.mark.parametrize("how", ["truncated", "flipped"])
def test_damaged_database_named_when_the_service_starts(fault_db_path: Path, tmp_path: Path,
                                                        how: str) -> None:
    bad = damaged_copy(fault_db_path, tmp_path / f"{how}.npz", how)
    with pytest.raises(DatabaseError, match=str(bad)):
        create_app(Settings(db_path=bad, state_dir=tmp_path / "state"))


def plant_job(state: Path, db: ErrorDatabase, db_path: Path, status: str, noise: float,
              result_bytes: bytes) -> tuple[str, Path]:
    """A job record and its result file as a stopped server would have left them."""
    entry = DatabaseEntry("default", "small", "default", db, path=db_path)
    system = db.system.replace(noise_rad2=noise)
    jid = job_id(entry, system, [2.0])
    (state / "jobs").mkdir(parents=True, exist_ok=True)
    (state / "databases").mkdir(parents=True, exist_ok=True)
    rec = {"id": jid, "database": "default", "status": status, "progress": 1.0,
           "system": system.to_dict(), "asterisms_arcmin": [2.0], "created": time.time(),
           "result_database": f"job-{jid}" if status == "done" else None}
    (state / "jobs" / f"{jid}.json").write_text(json.dumps(rec))
    result = state / "databases" / f"job-{jid}.npz"
    result.write_bytes(result_bytes)
    return jid, result


@pytest.fixture
def job_result_bytes(fault_db: ErrorDatabase, tmp_path: Path) -> bytes:
    """A real result file: the served database's profiles for noise 0.8 rad²."""
    db = build_database(fault_db.profiles, fault_db.system.replace(noise_rad2=0.8), (2.0,),
                        comparisons=False)
    path = tmp_path / "result.npz"
    save_database(db, path)
    return path.read_bytes()


def test_done_job_with_a_truncated_result_is_failed_and_named(
        fault_db_path: Path, fault_db: ErrorDatabase, tmp_path: Path,
        job_result_bytes: bytes) -> None:
    state = tmp_path / "state"
    jid, result = plant_job(state, fault_db, fault_db_path, "done", 0.8,
                            job_result_bytes[: len(job_result_bytes) // 2])
    s = Settings(db_path=fault_db_path, state_dir=state)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        job = c.get(f"{API}/jobs/{jid}").json()
        assert job["status"] == "failed" and job["result_database"] is None
        assert f"job-{jid}.npz" in job["error"] and "truncated or damaged" in job["error"]
        assert str(state) not in job["error"]  # the client learns the file, not the server's path
        assert c.get(f"{API}/databases/job-{jid}").status_code == 404
        assert not result.exists() and result.with_name(result.name + ".damaged").exists()


def test_unfinished_job_with_a_flipped_result_is_computed_again(
        fault_db_path: Path, fault_db: ErrorDatabase, tmp_path: Path,
        job_result_bytes: bytes) -> None:
    state = tmp_path / "state"
    raw = bytearray(job_result_bytes)
    raw[len(raw) // 2] ^= 0x5A
    jid, result = plant_job(state, fault_db, fault_db_path, "running", 0.8, bytes(raw))
    s = Settings(db_path=fault_db_path, state_dir=state)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        wait_until(lambda: c.get(f"{API}/jobs/{jid}").json()["status"] in ("done", "failed"),
                   300, "the job computed again")
        job = c.get(f"{API}/jobs/{jid}").json()
        assert job["status"] == "done", job
        assert c.get(f"{API}/databases/job-{jid}/system").json()["noise_rad2"] == 0.8
    assert result.with_name(result.name + ".damaged").exists()
    expected = tmp_path / "expected.npz"
    expected.write_bytes(job_result_bytes)
    np.testing.assert_allclose(load_database(result).errors.total_nm,
                               load_database(expected).errors.total_nm, rtol=1e-9)


def test_unfinished_job_whose_result_was_written_is_done_at_once(
        fault_db_path: Path, fault_db: ErrorDatabase, tmp_path: Path,
        job_result_bytes: bytes) -> None:
    # Killed after the result was renamed into place but before the record said "done".
    state = tmp_path / "state"
    jid, result = plant_job(state, fault_db, fault_db_path, "running", 0.8, job_result_bytes)
    (state / "work" / "0badc0de").mkdir(parents=True)  # chunks of a job that is gone
    s = Settings(db_path=fault_db_path, state_dir=state)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        job = c.get(f"{API}/jobs/{jid}").json()
        assert job["status"] == "done" and job["result_database"] == f"job-{jid}"
        assert f"job-{jid}" in [d["id"] for d in c.get(f"{API}/databases").json()]
    assert json.loads((state / "jobs" / f"{jid}.json").read_text())["status"] == "done"
    assert list((state / "work").iterdir()) == []


# -- back-pressure of the engine pool -------------------------------------------------------------
@pytest.fixture
def blocked_engine(monkeypatch: pytest.MonkeyPatch) -> Iterator[threading.Event]:
    """POST /tomography blocks in the engine pool until the event is set."""
    from tomoscope.service import tomography

    release = threading.Event()
    real = tomography.evaluate

    def blocked(*args, **kw):  # type: ignore[no-untyped-def]
        release.wait(60)
        return real(*args, **kw)

    monkeypatch.setattr(tomography, "evaluate", blocked)
    yield release
    release.set()


def test_a_full_engine_pool_answers_503_and_reads_still_answer(
        fault_db_path: Path, tmp_path: Path, blocked_engine: threading.Event) -> None:
    import uvicorn

    s = Settings(db_path=fault_db_path, state_dir=tmp_path / "state", engine_pool_size=1,
                 engine_queue_length=1)
    app = create_app(s)
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port,
                                           log_level="warning"))
    serving = threading.Thread(target=server.run, daemon=True)
    serving.start()
    wait_until(lambda: server.started, 30, "uvicorn")
    url = f"http://127.0.0.1:{port}"
    body = {"profile": {"heights_m": [0.0, 8000.0], "cn2dh": [2e-13, 1e-13]}}
    answers: list[int] = []

    def post() -> None:
        answers.append(httpx.post(f"{url}{API}/tomography", json=body, timeout=120).status_code)

    held = [threading.Thread(target=post) for _ in range(2)]
    try:
        for t in held:  # one on the engine thread, one waiting: the pool's whole bound
            t.start()
        pool = app.state.tomoscope.engine_pool
        wait_until(lambda: pool._inflight == 2, 30, "two requests in the engine pool")
        with httpx.Client(base_url=url, timeout=60) as c:
            r = c.post(f"{API}/tomography", json=body)
            assert r.status_code == 503 and int(r.headers["Retry-After"]) >= 1, r.text
            # the read endpoints do not wait for the engine
            for path in ("/databases/default/table", "/databases/default/distribution",
                         "/databases/default/profiles?limit=5", "/health"):
                assert c.get(API + path).status_code == 200, path
            assert c.post(f"{API}/databases/default/select", json={"n": 3}).status_code == 200
            blocked_engine.set()
            for t in held:
                t.join(timeout=120)
            assert answers == [200, 200]
            assert pool._inflight == 0
            assert c.post(f"{API}/tomography", json=body).status_code == 200
    finally:
        blocked_engine.set()
        server.should_exit = True
        serving.join(timeout=30)


def test_a_long_job_thread_leaves_a_core_to_the_requests() -> None:
    """A job larger than a what-if (the default database at a few diameters) runs its engine
    loops on all cores but one; a what-if-sized one on every core. The limit is the job
    thread's own."""
    import numba

    from tomoscope.api.jobs import INTERACTIVE_EVALUATIONS, _engine_threads

    before = numba.get_num_threads()
    seen: list[int] = []

    def job_thread(n_evaluations: int) -> None:
        _engine_threads(n_evaluations)
        seen.append(numba.get_num_threads())

    for n in (INTERACTIVE_EVALUATIONS + 1, INTERACTIVE_EVALUATIONS):
        t = threading.Thread(target=job_thread, args=(n,))
        t.start()
        t.join()
    pool = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    assert seen == [max(1, pool - 1), pool]
    assert numba.get_num_threads() == before


def test_a_result_damaged_after_the_start_is_named_to_the_client(
        fault_db_path: Path, fault_db: ErrorDatabase, tmp_path: Path,
        job_result_bytes: bytes) -> None:
    """A flipped byte inside a done job's result is not seen at the start (the file is whole);
    the request that loads it gets a 500 naming the file, without the server's directories."""
    state = tmp_path / "state"
    raw = bytearray(job_result_bytes)
    raw[len(raw) // 2] ^= 0x5A
    jid, result = plant_job(state, fault_db, fault_db_path, "done", 0.8, bytes(raw))
    s = Settings(db_path=fault_db_path, state_dir=state)
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        r = c.get(f"{API}/databases/job-{jid}/table")
        assert r.status_code == 500, r.text
        detail = r.json()["detail"]
        assert f"job-{jid}.npz" in detail and "internal server error" not in detail
        assert str(state) not in detail and str(tmp_path) not in detail
        assert c.get(f"{API}/health").status_code == 200  # the service itself keeps going


# -- uploads bounded while read ----------------------------------------------------------------
TOMOGRAPHY_BODY = {"profile": {"heights_m": [0.0, 8000.0], "cn2dh": [2e-13, 1e-13]}}


def upload(c: TestClient, data: bytes, name: str = "p.csv") -> httpx.Response:
    return c.post(f"{API}/uploads", files={"file": (name, data, "text/csv")})


def test_uploads_over_a_bound_are_422_at_once_naming_the_column(client: TestClient) -> None:
    n = 20_000  # 20 times the service's altitude bins
    wide = ("id," + ",".join(str(10 * i) for i in range(n)) + "\np1,"
            + ",".join(["1e-16"] * n) + "\n").encode()
    high = b"id,0,89999\np1,1e-13,1e-13\n"  # a layer 1 m below the LGS
    long_ = b"id,height_m,cn2dh\n" + b"".join(b"p1,%d,1e-16\n" % (10 * i) for i in range(1001))
    for data, column, kind, words in (
            (wide, None, "profile_file", "a header may have"),
            (high, "89999", "work_limit", "below the LGS"),
            (long_, "height_m", "profile_file", "more than the limit of 1000")):
        t0 = time.monotonic()
        r = upload(client, data)
        elapsed = time.monotonic() - t0
        assert r.status_code == 422, r.text
        d = r.json()["detail"][0]
        assert d["loc"] == ["body", "file"] and d["type"] == kind and d["column"] == column, d
        assert words in d["msg"], d
        assert elapsed < 1.0, f"refused after {elapsed:.2f} s: {d['msg']}"
    assert [s["id"] for s in client.get(f"{API}/databases").json()] == ["default"]
    assert client.post(f"{API}/tomography", json=TOMOGRAPHY_BODY).status_code == 200


# -- a full disk: 507, and the queue, the store and the registry as they were -------------------
@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 4 MiB tmpfs of this test's own (root only): a disk that really fills up."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(disk)],
            capture_output=True).returncode != 0:
        pytest.skip("mounting a tmpfs needs root")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def fill(disk: Path) -> Path:
    """Fill the disk to its last byte; the filler file is returned, to be removed."""
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o600)
    try:
        for size in (1 << 16, 1 << 12, 1):
            while True:
                try:
                    os.write(fd, b"\0" * size)
                except OSError as exc:
                    assert exc.errno == errno.ENOSPC
                    break
    finally:
        os.close(fd)
    return filler


def test_a_full_disk_is_507_and_leaves_queue_store_and_registry_as_they_were(
        api_db_path: Path, small_disk: Path, fault_db: ErrorDatabase,
        monkeypatch: pytest.MonkeyPatch) -> None:
    from tomoscope.api import uploads as uploads_module

    settings = Settings(db_path=api_db_path, state_dir=small_disk / "state", job_queue_length=1)
    job = {"system": {"n_lgs": 4}, "asterisms_arcmin": [2.0]}
    data = csv_of(fault_db, 3)

    def listed(c: TestClient) -> set[str]:
        return {s["id"] for s in c.get(f"{API}/databases").json()}

    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        filler = fill(small_disk)
        for r in (c.post(f"{API}/jobs", json=job), upload(c, data)):
            assert r.status_code == 507, r.text
            assert "storage is full" in r.json()["detail"]
        assert listed(c) == {"default"}
        filler.unlink()
        # the refused job was neither kept nor queued: the queue of one takes it, and it runs
        r = c.post(f"{API}/jobs", json=job)
        assert r.status_code in (200, 202), r.text
        done = wait_job(c, r.json()["id"])
        assert done["status"] == "done", done
        # the disk fills between receiving an upload and storing its database
        read = uploads_module.read_profiles

        def read_then_fill(*args, **kwargs):  # type: ignore[no-untyped-def]
            out = read(*args, **kwargs)
            fill(small_disk)
            return out

        monkeypatch.setattr(uploads_module, "read_profiles", read_then_fill)
        r = upload(c, data)
        assert r.status_code == 507, r.text
        assert listed(c) == {"default", done["result_database"]}
        monkeypatch.undo()
        (small_disk / "filler").unlink()
        stored = [p.name for p in (small_disk / "state" / "uploads").iterdir() if p.is_file()]
        assert stored == []  # nothing half-written left
        r = upload(c, data)
        assert r.status_code == 201, r.text
        up = r.json()["id"]
    # everything stored is listed after a restart, before anyone asks for it by id
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        summaries = {s["id"]: s for s in c.get(f"{API}/databases").json()}
        assert set(summaries) == {"default", done["result_database"], up}
        assert summaries[up]["n_profiles"] == 3 and summaries[up]["source"] == "upload"
        assert summaries[up]["name"] == f"upload {up[7:15]}"
        assert c.get(f"{API}/databases/{up}").json() == summaries[up]
        assert c.post(f"{API}/tomography", json=TOMOGRAPHY_BODY).status_code == 200
