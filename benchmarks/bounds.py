"""Work bounds against measurements: the engine's own estimate of a call's peak memory and time
(``tomoscope.fourier.plan``, the numbers admission compares with the limits) against the peak
traced by tracemalloc and the wall time of the call.

The grid covers the dashboard's what-if sliders (1-12 guide stars, 0.5, 2 and 6′, zenith 0-60°,
LGS at 60 and 90 km and NGS) on a stratified sample of the shipped database, the percentile track
(the whole database at twelve diameters), single profiles as ``POST /tomography`` gets them,
and the builds an upload and ``tomoscope build`` start. Each case runs cold (the engine's
caches emptied, as for a new request): once under tracemalloc for the memory, once for the
time. The time estimate is scaled to this machine now by the engine's own recent calls
(``machine_speed``), first set by the warm-up's measure (``warmup.measure_speed``, which also
measures each number of stars' per-call fixed cost): the factor in force is printed with each
case, and the machine's load.

    PYTHONPATH=backend python benchmarks/bounds.py [--quick]

The ratios measured / estimated must lie in [0.5, 1.0] for memory and [0.2, 1.0] for time.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from common import machine
from tomoscope.fourier import SystemConfig, levels, phase, plan, scratch, tomographic_error


def load() -> str:
    try:
        return open("/proc/loadavg").read().split(" ")[0]
    except OSError:
        return "?"


def cold() -> None:
    """The engine's module caches emptied: the call makes its plans, tables and buffers."""
    levels.NODES.clear()
    levels.PLANS.clear()
    phase.PHASES.clear()
    scratch.SCRATCH.clear()


def on_grid(h: np.ndarray, j: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Profiles J (n, len(h)) on another altitude grid: the cumulative J, linear between the
    layers, differenced at the midpoints of ``grid`` (the total is kept)."""
    edges = np.concatenate([[-np.inf], 0.5 * (grid[1:] + grid[:-1]), [np.inf]])
    c = np.concatenate([np.zeros((j.shape[0], 1)), np.cumsum(j, axis=1)], axis=1)
    at = np.concatenate([[h[0] - 1.0], h])  # the cumulative J is 0 below the first layer
    cum = np.stack([np.interp(np.clip(edges, at[0], at[-1]), at, row) for row in c])
    return np.maximum(np.diff(cum, axis=1), 0.0)


def measure(fn: Callable[[], Any]) -> tuple[int, float]:
    """(tracemalloc peak, wall seconds) of ``fn``, each of a cold run."""
    cold()
    tracemalloc.start()
    try:
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    cold()
    t0 = time.perf_counter()
    fn()
    return peak, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="a quarter of the slider grid, and the three-star track only")
    args = ap.parse_args()
    from tomoscope.database.build import build_cost, build_database
    from tomoscope.database.store import default_database_path, load_database

    print(f"machine: {machine()}")
    db = load_database(default_database_path())
    h, J = db.profiles.heights_m, db.profiles.cn2dh
    rng = np.random.default_rng(0)
    # kernels compiled, and the engine's speed factor measured as a server's warm-up does
    from tomoscope.fourier.warmup import measure_speed

    tomographic_error(h, J[:64], SystemConfig(n_lgs=6), [2.0])
    print(f"speed factor after warm-up: {measure_speed():.2f} (measured / nominal time; "
          "per number of stars: " + ", ".join(f"{k} {plan.speed_factor(k):.2f}"
                                              for k in range(1, 13)) + ")")
    print("per-call fixed cost measured at warm-up, ms: " + ", ".join(
        f"{k} {1e3 * plan.fixed_seconds(k):.1f}" for k in range(1, 13)))
    print("and of one profile (the node kernel), ms: " + ", ".join(
        f"{k} {1e3 * plan.fixed_seconds(k, serial=True):.1f}" for k in range(1, 13)))

    cases: list[tuple[str, Callable[[], Any], Any, int]] = []
    sample = np.sort(rng.choice(len(db), 385, replace=False))
    stars = (1, 2, 3, 4, 5, 6, 7, 8, 10, 12)
    grid = [(k, a, z, lgs) for k in stars for a in (0.5, 6.0) for z in (0.0, 60.0)
            for lgs in (90e3, None)]
    grid += [(k, 2.0, z, 90e3) for k in stars for z in (0.0, 60.0)]
    grid += [(k, 3.0, 30.0, 60e3) for k in (3, 6, 12)]
    if args.quick:
        grid = grid[::4]
    for k, a, z, lgs in grid:
        s = SystemConfig(n_lgs=k, zenith_deg=z, lgs_altitude_m=lgs)
        name = f"sample 385, {k:2d} {'NGS' if lgs is None else 'LGS'}, {a:g}', {z:g} deg"
        if lgs == 60e3:
            name = name.replace("LGS", "LGS60")
        cases.append((name, lambda s=s, a=a: tomographic_error(h, J[sample], s, [a]),
                      lambda s=s, a=a: plan.plan_call(h, s, [a], 385).cost(), k))
    track = list(np.round(np.linspace(0.5, 6.0, 12), 3))
    for k in (3,) if args.quick else (3, 7):
        s = SystemConfig(n_lgs=k)
        cases.append((f"track {len(db)} x 12, {k} LGS", lambda s=s: tomographic_error(
            h, J, s, track), lambda s=s: plan.plan_call(h, s, track, len(db)).cost(), k))
    for name, hp, s in (
        ("one profile, 35 layers", np.linspace(0, 20e3, 35), SystemConfig()),
        ("one profile, 1000 layers", np.linspace(0, 25e3, 1000), SystemConfig()),
        ("one profile, 12 LGS 6'", np.linspace(0, 20e3, 35),
         SystemConfig(n_lgs=12, asterism_diameter_arcmin=6.0)),
        ("one profile, pitch 0.1 m", np.linspace(0, 20e3, 35), SystemConfig(dm_pitch_m=0.1)),
        ("one profile, layer 1 km under the LGS", np.array([0.0, 5e3, 89e3]), SystemConfig()),
    ):
        jp = np.abs(rng.normal(1e-13, 3e-14, hp.size)) / hp.size * 10
        cases.append((name, lambda hp=hp, jp=jp, s=s: tomographic_error(hp, jp, s),
                      lambda hp=hp, s=s: plan.plan_call(hp, s, None, 1).cost(), s.n_lgs))
    # builds: an upload's (its errors at once) and a command's, of measured-like profiles: the
    # shipped database's, put on the upload's altitude grid with their integrated J kept
    import pandas as pd

    from tomoscope.atmosphere.profileset import ProfileSet

    for n, L, k in ((300, 100, 6), (3000, 50, 6), (2000, 200, 3)):
        hp = np.linspace(0.0, 24e3, L)
        rows = np.sort(rng.choice(len(db), n, replace=False))
        jp = on_grid(h, J[rows], hp)
        meta = pd.DataFrame({"id": [f"p{i}" for i in range(n)], "time": [""] * n,
                             "night": [""] * n, "source": ["bench"] * n})
        ps = ProfileSet(heights_m=hp, cn2dh=jp, meta=meta)
        s = SystemConfig(n_lgs=k)
        ast = [1.0, 2.0, 4.0]
        cases.append((f"build {n} x {L} layers, {k} LGS, 3 asterisms",
                      lambda ps=ps, s=s, ast=ast: build_database(ps, s, ast, comparisons=False),
                      lambda hp=hp, n=n, s=s, ast=ast: build_cost(hp, n, s, ast), k))

    print("mem, time: measured / estimated; speed: the factor of measured over nominal time in "
          "force for the case's number of stars (estimates are twice the fixed cost plus "
          "the nominal work times it)")
    print(f"{'case':44s} {'est MiB':>8s} {'peak MiB':>8s} {'mem':>5s} {'est s':>7s} "
          f"{'meas s':>7s} {'time':>5s} {'speed':>5s} {'load':>5s}")
    mem_r: list[float] = []
    time_r: list[float] = []
    for name, run, estimate, n_stars in cases:
        factor = plan.speed_factor(n_stars)
        est = estimate()
        peak, secs = measure(run)
        mr, tr = peak / est.bytes, secs / est.seconds
        mem_r.append(mr)
        time_r.append(tr)
        flag = "" if 0.5 <= mr <= 1.0 and 0.2 <= tr <= 1.0 else "  <-- out of range"
        print(f"{name:44s} {est.bytes / 2**20:8.1f} {peak / 2**20:8.1f} {mr:5.2f} "
              f"{est.seconds:7.3f} {secs:7.3f} {tr:5.2f} {factor:5.2f} {load():>5s}{flag}",
              flush=True)
    print(f"{len(cases)} cases; measured/estimated memory {min(mem_r):.2f}-{max(mem_r):.2f}, "
          f"time {min(time_r):.2f}-{max(time_r):.2f} (must lie in [0.5, 1.0] and [0.2, 1.0]); "
          f"out of range: memory {sum(not 0.5 <= r <= 1.0 for r in mem_r)}, "
          f"time {sum(not 0.2 <= r <= 1.0 for r in time_r)}; load {load()}")


if __name__ == "__main__":
    main()
