"""The limits requests are held to: the web server's, and on the command line the machine's.

The web service builds them from its settings (``TOMOSCOPE_*``, :meth:`Limits.from_settings`).
A command (``tomoscope tomo``, ``build``, ``import``, ``report``) runs on the user's own machine:
its limits are the machine's (:meth:`Limits.for_machine`: the memory available now, no limit on
the number of profiles or on the time), which ``TOMOSCOPE_MAX_REQUEST_MEMORY_BYTES``,
``TOMOSCOPE_MAX_REQUEST_SECONDS`` or the command's ``--max-memory``/``--max-seconds`` override.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace
from typing import Any

from tomoscope.fourier.system import MAX_ASTERISM_ARCMIN

GIB = 1024**3
MIB = 1024**2


@dataclass(frozen=True)
class Limits:
    """Hard limits of one request (docs/api.md, "Limits").

    ``max_request_bytes`` and ``max_request_seconds`` bound the *estimated* memory and time of
    the work a request asks for (see :mod:`tomoscope.service.bounds`), checked before anything
    is allocated. ``memory_ceiling_bytes`` is the most a server process may hold: a request is
    admitted only while the process' resident memory plus the estimates of the work in flight
    stays under it.
    """

    max_layers: int = 1000
    max_profiles_per_request: int | None = 100
    """None: no limit (the command line's)."""
    max_asterism_arcmin: float = MAX_ASTERISM_ARCMIN
    max_asterisms: int = 32
    max_request_bytes: int = 512 * MIB
    max_request_seconds: float = 20.0
    max_job_seconds: float = 3600.0
    memory_ceiling_bytes: int = 2 * GIB

    @classmethod
    def from_settings(cls, settings: Any) -> Limits:
        """The limits of a web service's settings (``tomoscope.api.settings.Settings``)."""
        return cls(
            max_layers=settings.max_layers,
            max_profiles_per_request=settings.max_profiles_per_request,
            max_asterism_arcmin=settings.max_asterism_arcmin,
            max_asterisms=settings.max_asterisms,
            max_request_bytes=settings.max_request_memory_bytes,
            max_request_seconds=settings.max_request_seconds,
            max_job_seconds=settings.max_job_seconds,
            memory_ceiling_bytes=settings.memory_ceiling_bytes,
        )


    @classmethod
    def for_machine(cls, max_memory_bytes: int | None = None,
                    max_seconds: float | None = None) -> Limits:
        """The command line's limits: the memory this machine has available now (less an
        eighth for everything else), no count or time limit; ``TOMOSCOPE_MAX_REQUEST_*`` and
        the arguments (the command's flags) override them."""
        available = available_bytes()
        mem = int(available * 7 // 8) if available else 8 * GIB
        env_mem = os.environ.get("TOMOSCOPE_MAX_REQUEST_MEMORY_BYTES")
        env_s = os.environ.get("TOMOSCOPE_MAX_REQUEST_SECONDS")
        if env_mem:
            mem = int(float(env_mem))
        secs = float(env_s) if env_s else math.inf
        if max_memory_bytes is not None:
            mem = int(max_memory_bytes)
        if max_seconds is not None:
            secs = float(max_seconds)
        return replace(cls(), max_profiles_per_request=None, max_request_bytes=mem,
                       max_request_seconds=secs, max_job_seconds=secs,
                       memory_ceiling_bytes=max(mem, available or mem))


def available_bytes() -> int:
    """Memory available to a new process now (Linux ``MemAvailable``, within a cgroup's limit
    when there is one); 0 where it cannot be read."""
    avail = 0
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        return 0
    try:
        with open("/sys/fs/cgroup/memory.max", encoding="ascii") as fh:
            raw = fh.read().strip()
        if raw != "max":
            with open("/sys/fs/cgroup/memory.current", encoding="ascii") as fh:
                used = int(fh.read().strip())
            avail = min(avail, max(int(raw) - used, 0))
    except (OSError, ValueError):
        pass
    return avail


DEFAULT_LIMITS = Limits()
"""The web server's default limits."""
