"""The error database of a served database's profiles for another AO system (what a job
computes): the build over its profiles, and its comparison profiles evaluated again."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from tomoscope.database.build import DEFAULT_CHUNK_SIZE, build_database
from tomoscope.database.comparisons import evaluate_comparisons
from tomoscope.database.model import ErrorDatabase
from tomoscope.fourier.system import SystemConfig


def build_for_system(
    source: ErrorDatabase,
    system: SystemConfig,
    asterisms: list[float],
    progress: Callable[[float], None],
    workdir: Path,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> ErrorDatabase:
    """The error database of ``source``'s profiles for ``system``.

    The comparison profiles (ESO, category means, shape clusters) depend on the profiles only:
    those of the source database are evaluated for the new system rather than derived again
    (the clustering is most of a build's time besides the engine). A source without them gets
    them derived as a build does. ``progress(fraction)`` is called as chunks finish (it may
    raise to stop the build).
    """
    ast = np.asarray(asterisms, dtype=float)

    def fraction(done: int, total: int) -> None:
        progress(float(done) / float(total) if total else float(done))

    db = build_database(source.profiles, system, ast, progress=fraction, workdir=workdir,
                        comparisons=not source.comparisons, chunk_size=chunk_size)
    if source.comparisons:
        db.comparisons = evaluate_comparisons(source.comparisons, system, ast)
    return db
