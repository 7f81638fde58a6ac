"""Dashboard speed in Chromium: first meaningful paint and re-selection time.

Starts a real ``tomoscope serve`` (the shipped default database unless ``--db`` is given), opens
the dashboard in Debian's Chromium through Playwright and reads the marks the page sets with the
Performance API:

- ``tomoscope:first-meaningful-paint``: from navigation start to the error histograms of every
  asterism painted (plotly.js loaded, the table fetched, the histograms drawn, two frames later);
- ``tomoscope:all-plots-drawn``: the density and percentile plots drawn as well;
- ``tomoscope:selection`` (a measure): from a selection to every plot showing it, the profile
  fetched and drawn, one frame later.

The page loads one after another in one browser profile on disk, as a person's browser keeps
one: the first load is cold (empty HTTP cache), the second finds plotly.js in the HTTP cache, and
from the third on Chromium also has plotly.js compiled (V8's code cache, which Chromium fills on
the second load of a script and which an in-memory "incognito" context never keeps). The steps
of each load (plotly.js ready, table fetched, histograms drawn) are printed as well: they say
where the time goes.

Cold loads are also measured each in a fresh browser profile (nothing cached), first on the
machine as it is and then with ``--busy`` cores kept busy by spinning processes, and the ratio
of the two medians is printed.

Targets (the dashboard issue): first meaningful paint <= 2 s cold in a fresh profile on a quiet
machine, re-selection < 200 ms, on the default database. Usage::

    python benchmarks/dashboard.py [--db PATH] [--loads 3] [--cold 3] [--busy 2] [--selections 20]
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from common import free_port, machine

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
# Marks the page sets on the way to its first paint, in order.
STEPS = ("plotly-loaded", "table-fetched", "table-ready", "histograms-drawn",
         "first-meaningful-paint")


def start_server(db: Path | None, port: int, state_dir: Path) -> subprocess.Popen[bytes]:
    exe = shutil.which("tomoscope") or str(Path(sys.executable).with_name("tomoscope"))
    cmd = [exe, "serve", "--port", str(port), "--log-level", "warning"]
    if db is not None:
        cmd += ["--db", str(db)]
    env = {**os.environ, "TOMOSCOPE_STATE_DIR": str(state_dir)}
    proc = subprocess.Popen(cmd, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"tomoscope serve exited with {proc.returncode}")
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/health", timeout=5).close()
            return proc
        except OSError:
            time.sleep(0.2)
    proc.kill()
    raise SystemExit("tomoscope serve did not answer in 120 s")


def busy_cores(n: int) -> list[subprocess.Popen[bytes]]:
    """``n`` processes spinning one core each: the page's work competes with them."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def one_load(ctx, base: str, selections: int) -> dict:  # noqa: ANN001
    """One page load in browser context ``ctx``: its marks and re-selection times."""
    page = ctx.new_page()
    page.goto(base)
    page.wait_for_selector("body[data-ready='true']", state="attached", timeout=180_000)
    marks = page.evaluate("Object.fromEntries(performance.getEntriesByType('mark')"
                          ".map(e => [e.name, e.startTime]))")
    ids = page.evaluate("(async () => (await import('/js/app.js')).app.current.table.ids)()")
    gl = page.evaluate("(async () => (await import('/js/app.js')).app.gl)()")
    sel = []
    rng = random.Random(1)
    for pid in rng.sample(ids, min(selections, len(ids))):
        page.evaluate("async id => (await import('/js/app.js')).selectProfile(id)", pid)
        sel.append(page.evaluate(
            "performance.getEntriesByName('tomoscope:selection').at(-1).duration"))
    page.close()
    return {"fmp": marks["tomoscope:first-meaningful-paint"],
            "full": marks["tomoscope:all-plots-drawn"],
            "steps": {k: marks.get(f"tomoscope:{k}", float("nan")) for k in STEPS},
            "sel": sel, "n": len(ids), "gl": gl}


def cold_loads(p, base: str, n: int) -> list[dict]:  # noqa: ANN001
    """``n`` cold loads, each in a new browser profile on disk (no cache of any kind)."""
    out = []
    for _ in range(n):
        with tempfile.TemporaryDirectory() as profile:
            ctx = p.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                viewport={"width": 1440, "height": 900})
            try:
                out.append(one_load(ctx, base, 0))
            finally:
                ctx.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", type=Path, default=None, help="database file (default: shipped)")
    ap.add_argument("--loads", type=int, default=3, help="page loads in one profile (cold, cached)")
    ap.add_argument("--cold", type=int, default=3, help="cold loads in fresh profiles, per series")
    ap.add_argument("--busy", type=int, default=2, help="busy cores for the series under load")
    ap.add_argument("--selections", type=int, default=20, help="re-selections per load")
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as state:
        port = free_port()
        proc = start_server(args.db, port, Path(state))
        base = f"http://127.0.0.1:{port}/"
        try:
            with sync_playwright() as p:
                # warm the server's caches (the engine's first call, the analyses' answers)
                cold_loads(p, base, 1)
                quiet_load = os.getloadavg()[0]
                quiet = cold_loads(p, base, args.cold)
                with tempfile.TemporaryDirectory() as profile:
                    ctx = p.chromium.launch_persistent_context(
                        profile, executable_path=CHROMIUM, args=CHROMIUM_ARGS,
                        viewport={"width": 1440, "height": 900})
                    try:
                        series = [one_load(ctx, base, args.selections) for _ in range(args.loads)]
                    finally:
                        ctx.close()
                spinners = busy_cores(args.busy)
                try:
                    time.sleep(2)
                    loaded = cold_loads(p, base, args.cold)
                    busy_load = os.getloadavg()[0]
                finally:
                    for s in spinners:
                        s.kill()
                        s.wait()
        finally:
            proc.terminate()
            proc.wait(timeout=10)

    med = statistics.median
    q = [r["fmp"] for r in quiet]
    b = [r["fmp"] for r in loaded]
    sel = [v for r in series for v in r["sel"]]
    print(f"machine: {machine()}")
    print(f"browser: Chromium at {CHROMIUM} (headless), 1440 × 900")
    print(f"database: {args.db or 'shipped default'} · {series[0]['n']} profiles · "
          f"scatter plots on {'WebGL (under the SVG layers)' if series[0]['gl'] else 'SVG'}")
    print(f"cold load, fresh browser profile, load average {quiet_load:.1f}: first meaningful "
          f"paint {', '.join(f'{v:.0f}' for v in q)} ms, median {med(q):.0f} ms (target <= 2000)")
    for i, r in enumerate(quiet, 1):
        print(f"  cold {i}: " + ", ".join(f"{k} {v:.0f}" for k, v in r["steps"].items())
              + f" ms; all plots {r['full']:.0f} ms")
    print(f"cold load with {args.busy} busy cores (load average {busy_load:.1f}): first meaningful"
          f" paint {', '.join(f'{v:.0f}' for v in b)} ms, median {med(b):.0f} ms, "
          f"{med(b) / med(q):.2f}x the quiet median")
    print("one profile, loads 1 (cold) / 2 (HTTP cache) / 3+ (compiled code cached): first "
          "meaningful paint " + " / ".join(f"{r['fmp']:.0f}" for r in series) + " ms; all plots "
          + " / ".join(f"{r['full']:.0f}" for r in series) + " ms")
    print(f"re-selection: median {med(sel):.0f} ms, max {max(sel):.0f} ms over "
          f"{len(sel)} selections (target < 200 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
