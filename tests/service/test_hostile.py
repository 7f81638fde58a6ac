"""The hostile-input corpus against a real server (``tomoscope serve`` as a subprocess, on the
shipped default database) and the command line: never a 5xx, never a traceback, every request
within its time limit, the server's memory under its ceiling afterwards; and the command and
the API, held to the same limits, give the same decision, name the same field and answer the
same numbers."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from tests.service.corpus import TOMOGRAPHY, encode

from tomoscope.cli.main import main
from tomoscope.service.errors import dotted
from tomoscope.service.limits import DEFAULT_LIMITS

API = "/api/v1"
CEILING = DEFAULT_LIMITS.memory_ceiling_bytes
TIME_LIMIT_S = DEFAULT_LIMITS.max_request_seconds
"""The configured limit of a request's engine work: no answer may take longer."""


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Served:
    def __init__(self, proc: subprocess.Popen[bytes], url: str) -> None:
        self.proc = proc
        self.url = url

    def status(self, key: str) -> int:
        """A memory figure of the server process from /proc (VmRSS, VmHWM) in bytes."""
        for line in Path(f"/proc/{self.proc.pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
        raise AssertionError(f"{key} not in /proc/{self.proc.pid}/status")


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    port = free_port()
    env = {**os.environ, "TOMOSCOPE_STATE_DIR": str(tmp_path_factory.mktemp("hostile-state"))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tomoscope.cli.main", "serve", "--port", str(port),
         "--log-level", "warning"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 180
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"tomoscope serve exited: {proc.stderr.read().decode()[-2000:]}")
        try:
            if httpx.get(f"{url}{API}/health", timeout=5).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError("tomoscope serve did not start")
        time.sleep(0.2)
    yield Served(proc, url)
    proc.terminate()
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    # the server's log holds no traceback either (a 500 would have logged one)
    assert b"Traceback" not in err, err.decode()[-3000:]


class CliRun:
    def __init__(self, returncode: int, stdout: str, stderr: bytes) -> None:
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


WEB_LIMITS = ["--max-memory", str(DEFAULT_LIMITS.max_request_bytes),
              "--max-seconds", str(TIME_LIMIT_S),
              "--max-requests", str(DEFAULT_LIMITS.max_profiles_per_request)]
"""The web server's limits given to the command (its own are the machine's), so that the two
are held to the same ones."""


def cli(body: Any, tmp: Path) -> CliRun:
    """``tomoscope tomo FILE`` with the web's limits, in this process (the corpus is long: a
    process per case would take minutes on a loaded machine; tests/cli runs the command as a
    subprocess). An escaping
    exception is a traceback the user would have seen: it is reported, not raised."""
    req = tmp / "request.json"
    req.write_bytes(encode(body))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(["tomo", str(req), *WEB_LIMITS])
        except BaseException:  # noqa: BLE001 - the test reports it
            code = 1
            err.write("Traceback " + traceback.format_exc())
    return CliRun(code, out.getvalue(), err.getvalue().encode("utf-8", "backslashreplace"))


def post(url: str, path: str, body: Any) -> tuple[httpx.Response, float]:
    t0 = time.monotonic()
    r = httpx.post(f"{url}{API}{path}", content=encode(body),
                   headers={"content-type": "application/json"}, timeout=120)
    return r, time.monotonic() - t0


def test_tomography_corpus_api_and_cli_agree(served: Served, tmp_path: Path) -> None:
    names = [c[0] for c in TOMOGRAPHY]
    cli_runs = [cli(c[1], tmp_path) for c in TOMOGRAPHY]
    problems: list[str] = []
    for (name, body, expected), run in zip(TOMOGRAPHY, cli_runs, strict=True):
        r, elapsed = post(served.url, "/tomography", body)
        err = run.stderr.decode("utf-8", "replace")
        if r.status_code >= 500:
            problems.append(f"{name}: HTTP {r.status_code} {r.text[:200]}")
            continue
        if elapsed > TIME_LIMIT_S:
            problems.append(f"{name}: answered after {elapsed:.1f} s")
        if "Traceback" in err or run.returncode not in (0, 2):
            problems.append(f"{name}: CLI exit {run.returncode}: {err[-500:]}")
            continue
        if expected is None:
            if r.status_code != 200 or run.returncode != 0:
                problems.append(f"{name}: expected an answer, got HTTP {r.status_code} "
                                f"{r.text[:300]} / CLI {run.returncode} {err.strip()}")
                continue
            api, out = r.json(), json.loads(run.stdout)
            api_l = api if isinstance(api, list) else [api]
            out_l = out if isinstance(out, list) else [out]
            assert isinstance(api, list) == isinstance(out, list), name
            for a, c in zip(api_l, out_l, strict=True):
                for key in ("tomo_nm", "tomography_nm", "noise_nm", "r0_m", "theta0_arcsec"):
                    if not math.isclose(a[key], c[key], rel_tol=1e-12):
                        problems.append(f"{name}: {key} API {a[key]!r} CLI {c[key]!r}")
                assert a["warnings"] == c["warnings"], name
            continue
        want = ["body", *expected]
        if r.status_code != 422 or run.returncode != 2:
            problems.append(f"{name}: expected a refusal of {want}, got HTTP {r.status_code} "
                            f"{r.text[:200]} / CLI {run.returncode}")
            continue
        detail = r.json()["detail"]
        if detail[0]["loc"] != want:
            problems.append(f"{name}: API names {detail[0]['loc']}, expected {want}")
        lines = err.strip().splitlines()
        field = dotted(tuple(detail[0]["loc"][1:]))
        if len(lines) != 1 or not lines[0].startswith(f"tomoscope tomo: error: {field}: "):
            problems.append(f"{name}: CLI said {err.strip()[:300]!r}, expected the field {field}")
    assert not problems, "\n".join(problems)
    assert len(names) == len(set(names))
    # the layer above the LGS is answered, and the answer says what the model did with it
    body = next(c[1] for c in TOMOGRAPHY if c[0].startswith("layer above the LGS"))
    ans = httpx.post(f"{served.url}{API}/tomography", json=body, timeout=60).json()
    assert ans["warnings"] and "above the LGS" in ans["warnings"][0]
    assert "33.3 %" in ans["warnings"][0]  # 1e-13 of the 3e-13 m^(1/3)


OTHERS: list[tuple[str, str, Any, tuple[Any, ...]]] = [
    # (name, path, body, loc) on the shipped default database
    ("select weights all zero", "/databases/default/select",
     {"weights": {"error": 0, "r0": 0, "theta0": 0}}, ("body", "weights")),
    ("select NaN percentile", "/databases/default/select", b'{"error_pct": NaN}',
     ("body", "error_pct")),
    ("select 1e309", "/databases/default/select", b'{"r0_pct": 1e309}', ("body", "r0_pct")),
    ("select n as a string", "/databases/default/select", {"n": "3"}, ("body", "n")),
    ("select joint as 1", "/databases/default/select", {"joint": 1}, ("body", "joint")),
    ("select surrogate weight key", "/databases/default/select",
     {"weights": {"\ud800": 1}}, ("body", "weights", "\\ud800")),
    ("select unbuilt asterism", "/databases/default/select", {"asterisms_arcmin": [3.3]},
     ("body", "asterisms_arcmin", 0)),
    # the nested body stays under the 64 KiB JSON cap, so it reaches the depth check
    ("select nested", "/databases/default/select", b"[" * 60_000, ("body",)),
    ("job outer scale 1e300", "/jobs", {"system": {"outer_scale_m": 1e300}},
     ("body", "system", "outer_scale_m")),
    ("job wavelength 1e-300", "/jobs", {"system": {"wavelength_m": 1e-300}},
     ("body", "system", "wavelength_m")),
    ("job asterisms booleans", "/jobs", {"asterisms_arcmin": [True, False]},
     ("body", "asterisms_arcmin", 0)),
    ("job NaN", "/jobs", b'{"system": {"noise_rad2": NaN}}', ("body", "system", "noise_rad2")),
    ("job n_lgs string", "/jobs", {"system": {"n_lgs": "6"}}, ("body", "system", "n_lgs")),
    ("job pitch 1e-4", "/jobs", {"system": {"dm_pitch_m": 1e-4}},
     ("body", "system", "dm_pitch_m")),
    ("job LGS 1 mm over the top bin", "/jobs", {"system": {"lgs_altitude_m": 24_750.001}},
     ("body", "system", "lgs_altitude_m")),
    ("job unknown database", "/jobs", {"database": "nope"}, ("body", "database")),
    ("job surrogate database", "/jobs", {"database": "\ud800"}, ("body", "database")),
    ("job latin-1", "/jobs", '{"database": "é"}'.encode("latin-1"), ("body",)),
]

GETS: list[tuple[str, str, tuple[Any, ...] | None]] = [
    ("compression 10' sample 1000, 12 N",
     "/databases/default/compression?asterism=10&sample=1000"
     "&n_layers=1,2,3,4,5,6,8,10,12,16,24,32",
     ("query", "sample")),
    ("compression NaN", "/databases/default/compression?asterism=nan", ("query", "asterism")),
    ("compression 1e309", "/databases/default/compression?asterism=1e309",
     ("query", "asterism")),
    ("compression 1'", "/databases/default/compression?asterism=1&sample=20", None),
    ("averaging NaN", "/databases/default/averaging?asterism=nan", ("query", "asterism")),
    ("averaging", "/databases/default/averaging?asterism=1&n=20", None),
    ("distribution inf", "/databases/default/distribution?asterism=inf", ("query", "asterism")),
    ("density surrogate", "/databases/default/density?asterism=1&x=%ED%A0%80", ("query", "x")),
]


def test_other_bodies_and_studies(served: Served) -> None:
    problems = []
    for name, path, body, loc in OTHERS:
        r, elapsed = post(served.url, path, body)
        if r.status_code != 422 or r.json()["detail"][0]["loc"] != list(loc):
            problems.append(f"{name}: HTTP {r.status_code} {r.text[:300]}, expected {loc}")
        if elapsed > TIME_LIMIT_S:
            problems.append(f"{name}: answered after {elapsed:.1f} s")
    for name, path, loc in GETS:
        t0 = time.monotonic()
        r = httpx.get(f"{served.url}{API}{path}", timeout=120)
        elapsed = time.monotonic() - t0
        if r.status_code >= 500:
            problems.append(f"{name}: HTTP {r.status_code} {r.text[:200]}")
        elif loc is None and r.status_code != 200:
            problems.append(f"{name}: HTTP {r.status_code} {r.text[:300]}")
        elif loc is not None and (r.status_code != 422
                                  or r.json()["detail"][0]["loc"] != list(loc)):
            problems.append(f"{name}: HTTP {r.status_code} {r.text[:300]}, expected {loc}")
        if elapsed > TIME_LIMIT_S:
            problems.append(f"{name}: answered after {elapsed:.1f} s")
    assert not problems, "\n".join(problems)


def test_the_server_stayed_under_its_memory_ceiling(served: Served) -> None:
    """After the corpus (run first in this module), resident memory and its peak."""
    assert httpx.get(f"{served.url}{API}/health", timeout=30).status_code == 200
    rss, peak = served.status("VmRSS"), served.status("VmHWM")
    print(f"server RSS {rss / 2**20:.0f} MiB, peak {peak / 2**20:.0f} MiB, "
          f"ceiling {CEILING / 2**20:.0f} MiB")
    assert rss < CEILING
    assert peak < CEILING
