"""Work bounds against measurements: estimated and measured peak memory and time of engine calls.

Prints, for a set of systems and profiles (ordinary ones and the costly corners the bounds
exist for, scaled down to run here), the estimate of :mod:`tomoscope.service.bounds`, the peak
traced by tracemalloc and the wall time of ``tomographic_error`` (kernels compiled first), and
the time the estimate itself takes. The estimate must stay above the measurement.

    .venv/bin/python benchmarks/bounds.py
"""

from __future__ import annotations

import os
import platform
import time
import tracemalloc

import numpy as np

from tomoscope.fourier import SystemConfig, engine, tomographic_error
from tomoscope.service import bounds


def cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def clear_engine_caches() -> None:
    """Each case starts cold (its plans and phase tables built in the call, as for a new
    request): the engine's module caches are emptied."""
    for name in ("_NODES", "_PLANS", "_PHASES", "_SCRATCH"):
        getattr(engine, name).clear()


def grid(n: int, top: float) -> np.ndarray:
    return np.linspace(0.0, top, n)


CASES = [
    ("3 layers, reference system", grid(3, 12_000), SystemConfig(), 1),
    ("100 layers, reference system", grid(100, 24_750), SystemConfig(), 1),
    ("100 layers x 64 profiles", grid(100, 24_750), SystemConfig(), 64),
    ("100 layers x 1000 profiles, 4'", grid(100, 24_750),
     SystemConfig(asterism_diameter_arcmin=4.0), 1000),
    ("100 layers, 10'", grid(100, 24_750), SystemConfig(asterism_diameter_arcmin=10.0), 1),
    ("3 layers, pitch 2 cm", grid(3, 12_000), SystemConfig(dm_pitch_m=0.02), 1),
    ("layer 300 m under the LGS", np.array([0.0, 4000.0, 89_700.0]), SystemConfig(), 1),
    ("NGS 10', 200 layers to 100 km", grid(200, 100_000),
     SystemConfig(lgs_altitude_m=None, asterism_diameter_arcmin=10.0), 1),
    ("5 LGS (general kernel), 100 layers", grid(100, 24_750), SystemConfig(n_lgs=5), 16),
    ("24 LGS, 10 layers", grid(10, 20_000), SystemConfig(n_lgs=24), 1),
    ("7 LGS x 2400 profiles, 1-6' (pooled)", grid(100, 24_750), SystemConfig(n_lgs=7), 2400,
     [1.0, 3.0, 6.0]),
]


def main() -> None:
    print(f"machine: {os.cpu_count()} cpus, {cpu_model()}")
    rng = np.random.default_rng(0)
    tomographic_error(grid(3, 1e4), np.full((1, 3), 1e-13))  # compile the kernels
    tomographic_error(grid(3, 1e4), np.full((16, 3), 1e-13))
    tomographic_error(grid(3, 1e4), np.full((16, 3), 1e-13), SystemConfig(n_lgs=5))
    tomographic_error(grid(3, 1e4), np.full((1, 3), 1e-13), SystemConfig(n_lgs=5))
    print(f"{'case':38s} {'est MiB':>9s} {'peak MiB':>9s} {'est s':>8s} {'meas s':>8s} "
          f"{'estimate µs':>11s}")
    worst_mem = worst_time = 0.0
    for name, h, system, n, *more in CASES:
        ast = np.array(more[0]) if more else None
        j = rng.uniform(0.5e-14, 2e-13, size=(n, h.size))
        t0 = time.perf_counter()
        est = bounds.estimate(h, system, ast, n_profiles=n)
        t_est = time.perf_counter() - t0
        clear_engine_caches()
        t0 = time.perf_counter()
        tomographic_error(h, j, system, ast)
        secs = time.perf_counter() - t0
        clear_engine_caches()
        tracemalloc.start()
        tomographic_error(h, j, system, ast)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        worst_mem = max(worst_mem, peak / est.bytes)
        worst_time = max(worst_time, secs / est.seconds)
        print(f"{name:38s} {est.bytes / 2**20:9.1f} {peak / 2**20:9.1f} {est.seconds:8.3f} "
              f"{secs:8.3f} {t_est * 1e6:11.0f}")
    print(f"largest measured/estimated: memory {worst_mem:.2f}, time {worst_time:.2f} "
          "(both must stay below 1)")


if __name__ == "__main__":
    main()
