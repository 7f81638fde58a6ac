"""The HTTP edge against a real uvicorn server (the configuration of ``tomoscope serve``) on
loopback: a bounded request head (431), deadlines for it and for the body (idle, slow and stalled
sockets closed), a bound
on open connections, HEAD wherever GET is, a correct ``Allow`` on 405, a duplicate Host refused,
a client gone in the middle of its body logged as one line. After each case the server answers
``POST /tomography``; nothing is logged as a traceback."""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from collections.abc import Iterator

import httpx
import pytest
from tests.api.served import Served

from tomoscope.api.app import create_app
from tomoscope.api.settings import Settings

API = "/api/v1"
HEAD_TIMEOUT_S = 1.0
BODY_TIMEOUT_S = 1.0
MAX_CONNECTIONS = 32
TOMOGRAPHY = {"profile": {"heights_m": [0.0, 8000.0], "cn2dh": [2e-13, 1e-13]}}


@pytest.fixture(scope="module")
def edge(api_db_path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    settings = Settings(db_path=api_db_path, state_dir=tmp_path_factory.mktemp("edge"),
                        head_timeout_s=HEAD_TIMEOUT_S, body_timeout_s=BODY_TIMEOUT_S,
                        max_connections=MAX_CONNECTIONS)
    with Served(create_app(settings)) as served:
        # the engine's kernels compile in the background at start (holding the interpreter
        # for a while): the timings below are of the edge, after that
        deadline = time.monotonic() + 300
        with served.client() as c:
            while not c.get(f"{API}/health").json().get("warm"):
                assert time.monotonic() < deadline, "the engine did not warm up"
                time.sleep(0.5)
        yield served


@pytest.fixture
def alive(edge: Served, caplog: pytest.LogCaptureFixture) -> Iterator[Served]:
    """The server; afterwards it must answer POST /tomography with 200 and have logged no
    traceback."""
    caplog.set_level(logging.INFO)
    yield edge
    with edge.client() as c:
        r = c.post(f"{API}/tomography", json=TOMOGRAPHY)
    assert r.status_code == 200, r.text
    for rec in caplog.records:
        assert rec.exc_info is None and "Traceback" not in rec.getMessage(), rec.getMessage()


def connect(served: Served) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", served.port), timeout=10)
    return s


def read_all(s: socket.socket, timeout: float = 10.0) -> bytes:
    s.settimeout(timeout)
    out = b""
    while True:
        try:
            chunk = s.recv(65536)
        except (ConnectionResetError, TimeoutError):
            break
        if not chunk:
            break
        out += chunk
    return out


def test_a_head_over_the_bound_is_431_at_once(alive: Served) -> None:
    with connect(alive) as s:
        t0 = time.monotonic()
        s.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: "
                  + b"a" * 100_000 + b"\r\n\r\n")
        answer = read_all(s)
        elapsed = time.monotonic() - t0
    assert answer.startswith(b"HTTP/1.1 431 "), answer[:200]
    assert elapsed < 1.0


def test_a_socket_sending_nothing_or_half_a_head_is_closed(alive: Served) -> None:
    with connect(alive) as idle, connect(alive) as slow:
        slow.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: 127.")
        t0 = time.monotonic()
        assert read_all(idle) == b""  # closed without a word: nothing was asked
        answer = read_all(slow)
        elapsed = time.monotonic() - t0
    assert answer.startswith(b"HTTP/1.1 408 "), answer[:200]
    assert elapsed < HEAD_TIMEOUT_S + 1.0


def test_a_body_stalled_or_trickled_is_cut_off_while_health_answers(alive: Served) -> None:
    """One client sends a head and part of its body, then nothing; another sends its body a
    byte every 0.1 s. Both are answered 408 and closed about BODY_TIMEOUT_S after their head,
    and /health answers promptly throughout."""
    head = (b"POST " + API.encode() + b"/tomography HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n")
    stop = threading.Event()
    answers: dict[str, bytes] = {}

    def trickle(s: socket.socket) -> None:
        try:
            while not stop.wait(0.1):
                s.sendall(b" ")
        except OSError:  # closed by the server: the deadline
            pass

    with connect(alive) as stalled, connect(alive) as slow:
        stalled.sendall(head + b'{"profile": ')
        slow.sendall(head)
        t0 = time.monotonic()
        writer = threading.Thread(target=trickle, args=(slow,))
        writer.start()
        readers = [threading.Thread(target=lambda k=k, s=s: answers.__setitem__(k, read_all(s)))
                   for k, s in (("stalled", stalled), ("slow", slow))]
        for r in readers:
            r.start()
        slowest_health = 0.0
        with httpx.Client(base_url=alive.url, timeout=30) as c:
            while any(r.is_alive() for r in readers) and time.monotonic() - t0 < 10:
                t1 = time.monotonic()
                assert c.get(f"{API}/health").status_code == 200
                slowest_health = max(slowest_health, time.monotonic() - t1)
                time.sleep(0.05)
        for r in readers:
            r.join()
        elapsed = time.monotonic() - t0
        stop.set()
        writer.join()
    for k in ("stalled", "slow"):
        assert answers[k].startswith(b"HTTP/1.1 408 "), (k, answers[k][:200])
        assert b"body" in answers[k]
    assert BODY_TIMEOUT_S - 0.1 < elapsed < BODY_TIMEOUT_S + 1.5, elapsed
    assert slowest_health < 0.5, slowest_health


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc")
def test_many_idle_sockets_do_not_take_the_descriptors(alive: Served) -> None:
    n = 4 * MAX_CONNECTIONS
    base = _fds()
    socks = [connect(alive) for _ in range(n)]
    try:
        time.sleep(0.3)
        # the server runs in this process: what it holds is what is open beyond our sockets
        held = _fds() - base - n
        assert held <= MAX_CONNECTIONS + 2, held
        t0 = time.monotonic()
        with alive.client() as c:
            assert c.get(f"{API}/health").status_code == 200
        assert time.monotonic() - t0 < 1.0
    finally:
        for s in socks:
            s.close()


def test_head_wherever_get_is_and_the_allow_of_405(alive: Served) -> None:
    with alive.client() as c:
        for path in (f"{API}/health", f"{API}/databases", f"{API}/databases/default", "/"):
            get, head = c.get(path), c.head(path)
            assert head.status_code == get.status_code == 200, path
            assert head.content == b""
            assert head.headers.get("content-type") == get.headers.get("content-type"), path
        for method, path, allow in (("PUT", f"{API}/tomography", "POST"),
                                    ("DELETE", f"{API}/health", "GET, HEAD"),
                                    ("POST", f"{API}/databases/default", "GET, HEAD")):
            r = c.request(method, path)
            assert r.status_code == 405 and r.headers["allow"] == allow, (method, path)


def test_two_host_headers_are_refused(alive: Served) -> None:
    with connect(alive) as s:
        s.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\nHost: evil.example\r\n"
                  b"Connection: close\r\n\r\n")
        answer = read_all(s)
    # refused by h11 itself (the application's Host check refuses it too, behind another
    # server)
    assert answer.startswith(b"HTTP/1.1 400 "), answer[:200]


@pytest.mark.parametrize("path, content_type", [
    ("/tomography", b"application/json"),
    ("/uploads", b"multipart/form-data; boundary=xyz"),
])
def test_a_client_gone_mid_body_is_one_line(alive: Served, caplog: pytest.LogCaptureFixture,
                                            path: str, content_type: bytes) -> None:
    with connect(alive) as s:
        s.sendall(b"POST " + API.encode() + path.encode() + b" HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                  b"Content-Type: " + content_type + b"\r\nContent-Length: 100000\r\n\r\n"
                  + b"--xyz\r\n" + b"x" * 100)
        time.sleep(0.2)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        said = [r for r in caplog.records if "disconnected" in r.getMessage()]
        if said:
            break
        time.sleep(0.05)
    assert len(said) == 1, [r.getMessage() for r in caplog.records]
    assert not [r for r in caplog.records if "unhandled" in r.getMessage()]
    with httpx.Client(base_url=alive.url, timeout=30) as c:
        assert c.get(f"{API}/health").status_code == 200
