"""What every benchmark prints of the machine it ran on: one line, with the load average.

The benchmarks run as scripts from this folder (``python benchmarks/engine.py``), so they import
this module as ``common``.
"""

from __future__ import annotations

import os
import platform
from importlib.metadata import PackageNotFoundError, version


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``), else what the platform says."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load_average() -> tuple[float, float, float]:
    """The 1, 5 and 15 minute load averages (NaN where the system has none)."""
    try:
        return os.getloadavg()
    except (AttributeError, OSError):
        return (float("nan"),) * 3


def machine() -> str:
    """Architecture, processor, cores, Python, numpy and the load average now, e.g.
    ``x86_64 AMD EPYC 9R14 cpus=2 python=3.11.7 numpy=1.26.4 load=1.2,0.9,0.7``."""
    try:
        numpy = version("numpy")
    except PackageNotFoundError:
        numpy = "none"
    load = ",".join(f"{x:.1f}" for x in load_average())
    return (f"{platform.machine()} {cpu_model()} cpus={os.cpu_count()} "
            f"python={platform.python_version()} numpy={numpy} load={load}")
