"""Database jobs: a bounded queue of error-database builds for other systems, kept on disk.

A job computes the error database of another system over the profiles of a served database. Its
id is a hash of everything the result depends on (profiles, system, asterisms, engine version), so
asking twice for the same thing returns the same job, and a finished one at once. Job records are
kept as JSON files beside their result; on restart, jobs that were queued or running are queued
again and resume from the chunks their build had finished (``workdir``).

What a stop at any instant (SIGKILL included) can leave in the state folder, and what a restart
does with it (:meth:`JobManager.restore`):

- temporary files of interrupted atomic writes (``.<name>.*.tmp``): removed, never served;
- a record saying ``queued`` or ``running``: the job is queued again; if its result file is
  complete (the stop came between writing the result and the record) it is done at once, if the
  result is damaged it is moved aside (``<name>.damaged``) and the job computed again;
- a record saying ``done`` whose result is missing or cut short: the job is ``failed`` with an
  error naming the file (a damaged file is moved aside), so asking again computes it anew;
- work folders of jobs that will not run again: removed.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import logging
import os
import shutil
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numba

from tomoscope import __version__, atomic
from tomoscope.api.changed import Changed, update
from tomoscope.api.engine_pool import Busy
from tomoscope.api.registry import SERVED_NAME, DatabaseEntry, DatabaseRegistry
from tomoscope.database import store
from tomoscope.database.build import build_cost
from tomoscope.database.for_system import build_for_system
from tomoscope.fourier import ENGINE_VERSION
from tomoscope.fourier.engine import Cancelled
from tomoscope.fourier.sizing import PROFILE_CHUNK
from tomoscope.fourier.system import SystemConfig
from tomoscope.service.admission import MemoryGate, Overloaded

log = logging.getLogger("tomoscope.api")


class JobStatus(StrEnum):
    """Where a job is: its records and answers carry the value (``"queued"``, ...)."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"
    CANCELLED = "cancelled"


ACTIVE = (JobStatus.QUEUED, JobStatus.RUNNING)
"""The statuses of a job that has not ended (it counts against the queue's bound)."""
TERMINAL = (JobStatus.DONE, JobStatus.FAILED, JobStatus.CANCELLED)
STORAGE_FULL = (errno.ENOSPC, errno.EDQUOT)
"""errno values of a write refused for want of space (answered 507 by the API)."""


class ShuttingDown(Exception):
    """The server is stopping: the build stops at its next chunk and resumes after a restart
    (not a cancellation, which ends the job: that is the engine's ``Cancelled``)."""



def eta_seconds(status: JobStatus, started: float | None, progress: float,
                now: float | None = None) -> float | None:
    """Seconds left of a running job at the progress rate since it started (None before any)."""
    if status != JobStatus.RUNNING or started is None or not 0 < progress < 1:
        return None
    elapsed = (time.time() if now is None else now) - started
    return max(0.0, elapsed * (1.0 - progress) / progress)

@dataclass
class Job:
    id: str
    database: str
    system: SystemConfig
    asterisms_arcmin: list[float]
    status: JobStatus = JobStatus.QUEUED
    progress: float = 0.0
    result_database: str | None = None
    error: str | None = None
    cached: bool = False
    created: float = field(default_factory=time.time)
    started: float | None = None
    finished: float | None = None
    cancel_event: threading.Event = field(default_factory=threading.Event, repr=False)
    changed: Changed = field(default_factory=Changed, repr=False)
    future: Future[None] | None = field(default=None, repr=False)

    def eta_s(self, now: float | None = None) -> float | None:
        """Seconds left, from the progress rate since the job started (None before any)."""
        return eta_seconds(self.status, self.started, self.progress, now)

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "status": self.status.value,
            "progress": self.progress,
            "database": self.database,
            "system": self.system.to_dict(),
            "asterisms_arcmin": list(self.asterisms_arcmin),
            "result_database": self.result_database,
            "error": self.error,
            "cached": self.cached,
            "created": self.created,
            "started": self.started,
            "finished": self.finished,
        }


def stored_file(directory: Path, db_id: str, prefix: str, suffix: str) -> Path | None:
    """The stored file of an id ``<prefix><alphanumerics>`` (a job result or an upload), if it
    exists; ids are never paths."""
    if not db_id.startswith(prefix) or not db_id[len(prefix):].isalnum():
        return None
    path = directory / f"{db_id}{suffix}"
    return path if path.is_file() else None


def remove_temporaries(directory: Path) -> list[Path]:
    """Delete the temporary files of interrupted atomic writes (``.<name>.*.tmp``) in a folder.

    :func:`tomoscope.atomic.atomic_write` (and the writers built on it) name them so; a
    process stopped between creating one and renaming it leaves it behind. Only call this
    before the service starts writing (at start-up): a running writer's file would go too.
    """
    removed = []
    for tmp in directory.glob(".*.tmp"):
        if tmp.is_file():
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    if removed:
        log.info("removed %d unfinished temporary file(s) in %s", len(removed), directory)
    return removed


JOB_CHUNK_SIZE = PROFILE_CHUNK
"""Profiles per chunk of a job's build, the engine's chunk: progress is reported, and
cancellation and shutdown are seen, after each (a fraction of a second on the default
database)."""
INTERACTIVE_EVALUATIONS = 50_000
"""Jobs of at most this many evaluations (profiles × asterisms; the default database at one or
a few diameters, seconds of work a user waits for) use every core; larger ones leave one."""


def _engine_threads(n_evaluations: int) -> None:
    """Run this thread's parallel engine loops on every core, or on all but one.

    A long build would keep every core busy for minutes; with all of them, the requests served
    meanwhile (reads, tomography) get a fraction of the machine and queue up. numba's thread
    count is per calling thread, so this sets the job worker's only.
    """
    # NUMBA_NUM_THREADS: the size of numba's pool (the CPU count unless set in the environment)
    n_threads = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    if n_evaluations > INTERACTIVE_EVALUATIONS:
        n_threads -= 1
    numba.set_num_threads(max(1, n_threads))


def result_name(source: str, system: SystemConfig, asterisms_arcmin: list[float]) -> str:
    """Name of a job's result database: its source and the system it was computed for, so that
    two results of one database never read alike in ``GET /databases``."""
    gs = ("NGS" if system.lgs_altitude_m is None
          else f"LGS at {system.lgs_altitude_m / 1000:g} km")
    ast = ", ".join(f"{a:g}" for a in asterisms_arcmin)
    return (f"{source} / {system.n_lgs} {gs}, Θ {ast}′, noise {system.noise_rad2:g} rad², "
            f"zenith {system.zenith_deg:g}°, L0 {system.outer_scale_m:g} m")


def job_id(entry: DatabaseEntry, system: SystemConfig, asterisms_arcmin: list[float]) -> str:
    """Hash of everything a job's result depends on (profiles, system, asterisms, versions)."""
    # The system's own asterism diameter does not enter the table (the asterisms list does).
    sysd = system.replace(asterism_diameter_arcmin=0.0).to_dict()
    key = json.dumps(
        {
            "profiles": entry.fingerprint,
            "system": sysd,
            "asterisms_arcmin": sorted(float(a) for a in asterisms_arcmin),
            "engine_version": ENGINE_VERSION,
        },
        sort_keys=True,
    )
    return hashlib.sha256(key.encode()).hexdigest()[:20]


class JobManager:
    """Jobs queued on one worker thread (each build spreads its own engine work), bounded."""

    def __init__(self, registry: DatabaseRegistry, state_dir: Path, queue_length: int) -> None:
        self.registry = registry
        self.jobs_dir = state_dir / "jobs"
        self.db_dir = state_dir / "databases"
        self.work_dir = state_dir / "work"
        for d in (self.jobs_dir, self.db_dir, self.work_dir):
            d.mkdir(parents=True, exist_ok=True)
        self.queue_length = queue_length
        self._jobs: dict[str, Job] = {}
        self._lock = threading.Lock()
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="tomoscope-job")
        self._stopping = threading.Event()
        self._suffix = store.default_database_path().suffix
        self.gate: MemoryGate | None = None
        """The server's memory gate: a job reserves its build's estimated memory in it while it
        runs."""

    # -- files -----------------------------------------------------------------------------------
    def result_id(self, jid: str) -> str:
        return f"job-{jid}"

    def result_path(self, jid: str) -> Path:
        return self.db_dir / f"{self.result_id(jid)}{self._suffix}"

    def resolve(self, db_id: str) -> tuple[Path, str] | None:
        """File of a job result id (``job-<hash>``), if it exists (:func:`stored_file`)."""
        path = stored_file(self.db_dir, db_id, "job-", self._suffix)
        return None if path is None else (path, "job")

    def _persist(self, job: Job) -> None:
        atomic.write_json_atomic(self.jobs_dir / f"{job.id}.json", job.to_dict())

    def _persist_or_log(self, job: Job) -> None:
        """:meth:`_persist` from the worker, where a failure (a full disk) must not leave the
        job in a state no one changes: the record in memory is right, the one on disk is an
        earlier state, which a restart resolves (an unfinished record runs again)."""
        try:
            self._persist(job)
        except OSError as exc:
            log.warning("job %s: its record could not be written (%s); kept in memory",
                        job.id, exc.strerror or exc)

    # -- life cycle ------------------------------------------------------------------------------
    def restore(self) -> list[str]:
        """Read job records from the state folder; queue again the unfinished ones.

        Returns the ids queued again (their builds resume from their finished chunks). Leftovers
        of a stop in the middle of a write are cleared first (see the module docstring).
        """
        for d in (self.jobs_dir, self.db_dir):
            remove_temporaries(d)
        resumed: list[str] = []
        for rec_path in sorted(self.jobs_dir.glob("*.json")):
            try:
                rec = json.loads(rec_path.read_text(encoding="utf-8"))
                job = Job(
                    id=str(rec["id"]),
                    database=str(rec["database"]),
                    system=SystemConfig.from_dict(rec["system"]),
                    asterisms_arcmin=[float(a) for a in rec["asterisms_arcmin"]],
                    status=JobStatus(str(rec["status"])),
                    progress=float(rec.get("progress", 0.0)),
                    result_database=rec.get("result_database"),
                    error=rec.get("error"),
                    created=float(rec.get("created", time.time())),
                    started=rec.get("started"),
                    finished=rec.get("finished"),
                )
            except (OSError, ValueError, KeyError, TypeError) as exc:
                log.warning("job record %s unreadable (%s): ignored", rec_path.name, exc)
                continue
            self._check_result(job)
            if job.status in ACTIVE:
                job.status, job.progress, job.started = JobStatus.QUEUED, 0.0, None
                self._jobs[job.id] = job
                job.future = self._executor.submit(self._run, job)
                resumed.append(job.id)
                log.info("job %s was unfinished at shutdown: queued again", job.id)
            else:
                self._jobs[job.id] = job
        for path in sorted(self.db_dir.glob(f"job-*{self._suffix}")):
            # every stored result is listed by GET /databases, loaded when asked for
            db_id = path.name[: -len(self._suffix)] if self._suffix else path.name
            if self.resolve(db_id) is not None:
                self.registry.list_stored(db_id, path, "job")
        for work in self.work_dir.iterdir():
            # Chunks of a job that is not running again would never be read: reclaim the space.
            if work.name in resumed:
                continue
            if work.is_dir():
                shutil.rmtree(work, ignore_errors=True)
            else:
                work.unlink(missing_ok=True)
        return resumed

    def _check_result(self, job: Job) -> None:
        """Reconcile a restored record with its result file (the record is written after it).

        An unfinished job's result is loaded in full (the stop may have come just after it was
        written); a done job's is checked by its header only, which finds a file cut short
        without reading every array at each start (the checksums are verified when it is
        loaded). Damaged files are renamed ``<name>.damaged`` so that they are never served.
        """
        path = self.result_path(job.id)
        if not path.is_file():
            if job.status == JobStatus.DONE:
                job.status, job.finished = JobStatus.FAILED, job.finished or time.time()
                job.error = f"result file {path.name} missing after restart; submit again"
                self._persist_or_log(job)
            return
        try:
            if job.status == JobStatus.DONE:
                store.read_header(path)
                return
            db = store.load_database(path, allow_stale=True)
        except (store.DatabaseError, OSError) as exc:
            reason = str(exc).replace(str(path), path.name)
            aside = path.with_name(path.name + ".damaged")
            os.replace(path, aside)
            log.warning("job %s: %s; moved aside to %s", job.id, reason, aside.name)
            if job.status == JobStatus.DONE:
                job.status, job.result_database = JobStatus.FAILED, None
                job.error = f"{reason}; submit again to compute it anew"
                self._persist_or_log(job)
            return
        if job.status in ACTIVE and not db.info.get("stale"):
            # Stopped after the result was written but before the record said so: it is done.
            self.registry.add(DatabaseEntry(self.result_id(job.id),
                                            result_name(job.database, job.system,
                                                        job.asterisms_arcmin),
                                            "job", db, path=path))
            job.status, job.progress = JobStatus.DONE, 1.0
            job.result_database = self.result_id(job.id)
            job.finished = job.finished or time.time()
            shutil.rmtree(self.work_dir / job.id, ignore_errors=True)
            self._persist_or_log(job)

    def shutdown(self) -> None:
        """Stop: queued jobs are not started, a running build stops at its next chunk (its
        record stays unfinished, so the next start resumes it from the chunks it kept)."""
        self._stopping.set()
        self._executor.shutdown(wait=False, cancel_futures=True)

    # -- requests --------------------------------------------------------------------------------
    def get(self, jid: str) -> Job | None:
        return self._jobs.get(jid)

    def submit(self, entry: DatabaseEntry, system: SystemConfig, asterisms: list[float]) -> Job:
        jid = job_id(entry, system, asterisms)
        with self._lock:
            job = self._jobs.get(jid)
            if job is not None and job.status in (*ACTIVE, JobStatus.DONE):
                if job.status == JobStatus.DONE:
                    job.cached = True
                return job
            job = Job(jid, entry.id, system, sorted(float(a) for a in asterisms))
            # The record is written before the job is kept or queued: a write that fails (a
            # full disk) raises to the client and leaves the queue as it was.
            if self.result_path(jid).is_file():
                # Computed by an earlier run of the server: the same request is answered at once.
                job.status, job.progress, job.cached = JobStatus.DONE, 1.0, True
                job.result_database = self.result_id(jid)
                job.finished = time.time()
                self._persist(job)
                self._jobs[jid] = job
                return job
            active = sum(1 for j in self._jobs.values() if j.status in ACTIVE)
            if active >= self.queue_length:
                raise Busy(
                    f"job queue full ({active} of {self.queue_length} queued or running)",
                    retry_after=10,
                )
            self._persist(job)
            self._jobs[jid] = job
            job.future = self._executor.submit(self._run, job)
            return job

    def cancel(self, jid: str) -> Job | None:
        job = self._jobs.get(jid)
        if job is None:
            return None
        if job.status in ACTIVE:
            job.cancel_event.set()
            if job.status == JobStatus.QUEUED and job.future is not None and job.future.cancel():
                self._finish(job, JobStatus.CANCELLED)
        return job

    # -- the work --------------------------------------------------------------------------------
    def _finish(self, job: Job, status: JobStatus, error: str | None = None) -> None:
        update(job, status=status, error=error, finished=time.time())
        self._persist_or_log(job)

    @contextlib.contextmanager
    def _reserved(self, job: Job, entry: DatabaseEntry) -> Iterator[None]:
        """The job's estimated memory (the engine's plan of its build) reserved in the memory
        gate; a job waits for room (the requests in flight finish in seconds) while it is not
        cancelled."""
        gate = self.gate
        if gate is None:
            yield
            return
        nbytes = build_cost(entry.db.profiles.heights_m, len(entry.db), job.system,
                            job.asterisms_arcmin, JOB_CHUNK_SIZE).bytes
        while True:
            held = gate.reserve(nbytes)
            try:
                held.__enter__()
                break
            except Overloaded:
                if self._stopping.is_set():
                    raise ShuttingDown() from None
                if job.cancel_event.is_set():
                    raise Cancelled() from None
                time.sleep(1.0)
        try:
            yield
        finally:
            held.__exit__(None, None, None)

    def _run(self, job: Job) -> None:
        entry = self.registry.get(job.database)
        _engine_threads(len(entry.db) * len(job.asterisms_arcmin) if entry is not None else 0)
        if self._stopping.is_set():
            return
        if job.cancel_event.is_set():
            self._finish(job, JobStatus.CANCELLED)
            return
        update(job, status=JobStatus.RUNNING, started=time.time())
        self._persist_or_log(job)
        try:
            if entry is None:
                raise LookupError(f"database {job.database!r} is no longer available")

            def progress(fraction: float) -> None:
                if self._stopping.is_set():
                    raise ShuttingDown()
                if job.cancel_event.is_set():
                    raise Cancelled()
                # The last few per cent are saving and registering the result.
                update(job, progress=round(0.95 * fraction, 4))

            workdir = self.work_dir / job.id
            with self._reserved(job, entry):
                db = build_for_system(entry.db, job.system, job.asterisms_arcmin, progress,
                                      workdir, JOB_CHUNK_SIZE)
            db.info.setdefault("derived_from", entry.id)
            db.info.setdefault("server_version", __version__)
            name = result_name(entry.name, job.system, job.asterisms_arcmin)
            db.info[SERVED_NAME] = name
            path = self.result_path(job.id)
            # stored, not deflated: the user waits for the write, and deflating costs most of it
            try:
                store.save_database(db, path, compress=False)
            except OSError as exc:
                if exc.errno not in STORAGE_FULL:
                    raise
                # nothing half-written is left (the atomic writer removed its file); the
                # chunks stay in the work folder, so submitting again resumes from them
                log.warning("job %s: result not stored: %s", job.id, exc.strerror)
                self._finish(job, JobStatus.FAILED,
                             f"the server's storage is full ({exc.strerror}): the result could "
                             "not be stored; submit again once space is freed")
                return
            self.registry.add(DatabaseEntry(self.result_id(job.id), name, "job", db, path=path))
            shutil.rmtree(workdir, ignore_errors=True)
            update(job, progress=1.0, result_database=self.result_id(job.id))
            self._finish(job, JobStatus.DONE)
        except Cancelled:
            self._finish(job, JobStatus.CANCELLED)
        except ShuttingDown:
            # The record still says running: the next start queues it again and resumes.
            log.info("job %s interrupted by the shutdown; it resumes at the next start", job.id)
        except Exception as exc:  # a job must end in a status the client can read
            log.exception("job %s failed", job.id)
            self._finish(job, JobStatus.FAILED, f"{type(exc).__name__}: {exc}")
