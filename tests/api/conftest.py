"""Fixtures of the API tests: a small database built through the real build code, an app over it
in process, and the same app behind a real uvicorn server on a free loopback port."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient

from tomoscope.api.app import create_app, server_config
from tomoscope.api.settings import Settings


@pytest.fixture(scope="session")
def api_db_path(small_db_path: Path) -> Path:
    """The shared ``small_db_path`` of tests/conftest.py."""
    return Path(small_db_path)


@pytest.fixture(scope="session")
def api_db(api_db_path: Path):  # type: ignore[no-untyped-def]
    from tomoscope.database.store import load_database

    return load_database(api_db_path)


IN_PROCESS_CEILING = 12 * 1024**3
"""Memory ceiling of the apps these fixtures make. They live in the test process, whose resident
set also holds every earlier test's data: a server's own 2 GiB would measure the test run, not
the app. Tests of the ceiling pass theirs."""


def make_settings(db_path: Path, state_dir: Path, **kw: object) -> Settings:
    kw.setdefault("memory_ceiling_bytes", IN_PROCESS_CEILING)
    return Settings(db_path=db_path, state_dir=state_dir, **kw)  # type: ignore[arg-type]


@pytest.fixture
def settings_for(api_db_path: Path, tmp_path: Path):  # type: ignore[no-untyped-def]
    """Settings over the test database with a fresh state folder, and overrides."""

    def make(sub: str = "state", **kw: object) -> Settings:
        return make_settings(api_db_path, tmp_path / sub, **kw)

    return make


@pytest.fixture
def settings(api_db_path: Path, tmp_path: Path) -> Settings:
    return make_settings(api_db_path, tmp_path / "state")


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        yield c


@pytest.fixture(scope="session")
def session_client(
    api_db_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[TestClient]:
    """One app for the read-only tests (and the fuzzing), built once."""
    s = make_settings(api_db_path, tmp_path_factory.mktemp("state"))
    with TestClient(create_app(s), raise_server_exceptions=False) as c:
        yield c


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class LiveServer:
    """uvicorn serving an app in a thread on 127.0.0.1, stopped at teardown."""

    def __init__(self, settings: Settings) -> None:
        self.port = free_port()
        settings = settings.model_copy(update={"host": "127.0.0.1", "port": self.port})
        # the configuration `tomoscope serve` runs with
        self.server = uvicorn.Server(server_config(create_app(settings), settings, "warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> LiveServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


@pytest.fixture(scope="session")
def live_server(
    api_db_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[LiveServer]:
    s = make_settings(api_db_path, tmp_path_factory.mktemp("live-state"))
    with LiveServer(s) as server:
        yield server


@pytest.fixture
def live(live_server: LiveServer) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=live_server.url, timeout=30) as c:
        yield c
