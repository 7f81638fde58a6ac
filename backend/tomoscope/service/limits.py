"""The limits every request is held to, on the command line and in the web API alike.

The web service builds them from its settings (``TOMOSCOPE_*``); ``tomoscope tomo`` uses the
defaults, so the same body gets the same decision from both.
"""

from __future__ import annotations

from dataclasses import dataclass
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
    max_profiles_per_request: int = 100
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


DEFAULT_LIMITS = Limits()
