"""The what-if slider in Chromium (Playwright, Debian's chromium) against a real server.

Starts ``tomoscope serve`` on the default database with an empty state folder, waits until it
is warm, opens the dashboard with a profile selected and moves the asterism-diameter slider:

- a move: the time from the slider's input event to the sample's answer drawn (histogram, r0
  plot and the selected profile's percentile);
- a release: the time from the change event to the whole database's answer drawn (job, its
  table fetched, the plots redrawn with every profile);
- the percentile track of the selected profile (its button): the time from the click to its
  first point drawn and to all 12 drawn.

Then the same in-process reference as ``benchmarks/whatif.py`` (the default database × 1, 2,
4′), every figure beside it as a ratio. Run:
``python benchmarks/whatif_browser.py [--moves 8] [--releases 3]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402
from whatif import REFERENCE, beside, reference_s, vm_hwm_mib  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=8766)
    ap.add_argument("--moves", type=int, default=8)
    ap.add_argument("--releases", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    env = {**os.environ, "TOMOSCOPE_STATE_DIR": tempfile.mkdtemp(prefix="tomoscope-slider-")}
    proc = subprocess.Popen([sys.executable, "-m", "tomoscope.cli.main", "serve", "--host",
                             "127.0.0.1", "--port", str(args.port), "--log-level", "warning"],
                            env=env)
    base = f"http://127.0.0.1:{args.port}"
    moves: list[float] = []
    releases: list[float] = []
    track: dict[str, float] = {}
    try:
        with httpx.Client(base_url=base, timeout=60) as c:
            t0 = time.monotonic()
            while True:
                try:
                    if c.get("/api/v1/health").json()["warm"]:
                        break
                except httpx.TransportError:
                    pass
                if proc.poll() is not None or time.monotonic() - t0 > 900:
                    raise RuntimeError("the server did not become warm")
                time.sleep(0.2)
            print(f"server warm after {time.monotonic() - t0:.1f} s")
            pid = c.get("/api/v1/databases/default/profiles?limit=1").json()["items"][0]["id"]
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.set_default_timeout(300_000)
            page.goto(f"{base}/#profile={pid}")
            page.wait_for_selector("body[data-ready='true']", state="attached")
            page.wait_for_selector(f"body[data-selected='{pid}']", state="attached")
            thetas = [0.6 + 5.2 * i / max(1, args.moves - 1) for i in range(args.moves)]
            for th in thetas:
                ms = page.evaluate("""(v) => new Promise((resolve) => {
                    const card = document.querySelector('#whatif-card');
                    const seq = Number(card.dataset.sampleSeq || 0);
                    const s = document.querySelector('#wi-asterism_arcmin');
                    const t0 = performance.now();
                    s.value = String(v); s.dispatchEvent(new Event('input'));
                    const want = 'Θ = ' + String(Number(Number(s.value).toFixed(2))) + '′';
                    const check = () => {
                      if (Number(card.dataset.sampleSeq || 0) > seq
                          && document.querySelector('#whatif-label').textContent.includes(want))
                        resolve(performance.now() - t0);
                      else requestAnimationFrame(check);
                    };
                    check();
                  })""", round(th, 2))
                moves.append(ms)
            for k in range(args.releases):
                th = round(1.15 + 1.3 * k, 2)
                ms = page.evaluate("""(v) => new Promise((resolve) => {
                    const s = document.querySelector('#wi-asterism_arcmin');
                    s.value = String(v); s.dispatchEvent(new Event('input'));
                    const want = 'Θ = ' + String(Number(Number(s.value).toFixed(2))) + '′';
                    const t0 = performance.now();
                    s.dispatchEvent(new Event('change'));
                    const check = () => {
                      const card = document.querySelector('#whatif-card');
                      if (card.dataset.kind === 'database'
                          && document.querySelector('#whatif-label').textContent.includes(want))
                        resolve(performance.now() - t0);
                      else requestAnimationFrame(check);
                    };
                    check();
                  })""", th)
                releases.append(ms)
            track = page.evaluate("""() => new Promise((resolve) => {
                const div = document.querySelector('#wi-plot-track');
                const t0 = performance.now();
                let first = null;
                document.querySelector('#wi-track').click();
                const check = () => {
                  const n = Number(div.dataset.points || 0);
                  if (n >= 1 && first === null) first = performance.now() - t0;
                  if (n >= 12 && document.querySelector('#whatif-card').dataset.track === 'drawn')
                    resolve({first, all: performance.now() - t0});
                  else requestAnimationFrame(check);
                };
                check();
              })""")
            browser.close()
        print(f"sample answer after a move ({len(moves)} moves, 0.6-5.8′): median "
              f"{statistics.median(moves):.0f} ms, max {max(moves):.0f} ms (target 300 ms); "
              + ", ".join(f"{m:.0f}" for m in moves))
        print(f"whole database after a release ({len(releases)} releases): "
              + ", ".join(f"{m:.0f}" for m in releases) + " ms (target 2500 ms)")
        print(f"server peak RSS: {vm_hwm_mib(proc.pid):.0f} MiB")
    finally:
        proc.terminate()
        proc.wait(30)
    ref = reference_s()
    print(f"percentile track drawn: first point {track['first']:.0f} ms, all 12 "
          f"{track['all']:.0f} ms")
    print(f"{REFERENCE}: {ref:.2f} s; machine now: {machine()}")
    print("  " + beside("track", track["all"] / 1000, ref))
    print("  " + beside("first point", track["first"] / 1000, ref))
    for m in releases:
        print("  " + beside("release", m / 1000, ref))
    print("  " + beside("sample", statistics.median(moves) / 1000, ref)
          + f" (median of {len(moves)} moves; max {max(moves) / 1000:.3f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
