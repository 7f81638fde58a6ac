"""Benchmark of a large database: 10^6 profiles built on Dask, stored, served, painted.

Prints, for this machine, beside the in-run reference (the in-process batch engine on the
default database x 1, 2, 4 arcmin, as in benchmarks/engine.py) and the ratios to it:

1. ``generate``: the profiles, drawn by the Paranal generator in blocks of 10^5, each block with
   its own seed and its ids prefixed (the database of the figures in benchmarks/README.md;
   ``tomoscope generate --profiles 1000000`` now computes one seed's database in blocks too),
   written as a profiles-only database (stored, memory-mappable). Timed separately; not part of
   the build.
2. ``build``: ``tomoscope build PROFILES --scheduler ADDR`` on a local Dask cluster (a
   ``dask scheduler`` and two ``dask worker`` processes of one thread each): wall time, and the
   peak resident memory of the scheduler + workers (sum sampled every 0.25 s, and the sum of
   their high-water marks) and of the building client.
3. ``check``: the first ``--check-profiles`` profiles built again on a process pool of two
   workers, in this process, compared with the Dask build's rows (max relative difference).
4. ``serve``: a fresh ``tomoscope serve --db`` subprocess; the time until it answers; the
   first paint cold over HTTP (the requests the dashboard makes before its first paint, in the
   order it makes them, from the first request to the last byte); in Chromium (``--browser``):
   the page's own mark ``tomoscope:first-meaningful-paint``; one what-if slider sample.

Run: ``python benchmarks/large.py --work DIR [--profiles 1000000] [--phase all|build|serve]``.
The phases keep their files in DIR, so ``serve`` can be run on an earlier ``build``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from common import machine, process_memory_bytes

ROOT = Path(__file__).resolve().parents[1]
API = "/api/v1"
BLOCK = 100_000


def reference_s() -> float:
    """The in-process batch engine on the default database x 1, 2, 4 arcmin (compiled first)."""
    from tomoscope.atmosphere.generator import generate_paranal
    from tomoscope.fourier import SystemConfig, tomographic_error
    from tomoscope.fourier.engine import warm_up

    warm_up()
    gen = generate_paranal()
    t = time.perf_counter()
    tomographic_error(gen.heights_m, gen.cn2dh, SystemConfig(), [1.0, 2.0, 4.0])
    return time.perf_counter() - t


def say(msg: str) -> None:
    print(msg, flush=True)


# ---------------------------------------------------------------------------------------------
# 1. the profiles
# ---------------------------------------------------------------------------------------------
def generate(n: int, out: Path) -> float:
    import pandas as pd

    from tomoscope.atmosphere.generator import DEFAULT_SEED, generate_paranal
    from tomoscope.atmosphere.profileset import ProfileSet
    from tomoscope.database.model import ErrorDatabase, ErrorTable
    from tomoscope.database.store import save_database
    from tomoscope.fourier import ENGINE_VERSION, SystemConfig

    t = time.perf_counter()
    blocks = []
    for i, start in enumerate(range(0, n, BLOCK)):
        size = min(BLOCK, n - start)
        p = generate_paranal(n_nights=max(1, round(83 * size / 10_691)), n_profiles=size,
                             seed=DEFAULT_SEED + i)
        p.meta["id"] = f"B{i:02d}-" + p.meta["id"].astype(str)
        blocks.append(p)
    cn2dh = np.concatenate([b.cn2dh for b in blocks])
    wind = (np.concatenate([b.wind_speed_m_s for b in blocks])
            if all(b.wind_speed_m_s is not None for b in blocks) else None)
    meta = pd.concat([b.meta for b in blocks], ignore_index=True)
    heights = blocks[0].heights_m
    del blocks
    profiles = ProfileSet(heights, cn2dh, meta, wind)
    empty = np.zeros((n, 0))
    db = ErrorDatabase(profiles=profiles, parameters=profiles.parameters(),
                       errors=ErrorTable(np.zeros(0), empty, empty.copy(), empty.copy()),
                       system=SystemConfig(), engine_version=ENGINE_VERSION)
    save_database(db, out, compress=False)
    return time.perf_counter() - t


# ---------------------------------------------------------------------------------------------
# 2. the Dask build
# ---------------------------------------------------------------------------------------------
class RssSampler:
    """Samples the resident memory of some processes every ``period`` seconds."""

    def __init__(self, groups: dict[str, list[int]], period: float = 0.25) -> None:
        import psutil

        self.procs = {g: [psutil.Process(p) for p in pids] for g, pids in groups.items()}
        self.peak = dict.fromkeys(groups, 0)
        self.anon = dict.fromkeys(groups, 0)
        """Peak of the summed anonymous memory (RssAnon: the resident set less mapped files)."""
        self.period = period
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            for g, procs in self.procs.items():
                total = anon = 0
                for p in procs:
                    try:
                        total += p.memory_info().rss
                    except Exception:
                        pass
                    anon += rss_anon(p.pid)
                self.peak[g] = max(self.peak[g], total)
                self.anon[g] = max(self.anon[g], anon)
            self._stop.wait(self.period)

    def __enter__(self) -> RssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def vm_hwm(pid: int) -> int:
    return process_memory_bytes(pid, "VmHWM") or 0


def rss_anon(pid: int) -> int:
    """Anonymous resident memory (what the process holds, not the file pages it maps)."""
    return process_memory_bytes(pid, "RssAnon") or 0


def build_on_dask(profiles: Path, out: Path, log: Path) -> dict[str, Any]:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "backend")}
    work = Path(tempfile.mkdtemp(prefix="tomoscope-large-dask-"))
    sched_file = work / "scheduler.json"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    worker = [sys.executable, "-m", "distributed.cli.dask_worker"]
    procs = []
    with open(log, "a", encoding="utf-8") as logf:
        sched = subprocess.Popen([*dask, "--scheduler-file", str(sched_file), "--port", "0",
                                  "--no-dashboard", "--host", "127.0.0.1"],
                                 env=env, stdout=logf, stderr=logf)
        procs.append(sched)
        t0 = time.monotonic()
        while not sched_file.exists():
            if time.monotonic() - t0 > 60:
                raise RuntimeError("dask scheduler did not start")
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        workers = [subprocess.Popen([*worker, "--scheduler-file", str(sched_file),
                                     "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                     "--memory-limit", "0", "--host", "127.0.0.1"],
                                    env=env, stdout=logf, stderr=logf) for _ in range(2)]
        procs.extend(workers)
        try:
            import distributed

            with distributed.Client(address, timeout=60) as c:
                c.wait_for_workers(2, timeout=120)
            cmd = [sys.executable, "-m", "tomoscope.cli.main", "build", str(profiles),
                   "--out", str(out), "--scheduler", address, "--layout", "stored"]
            say(f"build: {' '.join(cmd[2:])} (log: {log})")
            t = time.perf_counter()
            client = subprocess.Popen(cmd, env=env, stdout=logf, stderr=logf)
            with RssSampler({"cluster": [p.pid for p in procs], "client": [client.pid]}) as s:
                rc = client.wait()
            wall = time.perf_counter() - t
            hwm = {"cluster_hwm": sum(vm_hwm(p.pid) for p in procs)}
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in procs:
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
    if rc != 0:
        raise SystemExit(f"build failed (exit {rc}); see {log}")
    return {"wall_s": wall, "cluster_peak": s.peak["cluster"], "client_peak": s.peak["client"],
            "client_anon_peak": s.anon["client"], **hwm}


def check_against_pool(profiles: Path, built: Path, k: int) -> tuple[float, float]:
    from tomoscope.database.build import DEFAULT_CHUNK_SIZE, FuturesExecutor, build_database
    from tomoscope.database.store import load_database

    src = load_database(profiles, mmap=True)
    big = load_database(built, mmap=True)
    k = min(k, len(src))
    subset = src.profiles.subset(slice(0, k))
    ast = big.errors.asterisms_arcmin
    ex = FuturesExecutor(2)
    t = time.perf_counter()
    try:
        pool = build_database(subset, big.system, ast, chunk_size=DEFAULT_CHUNK_SIZE,
                              executor=ex, comparisons=False)
    finally:
        ex.close()
    wall = time.perf_counter() - t
    worst = 0.0
    for kind in ("total_nm", "tomography_nm", "noise_nm"):
        a = np.asarray(getattr(big.errors, kind)[:k])
        b = getattr(pool.errors, kind)
        worst = max(worst, float(np.max(np.abs(a - b) / np.abs(b))))
    return worst, wall


# ---------------------------------------------------------------------------------------------
# 4. serving
# ---------------------------------------------------------------------------------------------
def http_first_paint(base: str) -> tuple[float, dict[str, int]]:
    """Seconds from the first request to the last byte of what the first paint needs, cold (a
    fresh server), with the page's own concurrency: the page, then at once everything its head
    lists (scripts, module preloads, style sheets, and the preloaded API answers: the list of
    databases, the default database's table (decimated for a large one) and comparisons)."""
    import re
    from concurrent.futures import ThreadPoolExecutor

    import httpx

    sizes: dict[str, int] = {}
    hdr = {"Accept-Encoding": "gzip"}
    with httpx.Client(base_url=base, timeout=120, headers=hdr) as c:
        t = time.perf_counter()
        page = c.get("/")
        page.raise_for_status()
        sizes["/"] = len(page.content)
        paths = re.findall(r'<script[^>]+src="([^"]+)"', page.text)
        paths += re.findall(r'<link[^>]+href="([^"]+)"', page.text)

        def get(path: str) -> None:
            r = c.get(path.replace("&amp;", "&"))
            r.raise_for_status()
            sizes[path] = len(r.content)

        with ThreadPoolExecutor(8) as pool:
            for f in [pool.submit(get, p) for p in dict.fromkeys(paths)]:
                f.result()
        return time.perf_counter() - t, sizes


def browser_first_paint(base: str) -> float | None:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path="/usr/bin/chromium", args=[
            "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"])
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(base + "/", wait_until="commit")
            page.wait_for_function(
                "performance.getEntriesByName('tomoscope:first-meaningful-paint').length > 0",
                timeout=120_000)
            ms = page.evaluate(
                "performance.getEntriesByName('tomoscope:first-meaningful-paint')[0].startTime")
            return float(ms) / 1000.0
        finally:
            browser.close()


def serve_and_measure(db: Path, port: int, browser: bool) -> dict[str, Any]:
    import httpx

    state = tempfile.mkdtemp(prefix="tomoscope-large-serve-")
    env = {**os.environ, "TOMOSCOPE_STATE_DIR": state, "PYTHONPATH": str(ROOT / "backend")}
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "tomoscope.cli.main", "serve", "--db",
                             str(db), "--host", "127.0.0.1", "--port", str(port),
                             "--log-level", "warning"], env=env)
    base = f"http://127.0.0.1:{port}"
    out: dict[str, Any] = {}
    try:
        with httpx.Client(base_url=base, timeout=120) as c:
            while True:
                try:
                    c.get(f"{API}/health").raise_for_status()
                    break
                except httpx.HTTPError:
                    if proc.poll() is not None:
                        raise RuntimeError("server exited") from None
                    time.sleep(0.05)
            out["up_s"] = time.monotonic() - t0
            out["http_first_paint_s"], out["sizes"] = http_first_paint(base)
            out["http_first_paint_again_s"], _ = http_first_paint(base)
            if browser:
                out["browser_first_paint_s"] = browser_first_paint(base)
            dbs = c.get(f"{API}/databases").json()
            did = next(d for d in dbs if d["is_default"])["id"]
            pid = c.get(f"{API}/databases/{did}/profiles?limit=1").json()
            pid = (pid.get("items") or pid.get("profiles"))[0]["id"] if isinstance(pid, dict) \
                else pid[0]["id"]
            say(f"fresh server answering after {out['up_s']:.2f} s; first paint over HTTP, "
                f"cold: {out['http_first_paint_s']:.2f} s, again "
                f"{out['http_first_paint_again_s']:.2f} s; Chromium "
                f"{out.get('browser_first_paint_s')} s")
            times = []
            for a in (1.7, 2.9, 4.4):
                t = time.perf_counter()
                r = c.post(f"{API}/databases/{did}/whatif/sample",
                           json={"system": {"n_lgs": 3, "noise_rad2": 2.0},
                                 "asterism_arcmin": a, "profile": pid})
                times.append(time.perf_counter() - t)
                if r.status_code != 200:
                    raise SystemExit(f"what-if sample: HTTP {r.status_code}: {r.text[:300]}")
            out["sample_s"] = times
            out["n_sample"] = r.json().get("n_sample")
            out["server_hwm"] = vm_hwm(proc.pid)
            out["server_anon"] = rss_anon(proc.pid)
    finally:
        proc.terminate()
        proc.wait(30)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="folder for the files")
    ap.add_argument("--profiles", type=int, default=1_000_000)
    ap.add_argument("--phase", choices=("all", "build", "serve"), default="all")
    ap.add_argument("--check-profiles", type=int, default=10_240)
    ap.add_argument("--port", type=int, default=8771)
    ap.add_argument("--browser", action="store_true", help="also the first paint in Chromium")
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    profiles = args.work / f"profiles-{args.profiles}.npz"
    built = args.work / f"errors-{args.profiles}.npz"
    gib = 1024.0 ** 3
    say(f"machine: {machine()}")
    ref = reference_s()
    say(f"reference (this process): default database ({10_691} profiles) x 1, 2, 4': "
        f"{ref:.2f} s")
    results: dict[str, Any] = {"reference_s": ref, "profiles": args.profiles}
    if args.phase in ("all", "build"):
        if not profiles.exists():
            t = generate(args.profiles, profiles)
            say(f"generate: {args.profiles} profiles in blocks of {BLOCK}, written stored: "
                f"{t:.1f} s ({profiles.stat().st_size / gib:.2f} GiB; not part of the build)")
        b = build_on_dask(profiles, built, args.work / "build.log")
        results["build"] = b
        say(f"build on Dask (scheduler + 2 workers x 1 thread): {b['wall_s']:.1f} s wall "
            f"= {b['wall_s'] / ref:.0f} x reference; peak resident scheduler+workers "
            f"{b['cluster_peak'] / gib:.2f} GiB sampled ({b['cluster_hwm'] / gib:.2f} GiB sum "
            f"of high-water marks), building client {b['client_peak'] / gib:.2f} GiB "
            f"resident, mapped input pages included ({b['client_anon_peak'] / gib:.2f} GiB "
            f"anonymous, sampled) (target 4 GiB)")
        say(f"machine after the build: {machine()}")
        worst, wall = check_against_pool(profiles, built, args.check_profiles)
        results["check"] = {"max_rel_diff": worst, "pool_wall_s": wall}
        say(f"process pool (2 workers) on the first {args.check_profiles} profiles: "
            f"{wall:.1f} s; max relative difference to the Dask build {worst:.2e} "
            f"(target 1e-12)")
    if args.phase in ("all", "serve"):
        s = serve_and_measure(built, args.port, args.browser)
        results["serve"] = s
        say(f"fresh server answering after {s['up_s']:.2f} s; first paint over HTTP, cold: "
            f"{s['http_first_paint_s']:.2f} s = {s['http_first_paint_s'] / ref:.2f} x "
            f"reference (target 2 s); again: {s['http_first_paint_again_s']:.2f} s; bytes "
            + ", ".join(f"{k} {v}" for k, v in s["sizes"].items() if "/api/" in k)
            + f" (gzipped); {len(s['sizes'])} requests")
        if s.get("browser_first_paint_s") is not None:
            say(f"first paint in Chromium (after the HTTP ones): "
                f"{s['browser_first_paint_s']:.2f} s")
        say("what-if slider sample (" + str(s["n_sample"]) + " profiles + the selected one): "
            + ", ".join(f"{x * 1000:.0f}" for x in s["sample_s"]) + " ms (target 300 ms); "
            f"server peak resident {s['server_hwm'] / gib:.2f} GiB (mapped file pages "
            f"included), anonymous at the end {s['server_anon'] / gib:.2f} GiB")
        say(f"machine at the end: {machine()}")
    print(json.dumps(results, default=float))
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
