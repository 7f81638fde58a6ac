"""``pip install .`` gives a working ``tomoscope serve`` with the default database.

The wheel is built from this checkout as pip builds it (isolated build, setuptools from PyPI),
installed on its own into an empty folder, and run from another empty folder with only that
folder on the path before the environment's dependencies: the package must carry its dashboard,
its data and everything it reads at start, not find them in the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _get(url: str) -> tuple[int, bytes, dict[str, str]]:
    with urllib.request.urlopen(url, timeout=30) as r:
        return r.status, r.read(), dict(r.headers)


def test_the_installed_wheel_serves_the_dashboard_and_the_default_database(tmp_path: Path) -> None:
    # A copy of the checkout (its links into data/ and frontend/ kept as links): setuptools
    # writes build/ and *.egg-info/ into the tree it builds.
    source = tmp_path / "source"
    shutil.copytree(ROOT, source, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv", "artifacts", "build", "dist", "*.egg-info", "__pycache__", ".*_cache",
        ".hypothesis"))
    wheels = tmp_path / "wheels"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(wheels),
         str(source)], capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = wheels.glob("tomoscope-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ("tomoscope/data/default.npz", "tomoscope/data/eso35.json",
                   "tomoscope/frontend/index.html", "tomoscope/frontend/js/app.js",
                   "tomoscope/frontend/style.css", "tomoscope/py.typed",
                   "tomoscope/frontend/vendor/plotly-tomoscope.min.js"):
        assert needed in names, f"{needed} is not in {wheel.name}"
    assert not any(n.startswith(("tests/", "benchmarks/")) for n in names)

    site = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--quiet",
         "--target", str(site), str(wheel)], capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr[-3000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    env.pop("TOMOSCOPE_DB_PATH", None)
    where = subprocess.run([sys.executable, "-c", "import tomoscope; print(tomoscope.__file__)"],
                           cwd=elsewhere, env=env, capture_output=True, text=True, check=True)
    assert Path(where.stdout.strip()).is_relative_to(site), where.stdout

    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    log = tmp_path / "serve.log"
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-c", "import sys; from tomoscope.cli.main import main; "
             "sys.exit(main(sys.argv[1:]))", "serve", "--port", str(port), "--state-dir",
             str(tmp_path / "state")], cwd=elsewhere, env=env, stdout=out, stderr=out)
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                status, _, _ = _get(f"{base}/api/v1/health")
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    pytest.fail("the installed server did not start:\n" + log.read_text()[-3000:])
                time.sleep(0.2)
        assert status == 200
        status, page, headers = _get(f"{base}/")
        assert status == 200 and headers["content-type"].startswith("text/html")
        html = page.decode()
        assert "tomoscope" in html
        # plotly.js is the package's partial bundle, served by the installed package
        script = html.split('src="', 1)[1].split('"', 1)[0] if "plotly" in html else ""
        assert "plotly" in script and script.endswith("-tomoscope.min.js"), script
        status, js, _ = _get(base + script)
        assert status == 200 and js.startswith(b"/**\n* plotly.js v") and len(js) > 1_000_000
        status, body, _ = _get(f"{base}/api/v1/databases")
        default = next(d for d in json.loads(body) if d["id"] == "default")
        assert default["n_profiles"] == 10691
        status, body, _ = _get(f"{base}/api/v1/databases/default/comparisons")
        assert any(c["kind"] == "eso35" for c in json.loads(body))
    finally:
        proc.terminate()
        proc.wait(timeout=30)
