"""Cost per evaluation of the Fourier engine for K = 1 … 8 guide stars and for NGS, beside the
six-LGS reference system, on the same default profiles in the same process.

Odd K (and any asterism without a centre of symmetry) run the complex Hermitian solve, even K the
real symmetric one; both on lanes of profiles (docs/engine.md). The ratio to the six-LGS figure
is what to compare between machines: the absolute times move with the load, the ratios much less.

Run: ``python benchmarks/engine_k.py [--profiles 2048] [--asterisms 1,2,4]``.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from common import machine
from tomoscope.atmosphere.generator import generate_paranal
from tomoscope.fourier import SystemConfig, tomographic_error
from tomoscope.fourier.engine import warm_up


def run(gen, system: SystemConfig, ast: list[float]) -> tuple[float, np.ndarray]:  # noqa: ANN001
    t = time.perf_counter()
    r = tomographic_error(gen.heights_m, gen.cn2dh, system, ast)
    return (time.perf_counter() - t) / r.total_nm.size, np.bincount(r.level.ravel(), minlength=6)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profiles", type=int, default=2048)
    ap.add_argument("--asterisms", default="1,2,4")
    args = ap.parse_args(argv)
    ast = [float(a) for a in args.asterisms.split(",")]
    print(f"machine: {machine()}")
    print(f"warm-up (compile or cache load): {warm_up():.1f} s")
    gen = generate_paranal().subset(slice(0, args.profiles))
    print(f"{args.profiles} default profiles x {len(gen.heights_m)} layers x Θ = {ast} arcmin")
    run(gen, SystemConfig(), ast)  # untimed: the first call makes the tables' memory and plans
    ref, lev = run(gen, SystemConfig(), ast)
    print(f"{'system':<18} {'µs/eval':>9} {'ratio to 6 LGS':>15}   profiles at level 2 / 3 / 4 / 5")
    print(f"{'6 LGS (reference)':<18} {ref * 1e6:9.1f} {1.0:15.2f}   {lev[2:].tolist()}")
    rows = [(f"{k} LGS", SystemConfig(n_lgs=k)) for k in range(1, 9)]
    rows += [(f"{k} NGS", SystemConfig(n_lgs=k, lgs_altitude_m=None)) for k in (3, 6)]
    rows += [("6 LGS, H = 120 km", SystemConfig(lgs_altitude_m=120e3)),
             ("6 LGS, noise 0", SystemConfig(noise_rad2=0.0)),
             ("6 LGS, noise 5", SystemConfig(noise_rad2=5.0))]
    for name, s in rows:
        c, lev = run(gen, s, ast)
        print(f"{name:<18} {c * 1e6:9.1f} {c / ref:15.2f}   {lev[2:].tolist()}")
    again, _ = run(gen, SystemConfig(), ast)
    print(f"6 LGS again (drift of the machine over the run): {again * 1e6:.1f} µs/eval "
          f"({again / ref:.2f} of the first)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
