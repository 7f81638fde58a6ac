"""`tomoscope warm-up` leaves every kernel of the engine's default path in numba's disk cache."""

from __future__ import annotations

import subprocess
import sys

from tomoscope.fourier.warmup import ENGINE_KERNELS, WARM_EVEN, WARM_ODD, cached_on_disk


def test_warm_up_caches_every_default_path_kernel() -> None:
    done = subprocess.run([sys.executable, "-m", "tomoscope.cli.main", "warm-up"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    assert "compiled and cached" in done.stdout
    total = len(WARM_EVEN) + len(WARM_ODD)
    # off a terminal, one line per step: every step reported, in order
    steps = [line for line in done.stderr.splitlines() if "tomoscope warm-up: [" in line]
    assert [s.split("[", 1)[1].split("]", 1)[0] for s in steps] == [
        f"{k}/{total}" for k in range(1, total + 1)], done.stderr
    missing = [k.__name__ for k in ENGINE_KERNELS if not cached_on_disk(k)]
    assert not missing, f"not in numba's disk cache after warm-up: {missing}"
