"""Wall time and peak memory of building the default error database from scratch.

Builds the shipped default database (10 691 synthetic Paranal profiles, Θ = 1, 2, 4 arcmin,
reference system, with the comparison profiles) in a fresh Python process per configuration, so
imports, numba compilation and worker start-up are all counted: in process, and on a pool of 2
worker processes. Prints the machine, then one line per configuration.

Target (issue 3): under 15 s wall on a 2-core machine.

Usage: ``python benchmarks/build.py [--workers 1 2] [--profiles N] [--no-comparisons]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

from common import machine

TARGET_S = 15.0


def one(workers: int, n_profiles: int | None, comparisons: bool) -> dict[str, float | int | str]:
    """Run one build in this process and return its figures."""
    t_start = time.perf_counter()
    from tomoscope.atmosphere.generator import generate_paranal
    from tomoscope.database.build import build_database, make_executor
    from tomoscope.database.store import save_database

    t_import = time.perf_counter()
    tracemalloc.start()  # after the imports, which it would slow down without telling anything
    kwargs = {} if n_profiles is None else {"n_profiles": n_profiles}
    profiles = generate_paranal(**kwargs)
    t_gen = time.perf_counter()
    executor = make_executor(workers if workers > 1 else None)
    try:
        db = build_database(profiles, None, (1.0, 2.0, 4.0), executor=executor,
                            comparisons=comparisons)
    finally:
        executor.close()
    t_build = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        path = save_database(db, Path(tmp) / "default.npz")
        size = path.stat().st_size
    t_end = time.perf_counter()
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # ru_maxrss is in KiB on Linux; RUSAGE_CHILDREN is the largest single worker process
    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rss_child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return {
        "executor": db.info["build"]["executor"],
        "n_profiles": len(db),
        "n_comparisons": len(db.comparisons),
        "import_s": t_import - t_start,
        "generate_s": t_gen - t_import,
        "build_s": t_build - t_gen,
        "save_s": t_end - t_build,
        "wall_s": t_end - t_start,
        "peak_rss_mib": rss_self,
        "peak_worker_rss_mib": rss_child,
        "peak_python_alloc_mib": py_peak / 2**20,
        "file_mib": size / 2**20,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--profiles", type=int, default=None, help="default: 10 691")
    ap.add_argument("--no-comparisons", action="store_true")
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one, args.profiles, not args.no_comparisons)))
        return 0

    print(f"machine: {machine()}")
    try:
        load = os.getloadavg()
        print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    except OSError:
        pass
    print("building the default database from scratch (fresh process each): "
          f"{args.profiles or 10691} profiles x 3 asterisms"
          f"{'' if args.no_comparisons else ' + comparison profiles'}; target < {TARGET_S:g} s")
    for w in args.workers:
        cmd = [sys.executable, __file__, "--one", str(w)]
        if args.profiles is not None:
            cmd += ["--profiles", str(args.profiles)]
        if args.no_comparisons:
            cmd.append("--no-comparisons")
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            print(f"workers={w}: failed\n{res.stderr}", file=sys.stderr)
            return 1
        r = json.loads(res.stdout.strip().splitlines()[-1])
        verdict = "OK" if r["wall_s"] < TARGET_S else "over target"
        # RUSAGE_CHILDREN means something only when there are worker processes
        worker = (f"{r['peak_worker_rss_mib']:.0f} MiB" if r["executor"] != "in-process"
                  else "n/a")
        print(f"{r['executor']:>16}: wall {r['wall_s']:6.2f} s (imports {r['import_s']:.2f}, "
              f"generate {r['generate_s']:.2f}, build+comparisons {r['build_s']:.2f}, "
              f"save {r['save_s']:.2f}) | peak RSS {r['peak_rss_mib']:.0f} MiB, largest "
              f"worker {worker}, Python allocations "
              f"{r['peak_python_alloc_mib']:.0f} MiB | file {r['file_mib']:.1f} MiB | "
              f"{r['n_comparisons']} comparison profiles | {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
