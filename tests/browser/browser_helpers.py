"""Helpers shared by the browser tests and their fixtures."""

from __future__ import annotations

import json
import shutil
import socket
import sys
import urllib.request
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
SCREENSHOTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"
READY = "body[data-ready='true']"
LAPTOP = {"width": 1440, "height": 900}


LARGE_FROM = 50
"""The ``large_server`` fixture's threshold of a large database (profiles)."""
DECIMATED_POINTS = 40
"""The points it sends of a large database."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def tomoscope_command() -> list[str]:
    """The ``tomoscope`` console script (PATH, else beside this interpreter), else the module."""
    found = shutil.which("tomoscope")
    if found:
        return [found]
    script = Path(sys.executable).with_name("tomoscope")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "tomoscope.cli.main"]


def get_json(url: str) -> object:
    with urllib.request.urlopen(url, timeout=30) as resp:
        return json.loads(resp.read())


def post_json(url: str, body: object) -> dict:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=60) as resp:
        return json.loads(resp.read())  # type: ignore[no-any-return]



def screenshot(pg, name: str) -> Path:  # noqa: ANN001
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    pg.screenshot(path=str(path), full_page=True)
    return path
