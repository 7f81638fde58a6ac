"""Latency of the REST API under concurrent clients on loopback, and the time of a job.

Starts ``tomoscope serve`` as a separate process on a free 127.0.0.1 port, then for a bounded
time per endpoint runs 20 concurrent clients (aiohttp) and prints the median and 99th
percentile latency, the request rate and the error count; finally submits a job recomputing the
served database for a new system (noise doubled) and times it from POST to "done".

Targets (issue 5): p99 < 100 ms for reads, < 50 ms for a single-profile POST /tomography,
no errors, and the job under 10 s end to end on the default database.

    python benchmarks/api.py [--db PATH] [--seconds 5] [--clients 20]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import aiohttp
import httpx

from common import free_port, machine, serve_command, wait_until_serving

API = "/api/v1"


async def hammer(base: str, method: str, path: str, json: object, clients: int,
                 seconds: float) -> dict[str, float]:
    """``clients`` closed-loop clients on one aiohttp session for ``seconds``.

    A latency is the time from sending a request to having read its whole body. Bodies are read
    as they come (gzip, when the server compresses), not decompressed: that is client work, and
    in Python it would cost more than the server's answer on the same two cores.
    """
    latencies: list[float] = []
    errors = 0
    stop = time.perf_counter() + seconds
    connector = aiohttp.TCPConnector(limit=clients)
    timeout = aiohttp.ClientTimeout(total=30)
    async with aiohttp.ClientSession(base, connector=connector, timeout=timeout,
                                     auto_decompress=False,
                                     headers={"Accept-Encoding": "gzip"}) as session:

        async def one() -> None:
            nonlocal errors
            while time.perf_counter() < stop:
                t0 = time.perf_counter()
                try:
                    async with session.request(method, path, json=json) as r:
                        await r.read()
                        failed = r.status >= 400
                except (TimeoutError, aiohttp.ClientError):
                    failed = True
                latencies.append(time.perf_counter() - t0)
                errors += failed

        await asyncio.gather(*(one() for _ in range(clients)))
    latencies.sort()
    n = len(latencies)
    return {
        "n": n,
        "median_ms": 1e3 * statistics.median(latencies),
        "p99_ms": 1e3 * latencies[min(n - 1, int(0.99 * n))],
        "rate": n / seconds,
        "errors": errors,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", type=Path, default=None, help="database (default: the shipped one)")
    ap.add_argument("--seconds", type=float, default=5.0, help="per endpoint")
    ap.add_argument("--clients", type=int, default=20)
    args = ap.parse_args()

    print(f"machine: {machine()}")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    state = Path(tempfile.mkdtemp(prefix="tomoscope-bench-"))
    port = free_port()
    t0 = time.perf_counter()
    proc = subprocess.Popen(serve_command(port, state, "error", args.db))
    base = f"http://127.0.0.1:{port}"
    wait_until_serving(base, proc)
    print(f"server up (database loaded) in {time.perf_counter() - t0:.2f} s")
    try:
        run_cases(base, args)
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def run_cases(base: str, args: argparse.Namespace) -> None:

    with httpx.Client(base_url=base, timeout=120) as c:
        table = c.get(f"{API}/databases/default/table").json()  # also warms the cache
        pid = table["ids"][len(table["ids"]) // 2]
        a = table["asterisms_arcmin"]
        print(f"database: {table['n_profiles']} profiles, asterisms {a} arcmin")
        c.get(f"{API}/databases/default/distribution")
        c.get(f"{API}/databases/default/median-profile")
    tomo_body = {"profile": {"heights_m": [0.0, 1000.0, 5000.0, 12000.0],
                             "cn2dh": [2e-13, 5e-14, 3e-14, 2e-14]}}
    cases = [
        ("read", "GET", f"{API}/health", None),
        ("read", "GET", f"{API}/databases", None),
        ("read", "GET", f"{API}/databases/default/table", None),
        ("read", "GET", f"{API}/databases/default/profiles?limit=50&r0_min=0.1", None),
        ("read", "GET", f"{API}/databases/default/profiles/{pid}", None),
        ("read", "GET", f"{API}/databases/default/comparisons", None),
        ("read", "GET", f"{API}/databases/default/distribution", None),
        ("tomo", "POST", f"{API}/tomography", tomo_body),
    ]
    print(f"\n{args.clients} concurrent clients, {args.seconds:g} s per endpoint (loopback)")
    print(f"{'endpoint':58s} {'n':>6s} {'median':>9s} {'p99':>9s} {'req/s':>8s} {'err':>4s}"
          "  target p99")
    for kind, method, path, body in cases:
        res = asyncio.run(hammer(base, method, path, body, args.clients, args.seconds))
        target = 100.0 if kind == "read" else 50.0
        ok = "ok" if res["p99_ms"] < target and res["errors"] == 0 else "MISSED"
        print(f"{method + ' ' + path:58s} {res['n']:6.0f} {res['median_ms']:7.1f}ms "
              f"{res['p99_ms']:7.1f}ms {res['rate']:8.1f} {res['errors']:4.0f}"
              f"  < {target:.0f} ms {ok}")

    with httpx.Client(base_url=base, timeout=600) as c:
        t0 = time.perf_counter()
        r = c.post(f"{API}/jobs", json={"system": {"noise_rad2": 2.0}})
        jid = r.json()["id"]
        while True:
            job = c.get(f"{API}/jobs/{jid}").json()
            if job["status"] in ("done", "failed", "cancelled"):
                break
            time.sleep(0.1)
        dt = time.perf_counter() - t0
    ok = "ok" if job["status"] == "done" and dt < 10 else "MISSED"
    print(f"\njob (noise 2 rad², {len(a)} asterisms, {table['n_profiles']} profiles): "
          f"{job['status']} in {dt:.2f} s end to end (target < 10 s) {ok}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
