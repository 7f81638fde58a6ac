"""The main routes over a real uvicorn server on a loopback port (HTTP/1.1, real sockets)."""

from __future__ import annotations

import gzip
import subprocess
import sys
import time

import httpx
import numpy as np

API = "/api/v1"


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_health_and_databases(live):
    assert live.get(f"{API}/health").json()["status"] == "ok"
    dbs = live.get(f"{API}/databases").json()
    assert any(d["id"] == "default" for d in dbs)


def test_an_idle_connection_outlives_a_client_pools_expiry(live_server):
    """A connection left idle for longer than client pools keep theirs (httpx: 5 s, which is
    also uvicorn's own default) is still open: the server is never the side that closes a
    connection a client is about to reuse."""
    import socket

    request = b"GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"

    def answer(sock):
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = sock.recv(65536)
            assert chunk, "the server closed the connection"
            data += chunk
        head, _, body = data.partition(b"\r\n\r\n")
        length = int(next(ln.split(b":")[1] for ln in head.split(b"\r\n")
                          if ln.lower().startswith(b"content-length")))
        while len(body) < length:
            body += sock.recv(65536)
        return head.split(b"\r\n")[0]

    with socket.create_connection(("127.0.0.1", live_server.port), timeout=10) as sock:
        sock.sendall(request)
        assert answer(sock) == b"HTTP/1.1 200 OK"
        time.sleep(6.0)
        sock.sendall(request)
        assert answer(sock) == b"HTTP/1.1 200 OK"


def test_table_over_the_wire_is_gzip(live, api_db):
    r = live.get(f"{API}/databases/default/table", headers={"Accept-Encoding": "gzip"})
    assert r.status_code == 200 and r.headers["content-encoding"] == "gzip"
    assert r.json()["ids"] == api_db.profiles.ids.tolist()
    with httpx.stream("GET", f"{live.base_url}{API}/databases/default/table",
                      headers={"Accept-Encoding": "gzip"}) as raw:
        body = b"".join(raw.iter_raw())
    assert gzip.decompress(body).startswith(b"{")


def test_profile_detail_and_download(live, api_db):
    pid = api_db.profiles.ids[0]
    d = live.get(f"{API}/databases/default/profiles/{pid}").json()
    np.testing.assert_array_equal(d["cn2dh"], api_db.profiles.cn2dh[0])
    r = live.get(f"{API}/databases/default/profiles/{pid}/download", params={"format": "csv"})
    assert r.status_code == 200 and r.text.startswith("id,time,night,")


def test_dashboard_and_docs(live):
    r = live.get("/")
    assert r.status_code == 200 and "content-security-policy" in r.headers
    assert live.get("/docs").status_code == 200
    assert live.get("/openapi.json").json()["info"]["title"] == "tomoscope"


def test_job_and_its_events(live):
    r = live.post(f"{API}/jobs", json={"system": {"n_lgs": 4}, "asterisms": [2]})
    assert r.status_code in (200, 202)
    jid = r.json()["id"]
    with live.stream("GET", f"{API}/jobs/{jid}/events", timeout=300) as s:
        text = "".join(s.iter_text())
    assert text.rstrip().splitlines()[-1].startswith("data:")
    job = live.get(f"{API}/jobs/{jid}").json()
    assert job["status"] == "done"
    t = live.get(f"{API}/databases/{job['result_database']}/system").json()
    assert t["n_lgs"] == 4


def test_tomography(live):
    body = {"profile": {"heights_m": [0.0, 8000.0], "cn2dh": [2e-13, 1e-13]}}
    r = live.post(f"{API}/tomography", json=body)
    assert r.status_code == 200 and r.json()["tomo_nm"] > 0
    assert live.post(f"{API}/tomography", json={"profile": {}}).status_code == 422


def test_tomoscope_serve_command(api_db_path, tmp_path):
    """``tomoscope serve --db ... --port ...`` as a subprocess answers on loopback."""
    port = free_port()
    cmd = [sys.executable, "-c", "import sys; from tomoscope.cli.main import main; "
           "sys.exit(main(sys.argv[1:]))", "serve", "--db", str(api_db_path), "--port",
           str(port), "--state-dir", str(tmp_path), "--log-level", "warning"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                r = httpx.get(f"http://127.0.0.1:{port}{API}/health", timeout=2)
                break
            except httpx.TransportError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError(proc.stderr.read().decode()) from None
                time.sleep(0.2)
        assert r.json()["status"] == "ok"
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_serve_rejects_a_missing_database(tmp_path):
    cmd = [sys.executable, "-c", "import sys; from tomoscope.cli.main import main; "
           "sys.exit(main(sys.argv[1:]))", "serve", "--db", str(tmp_path / "none.npz")]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "none.npz" in p.stderr and len(p.stderr.strip().splitlines()) == 1
