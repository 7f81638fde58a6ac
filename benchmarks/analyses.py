"""Time each analysis on a 10 691-profile database.

Profiles from ``generate_paranal()`` (the shipped generator); errors from the default database
when it exists and matches, else from the engine if ``--engine`` is given (slow: minutes), else
a log-normal stand-in with the database's shape (timings of the pure analyses do not depend on
the values). Target: < 200 ms per analysis for a dashboard; clustering and the compression sweep
are precomputed at build time and timed here only on request (``--slow``).

    python benchmarks/analyses.py [--engine] [--slow]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

TARGET_S = 0.2


def _time(name: str, fn: Callable[[], Any], repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    flag = "ok" if best < TARGET_S else "SLOW"
    print(f"{name:<38s} {1e3 * best:9.1f} ms   (target {1e3 * TARGET_S:.0f} ms) {flag}")
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--engine", action="store_true", help="compute errors with the engine")
    ap.add_argument("--slow", action="store_true", help="also time clustering and compression")
    args = ap.parse_args()

    from tomoscope.analysis import (
        averaging,
        comparison,
        correlation,
        distribution,
        pairs,
        percentiles,
        selection,
    )
    from tomoscope.atmosphere.compression import equivalent_layers
    from tomoscope.atmosphere.generator import generate_paranal

    t0 = time.perf_counter()
    ps = generate_paranal()
    print(f"generated {len(ps)} profiles in {time.perf_counter() - t0:.1f} s")
    params = ps.parameters()
    h, j = ps.heights_m, ps.cn2dh
    ast = np.array([1.0, 2.0, 4.0])
    errors = None
    try:
        from tomoscope.database.store import default_database_path, load_database

        db = load_database(default_database_path())
        if len(db) == len(ps):
            errors, ast, params = db.errors.total_nm, db.asterisms_arcmin, db.parameters
            h, j = db.profiles.heights_m, db.profiles.cn2dh
            print("errors: the default database")
    except Exception as exc:  # noqa: BLE001 - any failure means: no usable default database
        print(f"no default database ({exc}); ", end="")
    if errors is None and args.engine:
        from tomoscope.fourier import tomographic_error

        t0 = time.perf_counter()
        errors = tomographic_error(h, j, None, ast).total_nm
        print(f"errors: the engine, {time.perf_counter() - t0:.1f} s")
    if errors is None:
        rng = np.random.default_rng(0)
        errors = np.exp(rng.normal(np.log([75, 115, 185]), 0.2, (len(ps), 3)))
        print("errors: log-normal stand-in (timings only)")
    r0 = params["r0_m"].to_numpy(float)
    th = params["theta0_arcsec"].to_numpy(float)
    ids = [str(i) for i in ps.ids]

    print(f"\n{len(r0)} profiles, {ast.size} asterisms; best of 3 runs")
    _time("distribution (3 asterisms)", lambda: distribution.error_distribution(errors, ast))
    _time("category means", lambda: comparison.category_means(j, h, params))
    _time("comparison table", lambda: comparison.comparison_table(errors, ast, []))
    _time("percentile shift 1' vs 4'", lambda: percentiles.percentile_shift(
        errors, ast, ast[0], ast[-1], 10, ids))
    _time("error vs r0/θ0/h̄/GL (one asterism)", lambda: correlation.error_vs_parameters(
        errors[:, 1], params))
    _time("selection (3 asterisms)", lambda: selection.select_profiles(
        errors, r0, th, ast, n=10, ids=ids))
    _time("pairs (2 % tolerances)", lambda: pairs.similar_pairs(r0, th, errors[:, -1]))
    _time("joint-median 50 (averaging, no engine)", lambda: averaging.nearest_to_joint_median(
        r0, th, errors[:, 1], 50))
    _time("equivalent layers N=10 (whole db)", lambda: equivalent_layers(h, j, 10))
    if args.slow:
        _time("shape clusters (precomputed)", lambda: comparison.shape_clusters(
            j, h, 18, ids=ids), repeat=1)
        from tomoscope.analysis.compression_sweep import compression_sweep

        _time("compression sweep, 50 profiles", lambda: compression_sweep(
            h, j, ast, sample=50), repeat=1)


if __name__ == "__main__":
    main()
