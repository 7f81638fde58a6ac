"""Warm-up: the engine's kernels compiled (or loaded from numba's cache) before any request,
and the memory of a first large evaluation made ahead."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from tomoscope.fourier import kernels, unrolled
from tomoscope.fourier.chi import SERIAL_BELOW
from tomoscope.fourier.sizing import PROFILE_CHUNK
from tomoscope.fourier.system import SystemConfig


def warm(n_lgs: int, system: SystemConfig | None = None) -> None:
    """One small evaluation through the lane and node kernels of an asterism of n_lgs stars."""
    from tomoscope.fourier.engine import tomographic_error
    from tomoscope.fourier.plan import unobserved

    s = (SystemConfig() if system is None else system).replace(n_lgs=n_lgs)
    h = np.array([0.0, 4000.0, 12000.0])
    j = np.array([2e-13, 6e-14, 3e-14])
    with unobserved():  # compilation, not the machine's speed
        tomographic_error(h, j, s, [1.0])
        tomographic_error(h, np.tile(j, (SERIAL_BELOW, 1)), s, [1.0])
    t = np.zeros((1, 4, 8))
    kernels.gather_lanes(t, t, np.zeros(8, dtype=np.int64), np.arange(8), t.copy(), t.copy())


def cached_on_disk(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache holds an index for this kernel (False when unknown)."""
    try:
        return bool(os.path.exists(dispatcher._cache._cache_file._index_path))
    except Exception:  # numba's cache internals: any change there just disables the shortcut
        return False


def prime(heights_m: ArrayLike, system: SystemConfig | None = None,
          asterism_max_arcmin: float = 6.0) -> float:
    """Make ahead, for an altitude grid, what the first large evaluation on it would make: the
    phase table up to ``asterism_max_arcmin`` (shorter tables are its first columns) and one
    chunk's table memory, its products' temporaries and a gather's copies in the scratch pool
    (so that the first request does not pay their page faults). One evaluation of
    PROFILE_CHUNK smooth profiles at that diameter; returns the seconds it took."""
    import time

    from tomoscope.fourier.engine import tomographic_error
    from tomoscope.fourier.plan import unobserved

    t0 = time.perf_counter()
    h = np.asarray(heights_m, dtype=float)
    j = np.full((PROFILE_CHUNK, h.size), 1e-13 / max(h.size, 1))
    j[::2] *= np.linspace(0.2, 3.0, h.size)  # two shapes: some refined, so a gather happens
    with unobserved():  # first touches of fresh memory, not the machine's speed
        tomographic_error(h, j, system, [asterism_max_arcmin])
    return time.perf_counter() - t0


_MEASURED: list[bool] = []
_MEASURED_LOCK = threading.Lock()
SPEED_STARS = tuple(range(1, 13))
SPEED_PROFILES = 256
SPEED_SMALL = 32
"""The calls that measure the machine's speed at warm-up: for each number of stars of the
dashboard's range (each kernel's speed against its nominal cost is its own), after a call of a
few profiles at 2′ that makes its phase table and plans, two lane-kernel calls of SPEED_SMALL
profiles (the quicker kept) and one of SPEED_PROFILES: the line through their times separates
the per-call fixed cost from the per-evaluation speed (a large call spreads the fixed cost the
small ones pay); two calls of one profile (the node kernel, on one thread) measure that
path's fixed cost."""


def measure_speed(system: SystemConfig | None = None) -> float:
    """The engine's speed factors (measured over nominal time, per number of stars and of all)
    and per-call fixed costs (per number of stars) set by a few ordinary evaluations, so that
    the first estimates are in this machine's units rather than the reference's: for each
    number of stars a call of a few profiles makes the phase table and interpolation plans
    (unobserved), then two of SPEED_SMALL and one of SPEED_PROFILES are timed
    (``plan.split_fixed``). Returns the factor of all in force after them. A few seconds on 2
    cores, once per process: a later call (another app's warm-up in the same process) returns
    the factor kept, which the engine's own calls keep up to date."""
    import time

    from tomoscope.fourier.engine import tomographic_error
    from tomoscope.fourier.plan import (
        NOMINAL,
        make_plan,
        observe_primed,
        set_fixed_seconds,
        speed_factor,
        split_fixed,
        unobserved,
    )

    with _MEASURED_LOCK:
        if _MEASURED:
            return speed_factor()
        _MEASURED.append(True)
    base = SystemConfig() if system is None else system
    h = np.linspace(0.0, 20e3, 35)
    rng = np.random.default_rng(0)
    j = rng.uniform(1e-16, 5e-15, (SPEED_PROFILES, h.size)) * np.exp(-h / 6e3)
    ast = np.array([2.0])
    for k in SPEED_STARS:
        s = base.replace(n_lgs=k)
        times = []
        with unobserved():
            tomographic_error(h, j[:SERIAL_BELOW * 8], s, ast)
            for n in (SPEED_SMALL, SPEED_SMALL, SPEED_PROFILES, 1, 1):
                t0 = time.perf_counter()
                tomographic_error(h, j[:n], s, ast)
                times.append(time.perf_counter() - t0)
        # a call of one profile runs the node kernel on one thread: its fixed cost is its own
        # (about its whole time, the quicker of two)
        one = min(times[3:])
        # the quicker of two short calls: load slows a short call most, and a fixed cost
        # too high would lower the long calls' factor
        times = [min(times[:2]), times[2]]
        small, big = (make_plan(h, s, ast, n, "auto") for n in (SPEED_SMALL, SPEED_PROFILES))
        fixed, _ = split_fixed(times[0], small.evaluation_seconds(NOMINAL, set_up=False),
                               times[1], big.evaluation_seconds(NOMINAL, set_up=False))
        set_fixed_seconds(k, fixed)
        set_fixed_seconds(k, one, serial=True)
        observe_primed(big, times[1])
    return speed_factor()


WARM_EVEN = (*unrolled.CENTROSYMMETRIC_LANES, unrolled.MAX_UNROLLED + 2)
WARM_ODD = (*unrolled.GENERAL_LANES, unrolled.MAX_UNROLLED + 1)
"""Numbers of stars whose evaluation runs every kernel of the default path: each written-out
lane kernel, the generic ones (above MAX_UNROLLED) and the node kernels."""

ENGINE_KERNELS = (
    *unrolled.CENTROSYMMETRIC_LANES.values(),
    *unrolled.GENERAL_LANES.values(),
    kernels.integrate_centrosymmetric_lanes,
    kernels.integrate_general_lanes,
    kernels.integrate_centrosymmetric_nodes,
    kernels.integrate_general_nodes,
    kernels.gather_lanes,
)
"""The kernels the engine's default path runs (:func:`warm_up` compiles them)."""


def _die_with_parent() -> None:
    """In the compiling child: end with the process that started it (Linux), so that a server
    stopped during its warm-up leaves no compiler running behind it."""
    import ctypes
    import signal

    try:
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (AttributeError, OSError):  # not Linux: the parent's wait still bounds it
        pass


def warm_up(system: SystemConfig | None = None,
            progress: Callable[[int, int, int], None] | None = None) -> float:
    """Compile (or load from numba's on-disk cache) every kernel the engine's default path runs.

    One small evaluation through each: lanes of profiles and lanes of nodes, with the real
    symmetric solve (even numbers of stars) and the complex one (odd). When the complex kernels
    are not in the on-disk cache yet (a fresh install), a child process compiles them into it
    while this one compiles the real ones (numba compiles one function at a time per process),
    and this process then loads them; then the machine's speed is measured
    (:func:`measure_speed`). A server calls this at start, in the background, so that no
    request pays the compilation; returns the seconds it took. ``progress(n_lgs, done,
    total)`` is called after each of the ``total`` small evaluations.
    """
    import subprocess
    import sys
    import time

    t0 = time.perf_counter()
    child = None
    odd_cached = all(cached_on_disk(k) for k in unrolled.GENERAL_LANES.values())
    if (os.cpu_count() or 1) > 1 and not (odd_cached
                                         and cached_on_disk(kernels.integrate_general_lanes)):
        try:
            child = subprocess.Popen(
                [sys.executable, "-c", "from tomoscope.fourier.warmup import WARM_ODD, warm; "
                 "[warm(k) for k in WARM_ODD]"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )
        except OSError:
            child = None
    total = len(WARM_EVEN) + len(WARM_ODD)
    for done, k in enumerate(WARM_EVEN, 1):
        warm(k, system)
        if progress is not None:
            progress(k, done, total)
    if child is not None:
        try:
            child.wait(timeout=900)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    for done, k in enumerate(WARM_ODD, len(WARM_EVEN) + 1):
        warm(k, system)
        if progress is not None:
            progress(k, done, total)
    from tomoscope.fourier.plan import prepare

    prepare()  # the plans' sizes for every number of stars: refusals stay prompt
    measure_speed(system)  # the first estimates in this machine's units
    return time.perf_counter() - t0
