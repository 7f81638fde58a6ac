"""``tomoscope warm-up``: compile the engine's kernels into numba's on-disk cache."""

from __future__ import annotations

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "warm-up",
        help="compile the engine's kernels into numba's on-disk cache (run once after install)",
        description="Compile every kernel of the engine's default path (lanes of profiles and of "
        "nodes, the real solve of centrosymmetric asterisms and the complex one of the others) "
        "into numba's on-disk cache, so that no later command or first server request pays the "
        "compilation. `make serve` and the Docker image run it at install; a second run loads "
        "the cache in about a second. The cache lives beside the package's sources, or in "
        "NUMBA_CACHE_DIR when that is set.",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from tqdm import tqdm

    from tomoscope.fourier import warmup

    even, odd = list(warmup.WARM_EVEN), list(warmup.WARM_ODD)
    total = len(even) + len(odd)
    tty = sys.stderr.isatty()
    print(f"tomoscope warm-up: compiling the engine's kernels into numba's cache, {total} small "
          f"evaluations (asterisms of {', '.join(str(k) for k in even + odd)} stars); about a "
          "minute on a fresh install, a second once cached", file=sys.stderr, flush=True)
    bar = tqdm(total=total, desc="warm-up", unit="kernel set", file=sys.stderr, disable=not tty,
               dynamic_ncols=True)

    def step(n_lgs: int, done: int, total: int) -> None:
        kind = "symmetric real solve" if n_lgs in even else "complex solve"
        bar.set_postfix_str(f"{n_lgs} stars, {kind}")
        bar.update(1)
        if not tty:
            print(f"tomoscope warm-up: [{done}/{total}] {n_lgs} star{'s' if n_lgs > 1 else ''}, "
                  f"{kind}", file=sys.stderr, flush=True)
        if done == len(even):
            # the odd numbers of stars are compiled by a second process meanwhile, then loaded
            bar.set_postfix_str("odd numbers of stars: compiled by a second process, loading")

    try:
        seconds = warmup.warm_up(progress=step)
    finally:
        bar.close()
    print(f"tomoscope warm-up: the engine's kernels are compiled and cached ({seconds:.1f} s)")
    return 0
