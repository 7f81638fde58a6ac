"""Bounded load test of ``tomoscope serve`` on loopback: mixed reads, tomography and a running job.

Starts the server as its own process on a free 127.0.0.1 port (the shipped database, or
``--database PATH``) with a fresh state folder, then for ``--seconds`` runs ``--clients``
concurrent clients (asyncio + httpx), each looping over a weighted mix of

- reads: ``GET /databases/default/table`` (gzip), ``GET .../profiles/{id}`` (a random profile),
  ``GET .../distribution`` and ``POST .../select`` (random percentiles);
- ``POST /tomography`` for one 4-layer profile;

while one job (the database for another noise level) is kept running: when one finishes the
next is submitted. Every ``--burst-every`` seconds ``--burst-size`` extra tomography requests
are sent at once, more than the engine pool takes (2 threads + 32 waiting by default): the ones
refused with 429/503 *and* a ``Retry-After`` header are correct back-pressure, counted apart.
Anything else that is not a 2xx is an error; a read answered 429/503 is an error too (reads
must never wait for the engine).

Printed: the machine (CPU count, load average before and after), per route the requests, the
successful ones, back-pressure and errors by status, p50/p99/max latency of the successful
ones and the rate; the server's resident memory sampled every second (first, last, max and the
change over the second half, so "memory flat" can be seen) and the jobs run. Exit status 1 if
there was any error.

    python benchmarks/load.py [--database PATH] [--clients 50] [--seconds 60]
                              [--burst-size 64] [--burst-every 15]

Bodies are read as raw bytes (no gzip decoding or JSON parsing on the client side) so the
client process spends little CPU; on a 2-core machine it still competes with the server.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from common import free_port, machine, process_memory_bytes, serve_command, wait_until_serving

API = "/api/v1"
READS = ("table", "profile", "distribution", "select")
# Share of each route in a client's loop (the dashboard's reads dominate real traffic).
MIX = {"table": 0.15, "profile": 0.30, "distribution": 0.15, "select": 0.15, "tomography": 0.25}
TOMO_BODY = {"profile": {"heights_m": [0.0, 1000.0, 5000.0, 12000.0],
                         "cn2dh": [2e-13, 5e-14, 3e-14, 2e-14]}}
BACK_PRESSURE = (429, 503)


def rss_bytes(pid: int) -> int | None:
    """Resident set size of a process (psutil if installed, else /proc/PID/status)."""
    try:
        import psutil
    except ImportError:
        return process_memory_bytes(pid, "VmRSS")
    try:
        return int(psutil.Process(pid).memory_info().rss)
    except psutil.Error:
        return None


@dataclass
class Stats:
    """Outcomes per route: latencies of the successful answers, other answers by status."""

    ok_latency_s: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    statuses: dict[str, Counter[str]] = field(default_factory=lambda: defaultdict(Counter))
    back_pressure: Counter[str] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)

    def record(self, route: str, status: int | str, latency_s: float,
               retry_after: str | None) -> None:
        self.statuses[route][str(status)] += 1
        if isinstance(status, int) and 200 <= status < 300:
            self.ok_latency_s[route].append(latency_s)
        elif (route.startswith("tomography") and status in BACK_PRESSURE
              and retry_after is not None):
            self.back_pressure[route] += 1
        else:
            self.errors[route] += 1


async def request(client: httpx.AsyncClient, stats: Stats, route: str, method: str, url: str,
                  json: Any = None) -> int | str:
    t0 = time.perf_counter()
    retry_after = None
    try:
        async with client.stream(method, url, json=json) as r:
            async for _ in r.aiter_raw():
                pass
            status: int | str = r.status_code
            retry_after = r.headers.get("retry-after")
    except httpx.TimeoutException:
        status = "timeout"
    except httpx.HTTPError as exc:
        status = type(exc).__name__
    stats.record(route, status, time.perf_counter() - t0, retry_after)
    return status


async def client_loop(client: httpx.AsyncClient, stats: Stats, ids: list[str], stop: float,
                      rng: random.Random) -> None:
    routes, weights = list(MIX), list(MIX.values())
    base = f"{API}/databases/default"
    while time.perf_counter() < stop:
        route = rng.choices(routes, weights)[0]
        if route == "table":
            await request(client, stats, route, "GET", f"{base}/table")
        elif route == "profile":
            await request(client, stats, route, "GET", f"{base}/profiles/{rng.choice(ids)}")
        elif route == "distribution":
            await request(client, stats, route, "GET", f"{base}/distribution")
        elif route == "select":
            body = {"error_pct": rng.uniform(5, 95), "r0_pct": rng.uniform(5, 95),
                    "theta0_pct": rng.uniform(5, 95), "n": 5}
            await request(client, stats, route, "POST", f"{base}/select", body)
        else:
            await request(client, stats, route, "POST", f"{API}/tomography", TOMO_BODY)


async def bursts(client: httpx.AsyncClient, stats: Stats, stop: float, size: int,
                 every: float) -> int:
    """``size`` tomography requests at once every ``every`` seconds; returns the bursts sent."""
    n = 0
    await asyncio.sleep(min(every / 2, max(0.0, stop - time.perf_counter())))
    while time.perf_counter() < stop:
        await asyncio.gather(*(request(client, stats, "tomography (burst)", "POST",
                                       f"{API}/tomography", TOMO_BODY) for _ in range(size)))
        n += 1
        await asyncio.sleep(max(0.0, min(every, stop - time.perf_counter())))
    return n


async def keep_a_job_running(client: httpx.AsyncClient, stats: Stats,
                             stop: float) -> dict[str, Any]:
    """Submit a job (the database for another noise level); when it ends, submit the next."""
    started, ended = 0, Counter[str]()
    current: str | None = None
    durations: list[float] = []
    t_start = 0.0
    while time.perf_counter() < stop:
        if current is None:
            # Each job a new configuration: the same one would be answered from the cache.
            body = {"system": {"noise_rad2": round(1.05 + 0.05 * started, 4)}}
            t0 = time.perf_counter()
            try:
                r = await client.post(f"{API}/jobs", json=body)
                stats.record("job submit", r.status_code, time.perf_counter() - t0,
                             r.headers.get("retry-after"))
                if r.status_code in (200, 202):
                    current, t_start = r.json()["id"], time.perf_counter()
                    started += 1
            except httpx.HTTPError as exc:
                stats.record("job submit", type(exc).__name__, time.perf_counter() - t0, None)
        else:
            try:
                job = (await client.get(f"{API}/jobs/{current}")).json()
            except httpx.HTTPError:
                job = {"status": "unknown"}
            if job["status"] in ("done", "failed", "cancelled"):
                ended[job["status"]] += 1
                durations.append(time.perf_counter() - t_start)
                current = None
                continue
        await asyncio.sleep(1.0)
    return {"started": started, "ended": dict(ended), "running_at_end": current is not None,
            "durations_s": durations}


async def sample_rss(pid: int, stop: float, samples: list[tuple[float, int]]) -> None:
    t0 = time.perf_counter()
    while time.perf_counter() < stop:
        v = rss_bytes(pid)
        if v is not None:
            samples.append((time.perf_counter() - t0, v))
        await asyncio.sleep(1.0)


async def run_load(base: str, pid: int, args: argparse.Namespace, ids: list[str]) -> dict[str, Any]:
    stats = Stats()
    rss: list[tuple[float, int]] = []
    limits = httpx.Limits(max_connections=args.clients + args.burst_size + 4,
                          max_keepalive_connections=args.clients + args.burst_size + 4)
    async with httpx.AsyncClient(base_url=base, timeout=args.timeout, limits=limits,
                                 headers={"Accept-Encoding": "gzip"}) as client:
        t0 = time.perf_counter()
        stop = t0 + args.seconds
        rngs = [random.Random(1000 + k) for k in range(args.clients)]
        tasks = [client_loop(client, stats, ids, stop, rngs[k]) for k in range(args.clients)]
        burst_task = bursts(client, stats, stop, args.burst_size, args.burst_every) \
            if args.burst_size > 0 else asyncio.sleep(0, result=0)
        job_task = keep_a_job_running(client, stats, stop) if not args.no_job else \
            asyncio.sleep(0, result={"started": 0, "ended": {}, "running_at_end": False,
                                     "durations_s": []})
        results = await asyncio.gather(job_task,
                                       sample_rss(pid, stop, rss), burst_task, *tasks)
        wall = time.perf_counter() - t0
    return {"stats": stats, "rss": rss, "jobs": results[0], "bursts": results[2], "wall": wall}


def percentile(sorted_values: list[float], q: float) -> float:
    return sorted_values[min(len(sorted_values) - 1, int(q * len(sorted_values)))]


def report(res: dict[str, Any], args: argparse.Namespace) -> int:
    stats: Stats = res["stats"]
    wall = res["wall"]
    routes = [*READS, "tomography", "tomography (burst)", "job submit"]
    print(f"\n{args.clients} clients for {wall:.1f} s, a burst of {args.burst_size} tomography "
          f"requests every {args.burst_every:g} s ({res['bursts']} bursts), "
          f"{'no job' if args.no_job else 'one job running'}")
    print(f"{'route':20s} {'requests':>8s} {'ok':>7s} {'429/503':>7s} {'errors':>6s} "
          f"{'p50':>9s} {'p99':>9s} {'max':>9s} {'ok/s':>7s}")
    total = 0
    for route in routes:
        n = sum(stats.statuses[route].values())
        if n == 0:
            continue
        total += n
        lat = sorted(stats.ok_latency_s[route])
        p50, p99, mx = ((1e3 * statistics.median(lat), 1e3 * percentile(lat, 0.99),
                         1e3 * lat[-1]) if lat else (float("nan"),) * 3)
        print(f"{route:20s} {n:8d} {len(lat):7d} {stats.back_pressure[route]:7d} "
              f"{stats.errors[route]:6d} {p50:7.1f}ms {p99:7.1f}ms {mx:7.1f}ms "
              f"{len(lat) / wall:7.1f}")
    print(f"{'all':20s} {total:8d}   ({total / wall:.1f} requests/s)")
    print("answers by status:")
    for route in routes:
        if stats.statuses[route]:
            by = ", ".join(f"{k}: {v}" for k, v in sorted(stats.statuses[route].items()))
            print(f"  {route:18s} {by}")
    read_refused = sum(stats.statuses[r][str(s)] for r in READS for s in BACK_PRESSURE)
    print(f"reads answered 429/503: {read_refused} (must be 0)")

    rss = res["rss"]
    if rss:
        mib = [v / 2**20 for _, v in rss]
        h = len(mib) // 2
        marks = ", ".join(f"{t:.0f}s {v / 2**20:.0f}" for t, v in rss[:: max(1, len(rss) // 8)])
        # Medians of the two halves: one sample can catch a transient (a job's result being
        # assembled); a steady climb shows as a second half well above the first.
        print(f"server RSS (MiB, {len(mib)} samples 1 s apart): first {mib[0]:.0f}, last "
              f"{mib[-1]:.0f}, max {max(mib):.0f}; median of the first half "
              f"{statistics.median(mib[:h] or mib):.0f}, of the second "
              f"{statistics.median(mib[h:]):.0f}")
        print(f"  samples: {marks}")
    else:
        print("server RSS: not available")
    jobs = res["jobs"]
    d = ", ".join(f"{x:.1f}" for x in jobs["durations_s"]) or "-"
    print(f"jobs: {jobs['started']} submitted, ended {jobs['ended'] or '{}'}, one still running "
          f"at the end: {jobs['running_at_end']}; durations (s): {d}")
    errors = sum(stats.errors.values())
    print(f"errors: {errors}" + ("" if errors else " (no errors)"))
    return 1 if errors else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--database", "--db", type=Path, default=None,
                    help="error database to serve (default: the shipped one)")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--burst-size", type=int, default=64,
                    help="tomography requests sent at once in each burst (0: no bursts)")
    ap.add_argument("--burst-every", type=float, default=15.0, help="seconds between bursts")
    ap.add_argument("--timeout", type=float, default=60.0, help="per request, seconds")
    ap.add_argument("--no-job", action="store_true",
                    help="no job running (to see what the job costs the other requests)")
    ap.add_argument("--keep-state", action="store_true",
                    help="keep the server's state folder and log (default: removed)")
    args = ap.parse_args()

    print(f"machine: {machine()}")
    print("load average before (1, 5, 15 min): " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    state = Path(tempfile.mkdtemp(prefix="tomoscope-load-"))
    port = free_port()
    log_path = state / "server.log"
    t0 = time.perf_counter()
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(serve_command(port, state, "warning", args.database), stdout=log,
                                stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        wait_until_serving(base, proc, log_path)
        print(f"server pid {proc.pid} up in {time.perf_counter() - t0:.1f} s")
        with httpx.Client(base_url=base, timeout=120) as c:
            table = c.get(f"{API}/databases/default/table").json()
            c.get(f"{API}/databases/default/distribution")
        print(f"database: {table['n_profiles']} profiles, asterisms "
              f"{table['asterisms_arcmin']} arcmin")
        res = asyncio.run(run_load(base, proc.pid, args, list(table["ids"])))
        print("load average after (1, 5, 15 min): "
              + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
        status = report(res, args)
        if proc.poll() is not None:
            print(f"the server exited during the test (status {proc.returncode})")
            status = 1
        return status
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        errors = [ln for ln in log_path.read_text(errors="replace").splitlines()
                  if "ERROR" in ln or "Traceback" in ln]
        if errors:
            print(f"server log: {len(errors)} error line(s), first: {errors[0]}")
        if args.keep_state:
            print(f"state folder and server log kept in {state}")
        else:
            shutil.rmtree(state, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
