"""The engine's warm-up in a served process: its kernels compiled (or loaded from numba's cache)
in a background thread at start, and the default database's tables made ahead, so that neither
the first what-if nor the first study pays them."""

from __future__ import annotations

import logging
import sys
import threading

from tomoscope.api.registry import DEFAULT_ID, DatabaseRegistry
from tomoscope.fourier import engine

log = logging.getLogger("tomoscope.api")

PRIME_ASTERISM_ARCMIN = 6.0
"""Widest asterism the engine is primed for at start: the what-if slider's and the percentile
track's right end."""


class EngineWarmUp:
    """The warm-up of one server: :attr:`warm` is set once it is over (done or failed)."""

    def __init__(self, registry: DatabaseRegistry) -> None:
        self.registry = registry
        self.warm = threading.Event()
        self.seconds: float | None = None
        """Seconds the compilation took (None until it is done)."""
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Start the warm-up thread (once)."""
        if self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="tomoscope-warm-up",
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.seconds = engine.warm_up()
            log.info("engine kernels ready in %.1f s", self.seconds)
            self._prime()
        except Exception as exc:  # the requests that need the engine will report it
            if sys.is_finalizing() or "after interpreter shutdown" in str(exc):
                log.info("engine warm-up stopped: the process is ending")
            else:
                log.warning("engine warm-up failed", exc_info=True)
        finally:
            self.warm.set()

    def _prime(self) -> None:
        """The default database's phase table and table memory made ahead (engine.prime), so
        that the first what-if over it does not pay them."""
        entry = self.registry.get(DEFAULT_ID)
        if entry is None:
            return
        seconds = engine.prime(entry.db.profiles.heights_m, entry.db.system, PRIME_ASTERISM_ARCMIN)
        log.info("engine primed for the default database in %.2f s", seconds)
