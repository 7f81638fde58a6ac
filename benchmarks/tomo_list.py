"""A list of requests through ``tomoscope tomo``: marginal cost per evaluation beside P3.

Writes lists of N requests (the first N default profiles, 100 layers each, the reference
system at Θ = 2′), runs ``tomoscope tomo FILE`` on each in a fresh process and times it from
outside; the marginal cost per evaluation is the slope between the small and the large list, so
the start-up (imports, kernel cache load, JSON) drops out. Then one evaluation of P3's
``fourierModel`` on the ESO median profile, in this process, and the ratio of the two.
Target (issue "Interactive what-if"): P3 / marginal cost >= 40 000.

Run: ``python benchmarks/tomo_list.py [--small 300] [--large 3000]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import machine

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tomoscope.atmosphere.generator import generate_paranal  # noqa: E402
from tomoscope.atmosphere.reference import reference_profile  # noqa: E402
from tomoscope.fourier import SystemConfig  # noqa: E402


def write_list(path: Path, n: int) -> None:
    gen = generate_paranal()
    h = gen.heights_m.tolist()
    reqs = [{"profile": {"heights_m": h, "cn2dh": gen.cn2dh[i].tolist()},
             "system": {"asterism_diameter_arcmin": 2.0}} for i in range(n)]
    path.write_text(json.dumps(reqs))


def run_tomo(path: Path) -> tuple[float, list]:
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "tomoscope.cli.main", "tomo", str(path),
                          "--max-requests", "100000", "--max-seconds", "3600"],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"tomoscope tomo {path.name}: exit {out.returncode}: {out.stderr.strip()}")
    return time.perf_counter() - t, json.loads(out.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", type=int, default=300)
    ap.add_argument("--large", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=2, help="runs of each list (the best counts)")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory() as tmp:
        small, large = Path(tmp, "small.json"), Path(tmp, "large.json")
        write_list(small, args.small)
        write_list(large, args.large)
        run_tomo(small)  # the kernels' disk cache read once, the files in the page cache
        t_small = min(run_tomo(small)[0] for _ in range(args.repeat))
        runs = [run_tomo(large) for _ in range(args.repeat)]
        t_large = min(r[0] for r in runs)
        answers = runs[0][1]
    n_ok = sum(1 for a in answers if "tomo_nm" in a)
    marginal = (t_large - t_small) / (args.large - args.small)
    print(f"tomoscope tomo, {args.small} requests: {t_small:.2f} s; {args.large} requests: "
          f"{t_large:.2f} s ({len(answers)} answers, {n_ok} with errors); marginal cost "
          f"{marginal * 1e6:.0f} us per evaluation")

    from tests.fourier.p3_reference import p3_tomography

    eso = reference_profile("eso35-median")
    p3 = p3_tomography(eso.heights_m, eso.cn2dh, SystemConfig(asterism_diameter_arcmin=2.0),
                       psd_step_factor=4)
    print(f"P3 fourierModel, eso35-median at 2′ (step 1/(4D)), this process: "
          f"{p3['seconds']:.2f} s per evaluation")
    print(f"ratio P3 / marginal cost per evaluation: {p3['seconds'] / marginal:,.0f}x "
          f"(target 40 000x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
