"""Benchmark: from a year of nightly files to the representative profiles, on the command line.

1. ``tomoscope generate --nights 800 --profiles 100000 --format scidar --out DIR`` into a
   temporary folder (not timed; ``--archive DIR`` reuses a folder generated before);
2. the reading alone: ``read_profiles(DIR)`` in a process of its own, in MB/s of the files;
3. as subprocesses, each timed from start to exit: ``tomoscope build DIR --out arch.npz
   --workers 2``, ``tomoscope report --db arch.npz --out report.html`` and ``tomoscope select
   --db arch.npz -n 5``, and their total;
4. the reference, in this process before and after the commands: the batch engine on the
   default database (10 691 profiles) at Θ = 1, 2, 4′; every figure is printed beside its ratio
   to the mean of the two (the machine's speed drifts, the ratios much less).

Run: ``python benchmarks/archive.py [--archive DIR] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import machine

TOMOSCOPE = [sys.executable, "-m", "tomoscope.cli.main"]
READ = ("import sys, time; from tomoscope.atmosphere.formats import read_profiles; "
        "t = time.perf_counter(); ps, rep = read_profiles(sys.argv[1]); "
        "print(time.perf_counter() - t, len(ps), rep.n_read)")


def reference_s() -> float:
    """The batch engine on the default database at Θ = 1, 2, 4′, in this process."""
    from tomoscope.database.store import default_database_path, load_database
    from tomoscope.fourier import SystemConfig, tomographic_error
    from tomoscope.fourier.engine import warm_up

    warm_up()
    prof = load_database(default_database_path()).profiles
    t = time.perf_counter()
    tomographic_error(prof.heights_m, prof.cn2dh, SystemConfig(), [1.0, 2.0, 4.0])
    return time.perf_counter() - t


def timed(cmd: list[str], what: str) -> tuple[float, str]:
    t = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if out.returncode != 0:
        raise SystemExit(f"{what} failed ({out.returncode}): {out.stderr[-2000:]}")
    return dt, out.stdout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--archive", type=Path, default=None,
                    help="a folder of nights generated before (default: generate one)")
    ap.add_argument("--keep", type=Path, default=None,
                    help="folder for arch.npz, report.html and select.json (default: temporary)")
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory(prefix="tomoscope-archive-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        archive = args.archive
        if archive is None:
            archive = Path(tmp) / "arch"
            t = time.perf_counter()
            timed([*TOMOSCOPE, "generate", "--nights", "800", "--profiles", "100000",
                   "--format", "scidar", "--out", f"{archive}{os.sep}"], "generate")
            print(f"generated the archive in {time.perf_counter() - t:.1f} s (not counted)")
        files = [f for f in archive.iterdir() if f.suffix == ".txt"]
        size = sum(f.stat().st_size for f in files)
        print(f"archive: {len(files)} Stereo-SCIDAR files, {size / 1e6:.0f} MB, {archive}")

        ref0 = reference_s()
        print(f"reference (batch engine, default database x 1, 2, 4'): {ref0:.2f} s")

        wall, out = timed([sys.executable, "-c", READ, str(archive)], "reading")
        read_s, n_kept, n_read = out.split()
        read_s = float(read_s)
        rows = [("reading alone (read_profiles, in its process)", read_s)]
        print(f"reading: {n_read} profiles read, {n_kept} kept, in {read_s:.2f} s "
              f"({size / 1e6 / read_s:.1f} MB/s; the process {wall:.2f} s with its imports)")

        npz = work / "arch.npz"
        steps = [
            ("tomoscope build DIR --out arch.npz --workers 2",
             [*TOMOSCOPE, "build", str(archive), "--out", str(npz), "--workers", "2"]),
            ("tomoscope report --db arch.npz --out report.html",
             [*TOMOSCOPE, "report", "--db", str(npz), "--out", str(work / "report.html")]),
            ("tomoscope select --db arch.npz -n 5 --out select.json",
             [*TOMOSCOPE, "select", "--db", str(npz), "-n", "5", "--out",
              str(work / "select.json")]),
        ]
        total = 0.0
        for what, cmd in steps:
            dt, _ = timed(cmd, what)
            total += dt
            rows.append((what, dt))
            print(f"{what}: {dt:.2f} s", flush=True)
        rows.append(("archive to answer: build + report + select", total))

        ref1 = reference_s()
        ref = 0.5 * (ref0 + ref1)
        print(f"reference again: {ref1:.2f} s; mean {ref:.2f} s")
        print(f"machine after: {machine()}")
        print()
        width = max(len(w) for w, _ in rows)
        print(f"{'figure':<{width}}  {'seconds':>8}  {'x reference':>11}")
        for what, dt in rows:
            print(f"{what:<{width}}  {dt:>8.2f}  {dt / ref:>11.2f}")
        print()
        print(f"reading: {size / 1e6 / read_s:.1f} MB/s (target >= 50)")
        print(f"archive to answer: {total:.1f} s = {total / ref:.1f} x the reference (target "
              f"<= 26 x, i.e. 60 s at a reference of 2.3 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
