"""`tomoscope warm-up` leaves every kernel of the engine's default path in numba's disk cache."""

from __future__ import annotations

import subprocess
import sys

from tomoscope.fourier.engine import ENGINE_KERNELS, _cached_on_disk


def test_warm_up_caches_every_default_path_kernel() -> None:
    done = subprocess.run([sys.executable, "-m", "tomoscope.cli.main", "warm-up"],
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    assert "compiled and cached" in done.stdout
    missing = [k.__name__ for k in ENGINE_KERNELS if not _cached_on_disk(k)]
    assert not missing, f"not in numba's disk cache after warm-up: {missing}"
