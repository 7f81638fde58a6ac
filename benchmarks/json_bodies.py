"""Does a large JSON body hold up the other requests? ``/health`` latency while four 7.5 MB
JSON bodies are sent to ``POST /databases/default/select`` at once, before and after.

Two servers run as separate processes on free loopback ports, over the shipped database:

- **before**: the app with the two measures switched off, as the code was before them: no
  per-route bound on JSON bodies (``max_json_body_bytes`` set to ``max_body_bytes``) and
  FastAPI's own 422 handler, which encodes every rejected value back into the answer on the
  event loop;
- **after**: the app as shipped: ``/select`` takes at most ``max_json_body_bytes`` (64 KiB,
  413 before the body is read) and 422 bodies are built off the event loop.

For each: the idle ``/health`` latency (median of 50), then four clients each post a 7.5 MB body
(1.5 million asterisms) while one client asks ``/health`` every 20 ms; printed are the median
and the largest ``/health`` latency while the bodies are in flight, and how long the four took.
A second round does the same with 4 MB bodies to ``POST /tomography``, the one route that takes
bodies that large (600 000 numbers and one unknown field: 422), to show what remains there:
decoding and validating the body on the event loop.

    python benchmarks/json_bodies.py [--bodies 4]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import httpx

from common import free_port, machine

API = "/api/v1"
SERVER = """
import sys
import uvicorn
from fastapi.exception_handlers import request_validation_exception_handler
from fastapi.exceptions import RequestValidationError
from tomoscope.api.app import create_app, server_config
from tomoscope.api.settings import Settings

mode, port, state = sys.argv[1], int(sys.argv[2]), sys.argv[3]
kw = {"max_json_body_bytes": 16 * 1024 * 1024} if mode == "before" else {}
settings = Settings(port=port, state_dir=state, **kw)
app = create_app(settings)
if mode == "before":
    app.exception_handlers[RequestValidationError] = request_validation_exception_handler
uvicorn.Server(server_config(app, settings, "warning")).run()
"""


def start(mode: str, state: str) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-c", SERVER, mode, str(port), state])
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while True:
        try:
            if httpx.get(base + f"{API}/health", timeout=2).status_code == 200:
                return proc, base
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"the {mode} server did not start")
        time.sleep(0.2)


def health_ms(client: httpx.Client) -> float:
    t0 = time.perf_counter()
    r = client.get(f"{API}/health")
    r.raise_for_status()
    return 1e3 * (time.perf_counter() - t0)


def during(base: str, path: str, body: bytes, n_bodies: int) -> dict[str, float]:
    """/health latencies while ``n_bodies`` clients post ``body`` to ``path`` at once."""
    with httpx.Client(base_url=base, timeout=120) as c:
        idle = statistics.median(health_ms(c) for _ in range(50))
    codes: list[int] = []
    done = threading.Event()
    started = threading.Barrier(n_bodies + 1)

    def post() -> None:
        with httpx.Client(base_url=base, timeout=300) as c:
            started.wait()
            codes.append(c.post(path, content=body,
                                headers={"Content-Type": "application/json"}).status_code)

    posters = [threading.Thread(target=post) for _ in range(n_bodies)]
    for t in posters:
        t.start()
    lat: list[float] = []
    with httpx.Client(base_url=base, timeout=300) as c:
        health_ms(c)  # the connection is open before the bodies go
        started.wait()
        t0 = time.perf_counter()

        def watch() -> None:
            for t in posters:
                t.join()
            done.set()

        threading.Thread(target=watch, daemon=True).start()
        while not done.is_set():
            lat.append(health_ms(c))
            time.sleep(0.02)
        elapsed = time.perf_counter() - t0
    return {"idle_ms": idle, "median_ms": statistics.median(lat), "max_ms": max(lat),
            "n_health": len(lat), "bodies_s": elapsed, "codes": sorted(set(codes))}  # type: ignore[dict-item]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bodies", type=int, default=4, help="large bodies sent at once")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    select = json.dumps({"asterisms_arcmin": [1.0] * 1_500_000}).encode()
    # valid numbers, one unknown field: one error, but FastAPI's own handler echoes the body
    tomo = json.dumps({"profile": {"heights_m": [1000.5] * 600_000, "cn2dh": [1e-13]},
                       "unknown": 1}).encode()
    cases = [("select", f"{API}/databases/default/select", select),
             ("tomography", f"{API}/tomography", tomo)]
    results: dict[tuple[str, str], dict[str, float]] = {}
    for mode in ("before", "after"):
        with tempfile.TemporaryDirectory() as state:
            proc, base = start(mode, state)
            try:
                for name, path, body in cases:
                    r = during(base, path, body, args.bodies)
                    results[(mode, name)] = r
                    print(f"{mode:6s} {args.bodies} x {len(body) / 1e6:.1f} MB to {path}: "
                          f"answers {r['codes']} in {r['bodies_s']:.2f} s; /health idle "
                          f"{r['idle_ms']:.1f} ms, meanwhile median {r['median_ms']:.1f} ms, "
                          f"max {r['max_ms']:.0f} ms ({r['n_health']} requests)", flush=True)
            finally:
                proc.terminate()
                proc.wait(timeout=30)
    for name, _, _ in cases:
        b, a = results[("before", name)], results[("after", name)]
        print(f"{name}: largest /health latency during the bodies, before / after = "
              f"{b['max_ms']:.0f} / {a['max_ms']:.0f} ms = {b['max_ms'] / a['max_ms']:.1f}x")


if __name__ == "__main__":
    main()
