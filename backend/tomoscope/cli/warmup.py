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
    from tomoscope.fourier.engine import warm_up

    seconds = warm_up()
    print(f"tomoscope warm-up: the engine's kernels are compiled and cached ({seconds:.1f} s)")
    return 0
