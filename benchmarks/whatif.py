"""Benchmark of the what-if on a freshly started server (no cold start in front of the user).

Starts ``tomoscope serve`` in its own process with an empty state folder, on the default
database, and measures from the client side:

1. the time until ``GET /api/v1/health`` says ``warm`` (the kernels compiled in the background);
2. the first what-if job (3 LGS, noise 2 rad², Θ = 3′, whole default database) from POST to
   done, asked right after the server answers (not after it is warm), then a second (Θ = 2.5′);
3. the slider's sample answer (``POST …/whatif/sample``) for a few diameters;
4. the percentile track of one profile over 12 diameters (0.5′-6′, whole database), first as
   server-sent events (the time to the first point and to the whole answer), then as JSON;
5. the server's peak RSS (VmHWM) after all that.

The second job is the slider's release as a client sees it: the job from POST to done, then
the new database's table fetched. Then, in this process (the server stopped), the reference:
the engine's batch of the whole default database × Θ = 1, 2, 4′ (six LGS), and every figure
beside it as a ratio (figure / reference: the targets hold as ratios on a machine whose speed
drifts). Run: ``python benchmarks/whatif.py [--port 8765]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import httpx
import numpy as np

from common import machine, process_memory_bytes

API = "/api/v1"


def wait_job(c: httpx.Client, job: dict, timeout: float = 600) -> dict:
    t0 = time.monotonic()
    while job["status"] not in ("done", "failed", "cancelled"):
        if time.monotonic() - t0 > timeout:
            raise TimeoutError(job)
        time.sleep(0.02)
        job = c.get(f"{API}/jobs/{job['id']}").json()
    return job


def vm_hwm_mib(pid: int) -> float:
    hwm = process_memory_bytes(pid, "VmHWM")
    return float("nan") if hwm is None else hwm / 2**20


def reference_s() -> float:
    """The in-run reference: the whole default database × 1, 2, 4′ in this process (the
    batch of benchmarks/engine.py)."""
    from tomoscope.atmosphere.generator import generate_paranal
    from tomoscope.fourier import SystemConfig, tomographic_error
    from tomoscope.fourier.engine import warm_up

    warm_up()
    gen = generate_paranal()
    t = time.perf_counter()
    tomographic_error(gen.heights_m, gen.cn2dh, SystemConfig(), [1.0, 2.0, 4.0])
    return time.perf_counter() - t


REFERENCE = "reference: the default database × 1, 2, 4′, 6 LGS, in process"
TARGETS = {"track": (2.0, 0.9), "first point": (0.5, None), "release": (1.5, 0.65),
           "sample": (0.150, None)}
"""Targets (seconds, ratio to the reference; the figures are for a reference of 2.3 s)."""


def beside(name: str, seconds: float, ref: float) -> str:
    """A figure beside the reference, with its ratio and target."""
    target, ratio = TARGETS.get(name, (None, None))
    want = "" if target is None else f"; target {target:g} s" + (
        f", {ratio:g}× the reference" if ratio else f" ({target / 2.3:.2f}× a 2.3 s reference)")
    return f"{name}: {seconds:.3f} s = {seconds / ref:.3f}× the reference ({ref:.2f} s){want}"


def stream_track(c: httpx.Client, body: dict) -> tuple[float, float, list[dict], dict]:
    """The track as server-sent events: (s to the first point, s to the answer, points,
    answer)."""
    t = time.perf_counter()
    first = None
    points: list[dict] = []
    result: dict = {}
    name = None
    with c.stream("POST", f"{API}/databases/default/whatif/track", json=body, timeout=300,
                  headers={"Accept": "text/event-stream"}) as s:
        if s.status_code != 200:
            raise SystemExit(f"percentile track: HTTP {s.status_code}: {s.read()!r}")
        for line in s.iter_lines():
            if line.startswith("event:"):
                name = line.split(":", 1)[1].strip()
            elif line.startswith("data:"):
                data = json.loads(line.split(":", 1)[1])
                if name == "point":
                    points.append(data)
                    if first is None:
                        first = time.perf_counter() - t
                elif name == "result":
                    result = data
                    break
                elif name == "error":
                    raise SystemExit(f"percentile track: {data}")
    return float(first or 0.0), time.perf_counter() - t, points, result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--port", type=int, default=8765)
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    state = tempfile.mkdtemp(prefix="tomoscope-whatif-bench-")
    env = {**os.environ, "TOMOSCOPE_STATE_DIR": state}
    t_start = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "tomoscope.cli.main", "serve", "--host", "127.0.0.1",
         "--port", str(args.port), "--log-level", "warning"], env=env)
    base = f"http://127.0.0.1:{args.port}"
    try:
        with httpx.Client(base_url=base, timeout=120) as c:
            while True:
                try:
                    h = c.get(f"{API}/health").json()
                    break
                except httpx.TransportError:
                    if proc.poll() is not None:
                        raise RuntimeError("server exited") from None
                    time.sleep(0.05)
            t_up = time.monotonic() - t_start
            print(f"server answering after {t_up:.2f} s (warm: {h['warm']})")

            body = {"database": "default", "system": {"n_lgs": 3, "noise_rad2": 2.0},
                    "asterisms_arcmin": [3.0]}
            t = time.perf_counter()
            job = wait_job(c, c.post(f"{API}/jobs", json=body).json())
            t_first = time.perf_counter() - t
            h = c.get(f"{API}/health").json()
            print(f"first what-if job (3 LGS, 2 rad², 3′, {job['status']}): {t_first:.2f} s "
                  f"(target 15 s); warm: {h['warm']} after {h['warm_up_s']} s of compilation")
            t = time.perf_counter()
            while not h["warm"]:  # what follows is measured on the warm server
                time.sleep(0.2)
                h = c.get(f"{API}/health").json()
            print(f"warm {time.perf_counter() - t:.1f} s after the first job")
            body["asterisms_arcmin"] = [2.5]
            t = time.perf_counter()
            job = wait_job(c, c.post(f"{API}/jobs", json=body).json())
            t_second = time.perf_counter() - t
            table = c.get(f"{API}/databases/{job['result_database']}/table")
            t_release = time.perf_counter() - t
            print(f"second what-if job (2.5′, {job['status']}): {t_second:.2f} s; with its "
                  f"table ({len(table.content) / 1e6:.1f} MB): {t_release:.2f} s")

            ids = c.get(f"{API}/databases/default/profiles?limit=1").json()
            pid = (ids.get("items") or ids.get("profiles") or ids)[0]["id"] \
                if isinstance(ids, dict) else ids[0]["id"]
            times = []
            for a in (0.8, 1.7, 2.9, 4.4, 5.6):
                t = time.perf_counter()
                r = c.post(f"{API}/databases/default/whatif/sample",
                           json={"system": {"n_lgs": 3, "noise_rad2": 2.0},
                                 "asterism_arcmin": a, "profile": pid})
                times.append(time.perf_counter() - t)
                s = r.json()
            print(f"slider sample ({s['n_sample']} profiles + the selected one): "
                  + ", ".join(f"{x * 1000:.0f}" for x in times) + " ms at 0.8-5.6′; last: "
                  f"percentile {s['selected']['percentile']:.1f} ± "
                  f"{s['selected']['percentile_se']:.1f}")
            track_body = {"profile": pid, "system": {"n_lgs": 3, "noise_rad2": 2.0}}
            t_first_point, t_stream, points, tr = stream_track(c, track_body)
            print(f"percentile track streamed, 12 diameters × {tr['n_database']} profiles: "
                  f"first point ({points[0]['diameter_arcmin']:g}′) {t_first_point:.2f} s, "
                  f"answer {t_stream:.2f} s, {len(points)} points; percentiles "
                  + " ".join(f"{p:.0f}" for p in tr["percentile"]))
            t = time.perf_counter()
            r = c.post(f"{API}/databases/default/whatif/track", json=track_body, timeout=300)
            t_track = time.perf_counter() - t
            if r.status_code != 200:
                raise SystemExit(f"percentile track: HTTP {r.status_code}: {r.text}")
            same = all(r.json()[f] == tr[f] for f in ("total_nm", "percentile"))
            print(f"percentile track as JSON (the same server's second): {t_track:.2f} s; "
                  f"same answer as the stream: {same}")
            print(f"server peak RSS: {vm_hwm_mib(proc.pid):.0f} MiB (target 1024)")
    finally:
        proc.terminate()
        proc.wait(30)
    ref = reference_s()
    print(f"{REFERENCE}: {ref:.2f} s; machine now: {machine()}")
    print("  " + beside("track", t_stream, ref))
    print("  " + beside("first point", t_first_point, ref))
    print("  " + beside("release", t_release, ref))
    print("  " + beside("sample", float(np.median(times)), ref)
          + f" (median of {len(times)}; max {max(times):.3f} s)")
    print(json.dumps({"first_job_s": t_first, "second_job_s": t_second,
                      "release_s": t_release, "sample_ms": [round(x * 1000) for x in times],
                      "track_first_point_s": t_first_point, "track_stream_s": t_stream,
                      "track_json_s": t_track, "reference_s": ref}))
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
