"""Benchmark of the Fourier engine (issue: engine speed and accuracy).

Prints, for this machine:
1. the time per evaluation (one profile, one asterism) of tomoscope and of TipTop's P3 Fourier
   model on the same inputs in the same run (ESO 35-layer median, Θ = 2′, reference system), and
   their ratio;
2. the time and peak memory (measured before P3 is loaded) to evaluate the 10 691 generated
   default profiles (100 layers on the 250 m grid) for Θ = 1, 2 and 4′, with the accuracy
   reached: the engine's own error estimates and a check of a random sample against the
   converged uniform-grid reference.

Run: ``python benchmarks/engine.py [--no-p3] [--sample N]``. The numba kernels are compiled (or
loaded from the on-disk cache) in a warm-up call that is timed separately.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

from common import machine

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.fourier.p3_reference

from tomoscope.atmosphere.generator import generate_paranal  # noqa: E402
from tomoscope.atmosphere.reference import reference_profile  # noqa: E402
from tomoscope.fourier import SystemConfig, tomographic_error  # noqa: E402
from tomoscope.fourier.reference import reference_error  # noqa: E402


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-p3", action="store_true", help="skip the P3 comparison")
    ap.add_argument("--sample", type=int, default=4, help="profiles checked against the reference")
    ap.add_argument("--repeat", type=int, default=200, help="repetitions of the single evaluation")
    ap.add_argument(
        "--batch-profiles",
        type=int,
        default=None,
        help="evaluate only the first N default profiles in the batch (default: all)",
    )
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    system = SystemConfig(asterism_diameter_arcmin=2.0)
    eso = reference_profile("eso35-median")

    t = time.perf_counter()
    tomographic_error(eso.heights_m, eso.cn2dh, system)  # the one-profile kernel
    tomographic_error(eso.heights_m, np.tile(eso.cn2dh, (16, 1)), system)  # the lane one
    print(f"warm-up (kernel compile or cache load): {time.perf_counter() - t:.2f} s")

    # 1. the default database, three asterisms
    gen = generate_paranal()
    if args.batch_profiles:
        gen = gen.subset(slice(0, args.batch_profiles))
    rss0 = peak_rss_mib()
    t = time.perf_counter()
    batch = tomographic_error(gen.heights_m, gen.cn2dh, SystemConfig(), [1.0, 2.0, 4.0])
    t_batch = time.perf_counter() - t
    rss1 = peak_rss_mib()
    est = batch.rel_error_estimate
    print(
        f"batch: {len(gen)} profiles x {gen.heights_m.size} layers x 3 asterisms in "
        f"{t_batch:.2f} s ({t_batch / (3 * len(gen)) * 1e6:.0f} us per evaluation); peak RSS "
        f"{rss1:.0f} MiB (grew {max(rss1 - rss0, 0):.0f} MiB during the batch)"
    )
    for i, a in enumerate(batch.asterisms_arcmin):
        lv = np.bincount(batch.level[:, i], minlength=7)
        print(
            f"  {a:g}': median {np.median(batch.total_nm[:, i]):.1f} nm; estimated error "
            f"median {np.median(est[:, i]) * 100:.3f} %, 99th pct "
            f"{np.percentile(est[:, i], 99) * 100:.3f} %, max {est[:, i].max() * 100:.3f} %; "
            f"profiles per level {dict((k, int(v)) for k, v in enumerate(lv) if v)}"
        )
    # 2. one profile, one asterism, then P3 on the same inputs
    times = []
    for _ in range(args.repeat):
        t = time.perf_counter()
        res = tomographic_error(eso.heights_m, eso.cn2dh, system)
        times.append(time.perf_counter() - t)
    t_tomo = float(np.median(times))
    print(
        f"tomoscope, eso35-median, 2': total {res.total_nm[0]:.2f} nm "
        f"(tomography {res.tomography_nm[0]:.2f}, noise {res.noise_nm[0]:.2f}); "
        f"median {t_tomo * 1e6:.0f} us per evaluation over {args.repeat} "
        f"(min {min(times) * 1e6:.0f} us)"
    )
    # P3 after the batch, so that the batch's peak memory is the engine's alone
    if not args.no_p3:
        from tests.fourier.p3_reference import p3_tomography

        p3 = p3_tomography(eso.heights_m, eso.cn2dh, system, psd_step_factor=4)
        t_p3 = p3["seconds"]
        print(
            f"P3 fourierModel (step 1/(4D), {int(p3['n_cells'])} cells), same inputs: total "
            f"{p3['total_nm']:.2f} nm (tomography {p3['tomography_nm']:.2f}, noise "
            f"{p3['noise_nm']:.2f}); {t_p3:.2f} s per evaluation"
        )
        print(f"ratio P3 / tomoscope per evaluation: {t_p3 / t_tomo:,.0f}x")

    rng = np.random.default_rng(0)
    worst = 0.0
    for k in rng.choice(len(gen), args.sample, replace=False):
        for i, a in enumerate(batch.asterisms_arcmin):
            ref = reference_error(gen.heights_m, gen.cn2dh[k], SystemConfig(), a, 1024)
            r = np.sqrt(ref["total"]) * 500.0 / (2 * np.pi)
            d = batch.total_nm[k, i] / r - 1
            worst = max(worst, abs(d))
            print(
                f"  check {gen.ids[k]} {a:g}': engine {batch.total_nm[k, i]:.3f} nm, "
                f"reference (1024² grid) {r:.3f} nm, difference {d * 100:+.3f} %"
            )
    print(f"largest difference from the reference in the sample: {worst * 100:.3f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
