"""TipTop companion jobs (:mod:`tomoscope.service.tiptop`): one TipTop run per profile, asterism
and band, queued on one thread and kept in memory (nothing to restore: a run is asked again)."""

from __future__ import annotations

import hashlib
import json
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from tomoscope.api.changed import Changed, update
from tomoscope.api.engine_pool import Busy
from tomoscope.api.jobs import ACTIVE, JobStatus, eta_seconds

log = logging.getLogger("tomoscope.api")

@dataclass
class TipTopJob:
    """One TipTop run (:mod:`tomoscope.service.tiptop`): the budget of one profile."""

    id: str
    database: str
    profile: str
    asterism_arcmin: float
    science_wavelength_m: float
    status: JobStatus = JobStatus.QUEUED
    progress: float = 0.0
    result: dict[str, Any] | None = None
    error: str | None = None
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    changed: Changed = field(default_factory=Changed, repr=False)

    def eta_s(self, now: float | None = None) -> float | None:
        """Seconds left, from the progress rate since the job started (None before any)."""
        return eta_seconds(self.status, self.started, self.progress, now)

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "status": self.status.value, "progress": self.progress,
                "database": self.database, "profile": self.profile,
                "asterism_arcmin": self.asterism_arcmin,
                "science_wavelength_m": self.science_wavelength_m, "result": self.result,
                "error": self.error, "created": self.created, "started": self.started,
                "finished": self.finished}


class TipTopJobs:
    """TipTop runs queued on one thread (TipTop uses the cores itself), kept in memory and
    answered at once when asked again (the id is a hash of the inputs)."""

    def __init__(self, queue_length: int = 8) -> None:
        self.queue_length = queue_length
        self._jobs: dict[str, TipTopJob] = {}
        self._lock = threading.Lock()
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="tomoscope-tiptop")

    @staticmethod
    def job_id(*parts: Any) -> str:
        text = json.dumps(parts, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def get(self, jid: str) -> TipTopJob | None:
        return self._jobs.get(jid)

    def submit(self, job: TipTopJob,
               work: Callable[[Callable[[float], None]], dict[str, Any]]) -> TipTopJob:
        """Queue ``work(progress)`` for ``job`` (or return the job of the same id)."""
        with self._lock:
            known = self._jobs.get(job.id)
            if known is not None and known.status in (*ACTIVE, JobStatus.DONE):
                return known
            active = sum(1 for j in self._jobs.values() if j.status in ACTIVE)
            if active >= self.queue_length:
                raise Busy(f"TipTop queue full ({active} of {self.queue_length} queued or "
                           "running)", retry_after=30)
            self._jobs[job.id] = job
        self._executor.submit(self._run, job, work)
        return job

    def _run(self, job: TipTopJob,
             work: Callable[[Callable[[float], None]], dict[str, Any]]) -> None:
        update(job, status=JobStatus.RUNNING, started=time.time())
        try:
            result = work(lambda f: update(job, progress=round(min(max(f, 0.0), 0.99), 4)))
            update(job, result=result, progress=1.0, status=JobStatus.DONE, finished=time.time())
        except Exception as exc:  # a job must end in a status the client can read
            log.exception("TipTop job %s failed", job.id)
            update(job, status=JobStatus.FAILED, error=f"{type(exc).__name__}: {exc}",
                      finished=time.time())

    def shutdown(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)
