"""Building an error database: the engine over every profile, in chunks, resumable, on any executor.

The profiles are split into chunks of ``chunk_size`` rows. Each chunk is one task for the
executor (in process, a process pool, or a Dask cluster); each finished chunk is written at once,
atomically, into a resume directory (``workdir``), beside a manifest holding the SHA-256 of every
input (profiles, system, asterisms, engine version, tolerance, chunking). Running the same build
again reads the finished chunks and computes only the rest; when the manifest does not match the
inputs the old chunks are deleted and the build starts over, and the ``log`` callback says so.

Results are written by the calling process only, so Dask workers need no shared file system.
The executors are in :mod:`tomoscope.database.executors`, the resume directory in
:mod:`tomoscope.database.resume`, the comparison profiles in :mod:`tomoscope.database.comparisons`.
"""

from __future__ import annotations

import contextlib
import inspect
import os
import platform
import sys
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope import __version__
from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.database.comparisons import (
    comparison_profiles,
    database_comparison_sets,
    eso35_profiles,
)
from tomoscope.database.executors import (
    RESULT_KINDS,
    ChunkExecutor,
    DaskExecutor,
    FuturesExecutor,
    InProcessExecutor,
    Task,
    as_chunk_executor,
    evaluate_chunk,
    make_executor,
)
from tomoscope.database.model import ErrorDatabase, ErrorTable
from tomoscope.database.resume import MANIFEST_FORMAT, MANIFEST_NAME, ResumeDir, inputs_digest
from tomoscope.fourier import ENGINE_VERSION, tomographic_error
from tomoscope.fourier.sizing import PROFILE_CHUNK
from tomoscope.fourier.system import SystemConfig

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "MANIFEST_NAME",
    "RESULT_KINDS",
    "ChunkExecutor",
    "DaskExecutor",
    "FuturesExecutor",
    "InProcessExecutor",
    "build_database",
    "comparison_profiles",
    "database_comparison_sets",
    "engine_default_rtol",
    "eso35_profiles",
    "evaluate_chunk",
    "inputs_digest",
    "make_executor",
    "profile_parameters",
    "terminal_progress",
]
_RESULT_KINDS = RESULT_KINDS

ProgressCallback = Callable[[int, int], None]
"""``progress(done, total)``: profiles finished so far and in all (resumed chunks count as done).
An exception raised by the callback aborts the build (finished chunks stay for a resume)."""
LogCallback = Callable[[str], None]

DEFAULT_CHUNK_SIZE = PROFILE_CHUNK
"""Profiles per task: the engine's own chunk, so that its per-call work (χ tables, the refined
subsets' lanes) is amortised (10 691 × 3 in 256-profile tasks took 30 % longer), while an
interrupted build loses a fraction of a second and two workers stay balanced on 11 tasks."""

BUILD_ROW_BYTES = 8 * 4 + 8 * 4
"""Bytes per profile and asterism a build holds beside the engine: the chunks' results (four
tables) and the assembled error table."""


def build_cost(heights_m: ArrayLike, n_profiles: int, system: SystemConfig | None,
               asterisms_arcmin: ArrayLike, chunk_size: int = DEFAULT_CHUNK_SIZE) -> Any:
    """The engine's estimate of a build (``tomoscope.fourier.plan.Cost``): the memory of one
    chunk's engine call and the results of all of them, the time of every chunk."""
    from tomoscope.fourier.plan import Cost, plan_call

    ast = np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float))
    n = max(int(n_profiles), 0)
    one = plan_call(heights_m, system, ast, min(max(int(chunk_size), 1), max(n, 1)))
    whole = plan_call(heights_m, system, ast, n)
    return Cost(one.memory_bytes() + BUILD_ROW_BYTES * n * int(ast.size), whole.seconds())


def engine_default_rtol() -> float:
    """The engine's own default relative tolerance (a build uses it unless told otherwise)."""
    return float(inspect.signature(tomographic_error).parameters["rtol"].default)



# ---------------------------------------------------------------------------------------------
# the build
# ---------------------------------------------------------------------------------------------
PARAMETER_ROWS = 65_536
"""Profiles whose integrated parameters are computed at once (their temporaries, of the size of
that many profiles' Cn2(h), instead of the whole database's: 800 MB each at 10^6 profiles)."""


def profile_parameters(profiles: ProfileSet, rows: int = PARAMETER_ROWS) -> Any:
    """``profiles.parameters()``, computed ``rows`` profiles at a time: every parameter is a
    sum over one profile's bins, so the values are those of one call over all of them."""
    import pandas as pd

    n = len(profiles)
    if n <= rows:
        return profiles.parameters()
    wind = profiles.wind_speed_m_s
    # one call gives tau0 only when every wind is finite: the same rule over the whole set
    winds = wind is not None and all(bool(np.isfinite(wind[a:a + rows]).all())
                                     for a in range(0, n, rows))
    parts = []
    for a in range(0, n, rows):
        part = profiles.subset(slice(a, a + rows))
        if not winds:
            part.wind_speed_m_s = None
        parts.append(part.parameters())
    return pd.concat(parts, ignore_index=True)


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
    system : the AO system (default: the reference system, docs/design.md#reference-system).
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
    tasks = [Task(i, s, min(s + chunk_size, n)) for i, s in enumerate(range(0, n, chunk_size))]
    digest = inputs_digest(profiles, system, ast, chunk_size=chunk_size, rtol=rtol)
    results: dict[int, dict[str, NDArray[np.float64]]] = {}
    resume = None
    if workdir is not None:
        manifest = {"format": MANIFEST_FORMAT, "inputs_sha256": digest, "n_profiles": n,
                    "n_chunks": len(tasks), "chunk_size": chunk_size,
                    "asterisms_arcmin": ast.tolist(), "engine_version": ENGINE_VERSION,
                    "system": system.to_dict(), "rtol": rtol}
        resume = ResumeDir(Path(workdir), digest, manifest, say)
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
    runner, owned = as_chunk_executor(executor)
    try:
        sys_dict = system.to_dict()
        # a generator: each chunk's profiles are sliced (read, when the set is memory-mapped)
        # only when the executor sends that chunk
        heights = np.asarray(profiles.heights_m)
        args = ((t.index, (heights, np.asarray(profiles.cn2dh[t.start:t.stop]), sys_dict, ast,
                           rtol)) for t in todo)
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
    parameters = profile_parameters(profiles)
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

