"""Error against the number of equivalent layers (docs/analyses.md).

Each profile of the database (or of a seeded random sample) is compressed to N equivalent
layers (:func:`tomoscope.atmosphere.compression.equivalent_layers`, which keeps r0 and θ0 exact)
and evaluated; the 10/50/90 % percentiles of the error and of its ratio to the uncompressed
error are reported against N. The compressed profiles of one N have different altitudes per
profile while the engine takes one altitude grid per call, so profiles are grouped by identical
altitude vectors (all of them when N reaches the input grid) and evaluated one group per call;
otherwise one call per profile. This is the slow analysis: it is meant to be precomputed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.analysis._engine import Evaluator, engine_evaluator
from tomoscope.atmosphere.compression import equivalent_layers
from tomoscope.fourier import SystemConfig
from tomoscope.serialize import to_json

DEFAULT_N_LAYERS = (1, 2, 3, 4, 5, 7, 10, 15, 20, 30, 50, 100)
"""Default subset of N = 1 … 100: dense where the error changes, sparse where it has settled."""
DEFAULT_SAMPLE = 200
PERCENTILES = (10.0, 50.0, 90.0)


@dataclass
class CompressionSweep:
    """Percentiles over profiles against N.

    ``error_percentiles_nm`` (n_N, 3, A) the 10/50/90 % errors; ``ratio_percentiles`` (n_N, 3, A)
    those of error(N) / error(uncompressed); ``reference_percentiles_nm`` (3, A) of the
    uncompressed profiles; ``sample_index`` the rows evaluated; ``elapsed_s`` wall time.
    """

    n_layers: NDArray[np.int64]
    asterisms_arcmin: NDArray[np.float64]
    method: str
    percentiles: NDArray[np.float64]
    error_percentiles_nm: NDArray[np.float64]
    ratio_percentiles: NDArray[np.float64]
    reference_percentiles_nm: NDArray[np.float64]
    sample_index: NDArray[np.int64]
    n_database: int
    seed: int | None
    elapsed_s: float

    def to_dict(self) -> dict[str, Any]:
        return to_json({k: getattr(self, k) for k in (
            "n_layers", "asterisms_arcmin", "method", "percentiles", "error_percentiles_nm",
            "ratio_percentiles", "reference_percentiles_nm", "sample_index", "n_database",
            "seed", "elapsed_s")})


MAX_UNION_LAYERS = 400
"""Largest merged altitude grid of one engine call in :func:`evaluate_ragged`."""


def evaluate_ragged(
    heights_m: NDArray[np.float64],
    cn2dh: NDArray[np.float64],
    asterisms_arcmin: NDArray[np.float64],
    evaluate: Evaluator,
    max_union_layers: int = MAX_UNION_LAYERS,
) -> NDArray[np.float64]:
    """Errors (P, A) of profiles with per-profile altitudes (P, N), NaN/zero for empty slabs.

    The engine takes one altitude grid per call and its cost is dominated by the per-call work
    rather than by the number of layers, so consecutive profiles are batched on the union of
    their altitudes (each profile zero on the others' layers, which contributes nothing), up to
    ``max_union_layers`` altitudes per call. Profiles on identical grids share a call for free.
    """
    keep = cn2dh > 0
    p = cn2dh.shape[0]
    out = np.empty((p, asterisms_arcmin.size))
    start = 0
    while start < p:
        union = heights_m[start][keep[start]]
        stop = start + 1
        while stop < p:
            merged = np.union1d(union, heights_m[stop][keep[stop]])
            if merged.size > max_union_layers:
                break
            union = merged
            stop += 1
        rows = np.zeros((stop - start, union.size))
        for r, i in enumerate(range(start, stop)):
            rows[r, np.searchsorted(union, heights_m[i][keep[i]])] = cn2dh[i][keep[i]]
        out[start:stop] = evaluate(union, rows, asterisms_arcmin)
        start = stop
    return out


def compression_sweep(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    asterisms_arcmin: ArrayLike,
    n_layers: Sequence[int] = DEFAULT_N_LAYERS,
    sample: int | None = DEFAULT_SAMPLE,
    seed: int | None = 0,
    method: str = "equal-height",
    system: SystemConfig | None = None,
    evaluate: Evaluator | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> CompressionSweep:
    """10/50/90 % error percentiles against the number of equivalent layers N.

    Parameters
    ----------
    heights_m : (L,); cn2dh : (P, L) the database's profiles.
    asterisms_arcmin : (A,) diameters evaluated.
    n_layers : the N values (each ≥ 1).
    sample : evaluate a seeded random sample of this many profiles (``None``: all of them).
    method : slab choice passed to ``equivalent_layers``.
    system, evaluate : error model (default the engine for ``system``).
    progress : called as ``progress(done, total)`` after each N.
    """
    t0 = time.perf_counter()
    h = np.asarray(heights_m, dtype=float)
    j = np.atleast_2d(np.asarray(cn2dh, dtype=float))
    ast = np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float))
    ns = np.asarray(sorted({int(n) for n in n_layers}), dtype=np.int64)
    if ns.size == 0 or ns[0] < 1:
        raise ValueError("n_layers: need at least one value, each >= 1")
    p = j.shape[0]
    if sample is not None and sample < p:
        if sample < 1:
            raise ValueError(f"sample: must be >= 1, got {sample}")
        idx = np.sort(np.random.default_rng(seed).choice(p, size=int(sample), replace=False))
    else:
        idx = np.arange(p)
    js = j[idx]
    ev = evaluate or engine_evaluator(system)
    ref = np.asarray(ev(h, js, ast), dtype=float).reshape(idx.size, ast.size)
    q = np.asarray(PERCENTILES)
    err_p = np.empty((ns.size, q.size, ast.size))
    ratio_p = np.empty_like(err_p)
    for k, n in enumerate(ns):
        c = equivalent_layers(h, js, int(n), method)
        e = evaluate_ragged(c.heights_m, c.cn2dh, ast, ev)
        err_p[k] = np.percentile(e, q, axis=0)
        ratio_p[k] = np.percentile(e / ref, q, axis=0)
        if progress is not None:
            progress(k + 1, ns.size)
    return CompressionSweep(ns, ast, method, q, err_p, ratio_p, np.percentile(ref, q, axis=0),
                            idx.astype(np.int64), p, seed, time.perf_counter() - t0)
