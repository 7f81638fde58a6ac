"""Building an error database: the engine over every profile, in chunks, resumable, on any executor.

The profiles are split into chunks of ``chunk_size`` rows. Each chunk is one task for the
executor (in process, a process pool, or a Dask cluster); each finished chunk is written at once,
atomically, into a resume directory (``workdir``), beside a manifest holding the SHA-256 of every
input (profiles, system, asterisms, engine version, tolerance, chunking). Running the same build
again reads the finished chunks and computes only the rest; when the manifest does not match the
inputs the old chunks are deleted and the build starts over, and the ``log`` callback says so.

Results are written by the calling process only, so Dask workers need no shared file system.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import json
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope import __version__
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
from tomoscope.atomic import atomic_write
from tomoscope.database.model import ComparisonProfile, ErrorDatabase, ErrorTable
from tomoscope.fourier import ENGINE_VERSION, tomographic_error
from tomoscope.fourier.system import SystemConfig

ProgressCallback = Callable[[int, int], None]
"""``progress(done, total)``: profiles finished so far and in all (resumed chunks count as done).
An exception raised by the callback aborts the build (finished chunks stay for a resume)."""
LogCallback = Callable[[str], None]

DEFAULT_CHUNK_SIZE = 1024
"""Profiles per task: the engine's own chunk, so that its per-call work (χ tables, the refined
subsets' lanes) is amortised (10 691 × 3 in 256-profile tasks took 30 % longer), while an
interrupted build loses a fraction of a second and two workers stay balanced on 11 tasks."""

def engine_default_rtol() -> float:
    """The engine's own default relative tolerance (a build uses it unless told otherwise)."""
    return float(inspect.signature(tomographic_error).parameters["rtol"].default)

MANIFEST_NAME = "manifest.json"
_MANIFEST_FORMAT = "tomoscope-build-partial"
_RESULT_KINDS = ("total_nm", "tomography_nm", "noise_nm", "rel_error_estimate")


# ---------------------------------------------------------------------------------------------
# the unit of work
# ---------------------------------------------------------------------------------------------
def evaluate_chunk(
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    system: dict[str, Any],
    asterisms_arcmin: NDArray[np.float64],
    rtol: float | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Engine errors of one chunk of profiles: arrays (n, A) keyed by :data:`_RESULT_KINDS`.

    A module-level function of plain arguments (the system as its dict) so it pickles to pool
    processes and Dask workers.
    """
    sysc = SystemConfig.from_dict(system)
    res = (tomographic_error(heights_m, cn2dh, sysc, asterisms_arcmin) if rtol is None
           else tomographic_error(heights_m, cn2dh, sysc, asterisms_arcmin, rtol=rtol))
    return {k: np.asarray(getattr(res, k), dtype=np.float64) for k in _RESULT_KINDS}


@dataclass(frozen=True)
class _Task:
    index: int
    start: int
    stop: int


# ---------------------------------------------------------------------------------------------
# executors
# ---------------------------------------------------------------------------------------------
class ChunkExecutor(Protocol):
    """Runs chunk tasks and yields ``(task index, result)`` in completion order."""

    name: str

    def run(self, fn: Callable[..., Any],
            tasks: Sequence[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]: ...

    def close(self) -> None: ...


class InProcessExecutor:
    """Evaluates chunks one after the other in the calling process (the engine may thread)."""

    name = "in-process"

    def run(self, fn: Callable[..., Any],
            tasks: Sequence[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]:
        for index, args in tasks:
            yield index, fn(*args)

    def close(self) -> None:
        pass


class FuturesExecutor:
    """Chunks on a :class:`concurrent.futures.Executor` (by default a process pool of ``workers``).

    Processes are started with ``spawn`` unless ``mp_context`` says otherwise: forking a process
    that holds threads (a web server, numba's thread pool) can deadlock the child.
    """

    def __init__(self, workers: int | None = None, *, executor: Executor | None = None,
                 mp_context: str = "spawn") -> None:
        if executor is None:
            import multiprocessing

            if workers is not None and workers < 1:
                raise ValueError(f"workers: must be >= 1, got {workers}")
            executor = ProcessPoolExecutor(max_workers=workers,
                                           mp_context=multiprocessing.get_context(mp_context))
            self._owned = True
            self.name = f"process-pool({workers or os.cpu_count()})"
        else:
            self._owned = False
            self.name = type(executor).__name__
        self.executor = executor

    def run(self, fn: Callable[..., Any],
            tasks: Sequence[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]:
        futures: dict[Future[Any], int] = {self.executor.submit(fn, *args): index
                                           for index, args in tasks}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        if self._owned:
            self.executor.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """Chunks on a Dask distributed cluster, given its scheduler address or a ``Client``.

    Workers must have tomoscope installed (they import :func:`evaluate_chunk`). Each task's
    profiles travel with it, so workers need no access to the input files.
    """

    def __init__(self, scheduler: str | None = None, *, client: Any = None,
                 timeout_s: float = 30.0) -> None:
        import distributed

        self._distributed = distributed
        if client is None:
            if not scheduler:
                raise ValueError("scheduler: give a scheduler address such as tcp://host:8786")
            try:
                client = distributed.Client(scheduler, timeout=timeout_s)
            except OSError as exc:
                raise ConnectionError(f"scheduler: cannot connect to {scheduler}: {exc}") from exc
            self._owned = True
        else:
            self._owned = False
        self.client = client
        self.name = f"dask({client.scheduler.address})"

    def run(self, fn: Callable[..., Any],
            tasks: Sequence[tuple[int, tuple[Any, ...]]]) -> Iterator[tuple[int, Any]]:
        futures = {}
        for index, args in tasks:
            # pure=False: a chunk must really be computed, never served from another build's key
            fut = self.client.submit(fn, *args, pure=False, key=f"tomoscope-chunk-{index}-"
                                     f"{os.getpid()}-{time.monotonic_ns()}")
            futures[fut.key] = (index, fut)
        try:
            for fut in self._distributed.as_completed([f for _, f in futures.values()]):
                yield futures[fut.key][0], fut.result()
        finally:
            for _, fut in futures.values():
                fut.cancel()

    def close(self) -> None:
        if self._owned:
            self.client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None) -> ChunkExecutor:
    """The executor for CLI-style options: Dask if ``scheduler``, a pool if ``workers`` > 1."""
    if scheduler:
        if workers is not None:
            raise ValueError("workers: give either a number of workers or a scheduler, not both")
        return DaskExecutor(scheduler)
    if workers is not None and workers > 1:
        return FuturesExecutor(workers)
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    return InProcessExecutor()


def _as_chunk_executor(executor: Any) -> tuple[ChunkExecutor, bool]:
    """Wrap what the caller gave; returns (executor, whether we must close it)."""
    if executor is None:
        return InProcessExecutor(), True
    if isinstance(executor, (InProcessExecutor, FuturesExecutor, DaskExecutor)):
        return executor, False
    if isinstance(executor, Executor):
        return FuturesExecutor(executor=executor), False
    if type(executor).__module__.startswith("distributed") and hasattr(executor, "submit"):
        return DaskExecutor(client=executor), False
    if hasattr(executor, "run") and hasattr(executor, "close"):
        return executor, False
    raise TypeError(f"executor: unsupported {type(executor).__name__}; give a ChunkExecutor, a "
                    "concurrent.futures.Executor or a distributed.Client")


# ---------------------------------------------------------------------------------------------
# resume directory
# ---------------------------------------------------------------------------------------------
def inputs_digest(profiles: ProfileSet, system: SystemConfig, asterisms_arcmin: ArrayLike,
                  *, chunk_size: int, rtol: float) -> str:
    """SHA-256 of everything a build's numbers depend on (and of the chunking)."""
    h = hashlib.sha256()
    for a in (profiles.heights_m, profiles.cn2dh, np.asarray(asterisms_arcmin, dtype=np.float64)):
        arr = np.ascontiguousarray(a, dtype=np.float64)
        h.update(f"{arr.shape}".encode())
        h.update(arr.tobytes())
    h.update("\0".join(profiles.ids.tolist()).encode())
    h.update(json.dumps({"system": system.to_dict(), "engine": ENGINE_VERSION,
                         "chunk_size": chunk_size, "rtol": rtol}, sort_keys=True).encode())
    return h.hexdigest()


def _chunk_path(workdir: Path, index: int) -> Path:
    return workdir / f"chunk-{index:05d}.npz"


class _ResumeDir:
    """The resume directory: manifest + one ``chunk-NNNNN.npz`` per finished chunk."""

    def __init__(self, workdir: Path, digest: str, manifest: dict[str, Any], log: LogCallback):
        self.workdir = workdir
        self.digest = digest
        self.manifest = manifest
        self.log = log

    def prepare(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        path = self.workdir / MANIFEST_NAME
        old = None
        if path.exists():
            try:
                old = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                old = None
        if isinstance(old, dict) and old.get("inputs_sha256") == self.digest:
            return
        stale = sorted(self.workdir.glob("chunk-*.npz"))
        if old is not None or stale:
            self.log(f"resume directory {self.workdir} holds a build of different inputs "
                     f"({len(stale)} chunks): starting over")
        for p in stale:
            p.unlink()
        with atomic_write(path) as fh:
            fh.write(json.dumps(self.manifest, indent=1, sort_keys=True).encode("utf-8"))

    def load(self, task: _Task, n_ast: int) -> dict[str, NDArray[np.float64]] | None:
        path = _chunk_path(self.workdir, task.index)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                ok = (str(z["inputs_sha256"]) == self.digest
                      and int(z["start"]) == task.start and int(z["stop"]) == task.stop)
                out = {k: np.asarray(z[k], dtype=np.float64) for k in _RESULT_KINDS}
        except Exception as exc:  # any damage: recompute the chunk rather than trust it
            self.log(f"{path}: unreadable ({exc}); computing it again")
            return None
        if not ok or any(a.shape != (task.stop - task.start, n_ast) for a in out.values()):
            self.log(f"{path}: does not belong to this build; computing it again")
            return None
        return out

    def store(self, task: _Task, result: dict[str, NDArray[np.float64]]) -> None:
        members: dict[str, Any] = {"inputs_sha256": np.array(self.digest),
                                   "start": np.array(task.start), "stop": np.array(task.stop),
                                   **result}
        with atomic_write(_chunk_path(self.workdir, task.index)) as fh:
            np.savez(fh, **members)


# ---------------------------------------------------------------------------------------------
# the build
# ---------------------------------------------------------------------------------------------
def build_database(
    profiles: ProfileSet,
    system: SystemConfig | None = None,
    asterisms_arcmin: ArrayLike = (1.0, 2.0, 4.0),
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    executor: Any = None,
    progress: ProgressCallback | None = None,
    workdir: str | os.PathLike[str] | None = None,
    comparisons: bool = True,
    rtol: float | None = None,
    log: LogCallback | None = None,
    inputs: dict[str, Any] | None = None,
) -> ErrorDatabase:
    """Compute the tomographic error of every profile at every asterism diameter.

    Parameters
    ----------
    profiles : the profiles (one altitude grid), J in m^(1/3).
    system : the AO system (default: the reference system, DESIGN.md section 2).
    asterisms_arcmin : asterism diameters Θ in arcmin, e.g. ``(1, 2, 4)``.
    chunk_size : profiles per task.
    executor : ``None`` (in process), a :class:`ChunkExecutor` (see :func:`make_executor`), a
        :class:`concurrent.futures.Executor` or a ``distributed.Client``. Executors given here
        are not shut down by the build.
    progress : :data:`ProgressCallback`, called after every chunk.
    workdir : resume directory; ``None`` keeps everything in memory (no resume).
    comparisons : also evaluate the comparison profiles (ESO 35-layer median and Q1-Q4; the
        category means and shape clusters of :mod:`tomoscope.analysis.comparison`).
    rtol : the engine's relative tolerance (default: the engine's own default).
    log : receives one-line messages (resume, start-over, skipped comparison sets).
    inputs : description of the inputs stored in the build info (e.g. the source file).

    Returns
    -------
    ErrorDatabase
        With ``info["build"]`` holding the time, inputs, their digest, executor, chunking and
        wall time.
    """
    t0 = time.perf_counter()
    system = system or SystemConfig()
    rtol = engine_default_rtol() if rtol is None else float(rtol)
    say: LogCallback = log or (lambda _msg: None)
    ast = np.atleast_1d(np.asarray(asterisms_arcmin, dtype=np.float64))
    if ast.ndim != 1 or ast.size == 0:
        raise ValueError("asterisms_arcmin: give at least one asterism diameter")
    for a in ast:
        # the same validation as a single-asterism system, so the field is named
        system.replace(asterism_diameter_arcmin=float(a))
    if isinstance(chunk_size, bool) or int(chunk_size) != chunk_size or chunk_size < 1:
        raise ValueError(f"chunk_size: must be a positive integer, got {chunk_size!r}")
    chunk_size = int(chunk_size)
    n = len(profiles)
    if n == 0:
        raise ValueError("profiles: the profile set is empty")
    tasks = [_Task(i, s, min(s + chunk_size, n)) for i, s in enumerate(range(0, n, chunk_size))]
    digest = inputs_digest(profiles, system, ast, chunk_size=chunk_size, rtol=rtol)
    results: dict[int, dict[str, NDArray[np.float64]]] = {}
    resume = None
    if workdir is not None:
        manifest = {"format": _MANIFEST_FORMAT, "inputs_sha256": digest, "n_profiles": n,
                    "n_chunks": len(tasks), "chunk_size": chunk_size,
                    "asterisms_arcmin": ast.tolist(), "engine_version": ENGINE_VERSION,
                    "system": system.to_dict(), "rtol": rtol}
        resume = _ResumeDir(Path(workdir), digest, manifest, say)
        resume.prepare()
        for task in tasks:
            got = resume.load(task, ast.size)
            if got is not None:
                results[task.index] = got
        if results:
            say(f"resuming: {len(results)} of {len(tasks)} chunks already computed in {workdir}")
    n_resumed = len(results)
    done = sum(tasks[i].stop - tasks[i].start for i in results)
    if progress is not None:
        progress(done, n)

    todo = [t for t in tasks if t.index not in results]
    runner, owned = _as_chunk_executor(executor)
    try:
        sys_dict = system.to_dict()
        args = [(t.index, (profiles.heights_m, profiles.cn2dh[t.start:t.stop], sys_dict, ast,
                           rtol)) for t in todo]
        for index, result in runner.run(evaluate_chunk, args):
            task = tasks[index]
            if resume is not None:
                resume.store(task, result)
            results[index] = result
            done += task.stop - task.start
            if progress is not None:
                progress(done, n)
    finally:
        if owned:
            runner.close()

    stacked = {k: np.concatenate([results[t.index][k] for t in tasks], axis=0)
               for k in _RESULT_KINDS}
    errors = ErrorTable(ast.copy(), stacked["total_nm"], stacked["tomography_nm"],
                        stacked["noise_nm"], stacked["rel_error_estimate"])
    parameters = profiles.parameters()
    comps = comparison_profiles(profiles, parameters, system, ast, rtol=rtol, log=say) \
        if comparisons else []
    info = {"build": {
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "tomoscope_version": __version__,
        "inputs": inputs or {},
        "inputs_sha256": digest,
        "n_profiles": n,
        "asterisms_arcmin": ast.tolist(),
        "chunk_size": chunk_size,
        "n_chunks": len(tasks),
        "n_chunks_resumed": n_resumed,
        "executor": runner.name,
        "rtol": rtol,
        "wall_s": round(time.perf_counter() - t0, 3),
        "host": {"platform": platform.platform(), "python": platform.python_version(),
                 "cpu_count": os.cpu_count()},
    }}
    return ErrorDatabase(profiles=profiles, parameters=parameters, errors=errors, system=system,
                         engine_version=ENGINE_VERSION, comparisons=comps, info=info)


# ---------------------------------------------------------------------------------------------
# comparison profiles
# ---------------------------------------------------------------------------------------------
@dataclass
class _Candidate:
    name: str
    kind: str
    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    info: dict[str, Any]


def eso35_profiles() -> list[_Candidate]:
    """The ESO 35-layer median and seeing quartiles Q1-Q4 (Sarazin et al. 2013, ESO-258292)."""
    out = []
    for name in ESO35_NAMES:
        p = reference_profile(name)
        out.append(_Candidate(name, "eso35", np.asarray(p.heights_m, dtype=float),
                              np.asarray(p.cn2dh, dtype=float), {"source": "ESO-258292"}))
    return out


def database_comparison_sets(profiles: ProfileSet, parameters: Any,
                             log: LogCallback | None = None) -> list[Any]:
    """Category means and shape clusters from :mod:`tomoscope.analysis.comparison`.

    The hook: ``category_means(cn2dh, heights_m, params)`` returns candidates and
    ``shape_clusters(cn2dh, heights_m, n_clusters, ids=...)`` an object whose ``candidates``
    are; a candidate has ``name``, ``kind``, ``heights_m``, ``cn2dh`` and ``info``. A set the
    data cannot support (an empty category in a small database) is skipped with a message.
    """
    say = log or (lambda _msg: None)
    try:
        from tomoscope.analysis import comparison as cmp
    except ImportError:
        say("category means and shape clusters skipped: tomoscope.analysis.comparison missing")
        return []
    out: list[Any] = []
    j, h = profiles.cn2dh, profiles.heights_m
    if hasattr(cmp, "category_means"):
        try:
            out.extend(cmp.category_means(j, h, parameters))
        except ValueError as exc:
            say(f"category means skipped: {exc}")
    if hasattr(cmp, "shape_clusters"):
        n_clusters = min(18, len(profiles))
        try:
            res = cmp.shape_clusters(j, h, n_clusters, ids=profiles.ids.tolist())
        except ValueError as exc:
            say(f"shape clusters skipped: {exc}")
        else:
            cands: Any = getattr(res, "candidates", res)
            out.extend(cands)
    return out


def comparison_profiles(
    profiles: ProfileSet,
    parameters: Any,
    system: SystemConfig,
    asterisms_arcmin: NDArray[np.float64],
    *,
    rtol: float | None = None,
    log: LogCallback | None = None,
) -> list[ComparisonProfile]:
    """Evaluate every comparison profile with the same engine, system and asterisms.

    Candidates sharing an altitude grid (the database's own sets) go through the engine in one
    call; the ESO 35-layer profiles, on their own grid, in another.
    """
    cands: list[Any] = [*eso35_profiles(), *database_comparison_sets(profiles, parameters, log)]
    groups: dict[bytes, list[int]] = {}
    for i, c in enumerate(cands):
        key = np.ascontiguousarray(c.heights_m, dtype=np.float64).tobytes()
        groups.setdefault(key, []).append(i)
    evaluated: dict[int, ErrorTable] = {}
    for idx in groups.values():
        h = np.asarray(cands[idx[0]].heights_m, dtype=np.float64)
        j = np.stack([np.asarray(cands[i].cn2dh, dtype=np.float64).reshape(-1) for i in idx])
        r = evaluate_chunk(h, j, system.to_dict(), asterisms_arcmin, rtol)
        for row, i in enumerate(idx):
            evaluated[i] = ErrorTable(asterisms_arcmin.copy(),
                                      *(r[k][row:row + 1] for k in _RESULT_KINDS))
    return [ComparisonProfile(name=str(c.name), kind=str(c.kind),
                              heights_m=np.asarray(c.heights_m, dtype=np.float64),
                              cn2dh=np.asarray(c.cn2dh, dtype=np.float64).reshape(-1),
                              errors=evaluated[i], info=dict(c.info or {}))
            for i, c in enumerate(cands)]


# ---------------------------------------------------------------------------------------------
# terminal progress
# ---------------------------------------------------------------------------------------------
@contextlib.contextmanager
def terminal_progress(stream: Any = None,
                      desc: str = "profiles") -> Iterator[ProgressCallback | None]:
    """A tqdm bar as a :data:`ProgressCallback` when ``stream`` (stderr) is a terminal.

    Yields None (no bar) when it is not, so logs and pipes stay clean.
    """
    stream = sys.stderr if stream is None else stream
    if not (hasattr(stream, "isatty") and stream.isatty()):
        yield None
        return
    from tqdm import tqdm

    bar: Any = None

    def update(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, initial=done, desc=desc, unit="prof", file=stream,
                       dynamic_ncols=True)
        else:
            bar.update(done - bar.n)

    try:
        yield update
    finally:
        if bar is not None:
            bar.close()

