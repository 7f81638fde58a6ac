"""Browser fixtures: a real ``tomoscope serve`` subprocess and Debian's Chromium through Playwright.

The server serves the small database of ``tests/conftest.py`` on a free loopback port, with its
own state directory (job results land there, not in the user's cache). Chromium is the system's
(``/usr/bin/chromium``, ``apt-get install chromium``); Playwright's own browser downloads are not
used.
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from browser_helpers import (
    CHROMIUM,
    CHROMIUM_ARGS,
    DECIMATED_POINTS,
    LAPTOP,
    LARGE_FROM,
    free_port,
    get_json,
    tomoscope_command,
)


def serve(db_path: Path, state: Path, env_extra: dict[str, str] | None = None) -> Iterator[str]:
    """``tomoscope serve --db <db_path>`` on a free port until the generator is closed."""
    port = free_port()
    log_path = state / "server.log"
    env = {**os.environ, "TOMOSCOPE_STATE_DIR": str(state), **(env_extra or {})}
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(
            [*tomoscope_command(), "serve", "--db", str(db_path), "--port", str(port),
             "--log-level", "warning"],
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"tomoscope serve exited with {proc.returncode}:\n"
                               + log_path.read_text(errors="replace")[-3000:])
        try:
            get_json(base + "/api/v1/health")
            break
        except OSError:
            if time.monotonic() > deadline:
                proc.kill()
                raise RuntimeError("tomoscope serve did not answer /api/v1/health in 90 s:\n"
                                   + log_path.read_text(errors="replace")[-3000:]) from None
            time.sleep(0.2)
    try:
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="session")
def server(small_db_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """Base URL of a running ``tomoscope serve --db <small db> --port <free port>``."""
    yield from serve(small_db_path, tmp_path_factory.mktemp("serve-state"))


@pytest.fixture(scope="session")
def large_server(small_db_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The small database served as a large one: the server's threshold lowered to
    :data:`LARGE_FROM` profiles, :data:`DECIMATED_POINTS` points sent."""
    yield from serve(small_db_path, tmp_path_factory.mktemp("serve-large-state"),
                     {"TOMOSCOPE_LARGE_DATABASE_PROFILES": str(LARGE_FROM),
                      "TOMOSCOPE_DECIMATED_POINTS": str(DECIMATED_POINTS)})


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: install Debian's Chromium "
                    "(apt-get install -y chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


class ConsoleLog:
    """Console messages and uncaught errors of one page."""

    def __init__(self) -> None:
        self.errors: list[str] = []
        self.messages: list[str] = []

    def on_console(self, msg) -> None:  # noqa: ANN001 - playwright ConsoleMessage
        self.messages.append(f"{msg.type}: {msg.text}")
        if msg.type == "error":
            self.errors.append(msg.text)

    def on_pageerror(self, err) -> None:  # noqa: ANN001
        self.errors.append(f"uncaught: {err}")


@pytest.fixture()
def page(browser, server: str) -> Iterator[object]:  # noqa: ANN001
    """A fresh page at laptop width; ``page.console`` holds its console errors."""
    context = browser.new_context(viewport=LAPTOP, accept_downloads=True)
    pg = context.new_page()
    log = ConsoleLog()
    pg.on("console", log.on_console)
    pg.on("pageerror", log.on_pageerror)
    pg.console = log  # type: ignore[attr-defined]
    pg.base = server  # type: ignore[attr-defined]
    pg.set_default_timeout(60_000)
    try:
        yield pg
    finally:
        context.close()


@pytest.fixture(scope="session")
def table(server: str) -> dict:
    """The default database's columnar table, as the API serves it."""
    return get_json(server + "/api/v1/databases/default/table")  # type: ignore[return-value]
