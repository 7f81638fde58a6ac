"""What the benchmarks share: the line that describes the machine (with the load average), a
process's memory as Linux counts it, and a ``tomoscope serve`` of their own to measure.

The benchmarks run as scripts from this folder (``python benchmarks/engine.py``), so they import
this module as ``common``.
"""

from __future__ import annotations

import os
import platform
import socket
import subprocess
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import httpx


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


def process_memory_bytes(pid: int, field: str) -> int | None:
    """A memory figure of process ``pid`` from ``/proc/PID/status`` in bytes: ``VmHWM`` (its
    peak resident set), ``VmRSS`` (resident now), ``RssAnon`` (resident, not file pages); None
    where the system has no such file or field."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def free_port() -> int:
    """A TCP port free on the loopback interface now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve_command(port: int, state_dir: Path, log_level: str, db: Path | None = None) -> list[str]:
    """``tomoscope serve`` in a process of its own (clients in the benchmark's interpreter would
    share the server's GIL), on ``port`` with its state in ``state_dir``."""
    cmd = [sys.executable, "-c", "import sys; from tomoscope.cli.main import main; "
           "sys.exit(main(sys.argv[1:]))", "serve", "--port", str(port), "--state-dir",
           str(state_dir), "--log-level", log_level]
    return cmd if db is None else [*cmd, "--db", str(db)]


def wait_until_serving(base: str, proc: subprocess.Popen[bytes], log: Path | None = None) -> None:
    """Return once ``GET /api/v1/health`` answers at ``base``; if the server process ends first,
    its log (when it has one) goes to stderr and the benchmark stops."""
    while True:
        try:
            httpx.get(f"{base}/api/v1/health", timeout=2)
            return
        except httpx.TransportError:
            if proc.poll() is not None:
                if log is not None:
                    sys.stderr.write(log.read_text(errors="replace"))
                raise SystemExit("the server did not start") from None
            time.sleep(0.1)
