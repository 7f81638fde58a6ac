"""The fast Fourier engine: on-axis MMSE tomographic error of many profiles in one call.

Model (DESIGN.md section 3; Neichel, Fusco & Conan 2009, JOSA A 26, 219): per spatial frequency
the K guide-star Shack-Hartmann measurements are combined by the MMSE reconstructor whose prior is
the true profile; one DM at the ground applies the on-axis estimate. The residual PSD
R(f) = T(f) + Π(f) N(f) (tomographic error plus the piston-filtered propagated noise) is
integrated over the DM-controlled square |fx|, |fy| < 1/(2 pitch).

Speed comes from the structure of the problem:
- every entry of the K × K covariance depends on f only through samples of the profile's 1-D
  transform χ(u) = Σ_l J_l exp(2iπ h'_l u); χ is tabulated once per profile on a uniform grid in u
  (one matrix product for a whole database sharing an altitude grid) and interpolated;
- for centrosymmetric asterisms the solve is a real symmetric one (see kernels.py);
- a polar Gauss rule over one quadrant with panels on the asterism's mirror lines
  (quadrature.py), in a sequence of orders: each profile is integrated at two successive orders,
  whose difference estimates the error, and refined to the next order while it exceeds ``rtol``.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.cache import MemoryCache
from tomoscope.fourier import kernels, unrolled
from tomoscope.fourier.geometry import layer_geometry
from tomoscope.fourier.quadrature import (
    MAX_LEVEL,
    MIDDLE_OCTAVES,
    PolarRule,
    middle_octaves,
    polar_rule,
)
from tomoscope.fourier.reference import REG_FLOOR
from tomoscope.fourier.spectrum import piston_filter, sh_response2, von_karman_unit_psd
from tomoscope.fourier.system import ARCMIN, MAX_ASTERISM_ARCMIN, SystemConfig, SystemConfigError

ENGINE_VERSION = "2.3.0"
"""Changes whenever a result of the engine changes; error databases store it (staleness)."""

START_LEVEL = 1
"""Quadrature level every profile is evaluated at, with the next one to estimate its error."""
POINTS_PER_PERIOD = 96
"""Table samples per period of the fastest term of χ(u) (the highest stretched altitude)."""
PROFILE_CHUNK = 1024
"""Most profiles in one chunk: the χ tables, and the refinement, are made chunk by chunk."""
CHUNK_TABLE_BYTES = 168 * 1024 * 1024
"""Budget of one chunk's χ tables: a chunk holds PROFILE_CHUNK profiles, fewer when the table is
long (wide asterisms, high layers: up to 7.7′ on the default database's altitudes 1024, 768 at
10′)."""
TABLE_PEAK_BYTES = 16
"""Bytes per table sample and profile of a chunk's tables: re and im."""
TABLE_GROUP_BLOCKS = 8
"""Blocks of a chunk's tables made by one matrix product (on one thread, into a temporary of
n_table × TABLE_GROUP_BLOCKS · lanes samples: 34 MB at 6′ on the default database)."""
GATHER_ROWS = 256
"""Refined profiles whose tables are gathered into lane blocks at a time (four blocks, so that
two threads share them evenly)."""
GATHER_PEAK_BYTES = 24
"""Bytes per table sample and gathered profile at the gather's peak: the gathered re and im
(16), and half as much again of margin (the gather, ``kernels.gather_lanes``, makes no
temporary; numpy's fancy indexing, before it, made one of 8)."""
POOL_ROWS = 512
POOL_BYTES = 48 * 1024 * 1024
"""Profiles refined past level START_LEVEL + 1, at most, whose tables wait (copied out of their
chunk, one row each, within POOL_BYTES) to be refined together with those of the next chunks:
a chunk refines a few of its profiles at each asterism (7-8 of 1024 on the percentile track),
which in blocks of eight lanes, each with its own gather, cost 4-7 × as much per node as a full
block of 64."""
SERIAL_BELOW = 2
"""Fewer profiles than this (one) run on one thread, lanes of nodes; two or more run in lanes of
profiles (a set of 2-7 in one block of 8 lanes: faster than the node kernel from two on)."""


@dataclass
class EngineResult:
    """Errors in nm at the science wavelength, shape ``cn2dh.shape[:-1] + (n_asterisms,)``.

    ``total_nm² = tomography_nm² + noise_nm²``. ``rel_error_estimate`` is the estimated relative
    quadrature error of ``total_nm`` (in nm: half the relative difference of the variance from the
    rule of the order below, which the returned, finer rule usually beats). ``level`` is the
    quadrature level used.
    """

    asterisms_arcmin: NDArray[np.float64]
    total_nm: NDArray[np.float64]
    tomography_nm: NDArray[np.float64]
    noise_nm: NDArray[np.float64]
    rel_error_estimate: NDArray[np.float64]
    level: NDArray[np.int64] = field(repr=False)

    def as_dict(self, index: tuple[int, ...] = ()) -> dict[str, Any]:
        return {
            "asterisms_arcmin": self.asterisms_arcmin.tolist(),
            "tomo_nm": self.total_nm[index].tolist(),
            "tomography_nm": self.tomography_nm[index].tolist(),
            "noise_nm": self.noise_nm[index].tolist(),
        }


def _is_centrosymmetric(system: SystemConfig) -> bool:
    return system.n_lgs % 2 == 0


def _slots(
    system: SystemConfig, asterism_arcmin: float, general: bool = False
) -> dict[str, NDArray[Any]]:
    """Direction vectors v_s with u = f·v_s of the distinct table samples a node needs.

    Slots refer to a vector or to its opposite (χ(−u) = χ(u)*): a negative slot number −(s + 1)
    means the conjugate of slot s. For the hexagon the 12 entries of the real 6 × 6 system need
    only 9 distinct samples (α_k + α_k' and α_k − α_k' are often ± another star's direction).
    """
    alpha = system.guide_star_directions(asterism_arcmin)
    K = alpha.shape[0]
    scale = max(float(np.abs(alpha).max()), 1e-300)
    vecs: list[NDArray[np.float64]] = []

    def slot(v: NDArray[np.float64]) -> int:
        for s, w in enumerate(vecs):
            if np.allclose(v, w, rtol=0, atol=1e-12 * scale):
                return s
            if np.allclose(v, -w, rtol=0, atol=1e-12 * scale):
                return -(s + 1)
        vecs.append(v)
        return len(vecs) - 1

    if _is_centrosymmetric(system) and not general:
        m = K // 2
        sx = np.array([slot(alpha[k]) for k in range(m)], dtype=np.int64)
        sb = np.zeros((m, m), dtype=np.int64)
        sc = np.zeros((m, m), dtype=np.int64)
        for k in range(m):
            for kk in range(k, m):
                if kk > k:
                    sb[k, kk] = slot(alpha[k] - alpha[kk])
                sc[k, kk] = slot(alpha[k] + alpha[kk])
        return {"vecs": np.array(vecs), "x": sx, "b": sb, "c": sc}
    sx = np.array([slot(alpha[k]) for k in range(K)], dtype=np.int64)
    sd = np.zeros((K, K), dtype=np.int64)
    for k in range(K):
        for kk in range(k + 1, K):
            sd[k, kk] = slot(alpha[k] - alpha[kk])
    return {"vecs": np.array(vecs), "x": sx, "d": sd}


def _interp_plan(u: NDArray[np.float64], du: float, n_table: int):
    """Index and INTERP_POINTS-point Lagrange weights for χ(u) from a table at u_i = (i − guard) Δu.

    χ(−u) = χ(u)* (real layers), so only u ≥ 0 is tabulated; the returned flag marks u < 0.
    """
    pos = np.abs(u) / du + kernels.TABLE_GUARD
    i = np.floor(pos).astype(np.int64)
    if i.size and i.max() + kernels.INTERP_POINTS - kernels.INTERP_BACK - 1 >= n_table:
        raise AssertionError("χ table too short for the quadrature nodes")
    t = (pos - i)[..., None]
    nodes = np.arange(kernels.INTERP_POINTS) - kernels.INTERP_BACK
    w = np.ones(t.shape[:-1] + (kernels.INTERP_POINTS,))
    for a, na in enumerate(nodes):
        for nb in nodes:
            if nb != na:
                w[..., a] *= (t[..., 0] - nb) / (na - nb)
    return i, np.ascontiguousarray(w), u < 0


@dataclass
class _NodeData:
    rule: PolarRule
    phi0: NDArray[np.float64]
    pist: NDArray[np.float64]
    eps: NDArray[np.float64]


def _node_data(system: SystemConfig, level: int, middle: int = MIDDLE_OCTAVES) -> _NodeData:
    rule = polar_rule(system.cutoff_frequency, level, system.n_lgs, middle)
    f = np.hypot(rule.fx, rule.fy)
    pist = piston_filter(f, system.telescope_diameter_m)
    phi0 = von_karman_unit_psd(f**2, system.wavelength_m, system.outer_scale_m) * pist
    g = sh_response2(rule.fx, rule.fy, system.subaperture_m) * phi0
    eps = system.noise_rad2_at_science / g
    return _NodeData(rule, phi0, pist, eps)


NODE_CACHE_BYTES = 32 * 1024 * 1024
PLAN_CACHE_BYTES = 160 * 1024 * 1024
"""Memory kept for spectra at the nodes and for interpolation plans, shared by every thread
(least recently used out first; tomoscope.cache)."""
_NODES = MemoryCache(NODE_CACHE_BYTES)
_PLANS = MemoryCache(PLAN_CACHE_BYTES)


def _cached(cache: MemoryCache, key: tuple[Any, ...], make: Any) -> Any:
    return cache.get_or_compute(key, make)


def _plan(
    system: SystemConfig,
    level: int,
    asterism: float,
    du: float,
    n_table: int,
    general: bool = False,
):
    """Profile-independent data of one quadrature level (nodes, spectra, interpolation plan).

    Two caches: the spectra at the nodes (small) per system, and the interpolation plan (the
    large part: an index and weights per node and table sample) per node set, asterism and
    table, so that systems differing only in noise, wavelength, L0 or subaperture (the jobs a
    user asks for) share it.
    """
    middle = middle_octaves(asterism)
    node_key = (
        system.cutoff_frequency,
        system.n_lgs,
        system.telescope_diameter_m,
        system.subaperture_m,
        system.outer_scale_m,
        system.noise_rad2_at_science,
        system.wavelength_m,
        level,
        middle,
    )
    nd = _cached(_NODES, node_key, lambda: _node_data(system, level, middle))

    def interpolation() -> tuple[Any, ...]:
        sl = _slots(system, asterism, general)
        u = np.outer(nd.rule.fx, sl["vecs"][:, 0]) + np.outer(nd.rule.fy, sl["vecs"][:, 1])
        return (sl, *_interp_plan(u, du, n_table))

    plan_key = (system.cutoff_frequency, system.n_lgs, level, asterism, du, n_table, general)
    sl, idx, w, cj = _cached(_PLANS, plan_key, interpolation)
    return nd, sl, idx, w, cj


def chunk_rows(n_table: int) -> int:
    """Profiles per chunk for a χ table of ``n_table`` samples: its tables stay within
    CHUNK_TABLE_BYTES. An even number of lane blocks (two threads share them evenly: an odd
    count left one idle for a block, 8 % of the time at 11 blocks), one block at the least."""
    rows = CHUNK_TABLE_BYTES // (TABLE_PEAK_BYTES * max(int(n_table), 1))
    pair = 2 * kernels.PROFILE_LANES
    if rows >= PROFILE_CHUNK:
        return PROFILE_CHUNK
    return int(max(kernels.PROFILE_LANES, rows // pair * pair))


def _table_reach(system: SystemConfig, asterism_max_arcmin: float, general: bool) -> float:
    """max(|vx| + |vy|) over the slot vectors v of the widest asterism (rad): u = f·v reaches at
    most fc times it on the controlled square |fx|, |fy| ≤ fc. For three stars it is 0.84 of
    √2 Θ, the bound the table was made to before (their differences are 0.87 Θ long, and none
    lies on a diagonal of the square), for the hexagon 0.97."""
    return asterism_max_arcmin * _reach_per_arcmin(system.n_lgs, general)


@lru_cache(maxsize=64)
def _reach_per_arcmin(n_lgs: int, general: bool) -> float:
    # the slot vectors scale with Θ and depend only on the number of stars (finding them takes
    # milliseconds: as long as a whole evaluation of one profile)
    vecs = _slots(SystemConfig(n_lgs=n_lgs), 1.0, general)["vecs"]
    return float(np.abs(vecs).sum(axis=1).max()) if len(vecs) else 0.0


def _table_spacing(h_stretched_max: float, asterism_max_arcmin: float, cutoff: float,
                   reach: float | None = None):
    """Spacing and length of the χ table.

    The spacing resolves the fastest term of χ, exp(2iπ h'_max u), with POINTS_PER_PERIOD
    samples; h'_max is rounded up to a multiple of 5 km so that databases on similar grids share
    cached interpolation plans. u = f·v reaches at most fc ``reach`` (:func:`_table_reach`),
    and in any case √2 fc |α_k ± α_k'| ≤ √2 fc Θ.
    """
    hq = 5000.0 * np.ceil(max(h_stretched_max, 1.0) / 5000.0)
    du = 1.0 / (hq * POINTS_PER_PERIOD)
    u_max = (np.sqrt(2.0) * cutoff * asterism_max_arcmin * ARCMIN if reach is None
             else cutoff * reach)
    n_table = int(np.ceil(u_max / du)) + 2 * kernels.TABLE_GUARD + 2
    return du, n_table


PHASE_CACHE_BYTES = 128 * 1024 * 1024
PHASE_ROUND = 1024
"""Table samples the phase table is made in multiples of (about 0.75′ on the default grid)."""
_PHASES = MemoryCache(PHASE_CACHE_BYTES)


def _phase_table(
    hs: NDArray[np.float64], du: float, n_table: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """cos and sin of 2π h'_l u_i, (layers × table): χ = J @ cos + i J @ sin for any profile.

    It depends only on the altitude grid, so it is kept for the next call (one profile at a
    time through the API costs mostly this otherwise). It is made PHASE_ROUND samples at a time
    and a call gets the first n_table columns: the samples are the same whatever the length, so
    nearby asterism diameters (a slider's successive positions) share one table.
    """
    n_made = PHASE_ROUND * -(-n_table // PHASE_ROUND)

    def make() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        u_tab = (np.arange(n_made) - float(kernels.TABLE_GUARD)) * du
        phase = 2.0 * np.pi * np.outer(hs, u_tab)
        return np.cos(phase), np.sin(phase)

    key = (np.ascontiguousarray(hs).tobytes(), du, n_made)
    cos_t, sin_t = _PHASES.get_or_compute(key, make)
    return cos_t[:, :n_table], sin_t[:, :n_table]


def _lane_count(n_profiles: int) -> int:
    """Lanes of the profile kernel for n profiles: PROFILE_LANES, or fewer (a multiple of 8) so
    that a small set is padded little and still makes two blocks for the threads."""
    if n_profiles >= 2 * kernels.PROFILE_LANES:
        return kernels.PROFILE_LANES
    return max(8, 8 * -(-n_profiles // 16))


def _padded(cols: NDArray[np.int64], lanes: int) -> NDArray[np.int64]:
    # columns padded to a multiple of the lane count with copies of the last one
    pad = (-cols.size) % lanes
    return np.concatenate([cols, np.full(pad, cols[-1])]) if pad else cols


_BLAS: dict[str, Any] = {"controller": None, "limit": None, "users": 0}
_BLAS_LOCK = threading.Lock()


class _SingleThreadedBlas:
    """A context in which BLAS runs on the calling thread only (threadpoolctl). BLAS's thread
    count is one setting for the whole process: the first of concurrent users sets it, the last
    one out restores it (one ``limit`` each would restore it out of order)."""

    def __enter__(self) -> None:
        with _BLAS_LOCK:
            if _BLAS["users"] == 0:
                if _BLAS["controller"] is None:
                    from threadpoolctl import ThreadpoolController

                    _BLAS["controller"] = ThreadpoolController()
                _BLAS["limit"] = _BLAS["controller"].limit(limits=1, user_api="blas")
            _BLAS["users"] += 1

    def __exit__(self, *exc: Any) -> None:
        with _BLAS_LOCK:
            _BLAS["users"] -= 1
            if _BLAS["users"] == 0:
                _BLAS["limit"].restore_original_limits()
                _BLAS["limit"] = None


def _table_threads() -> int:
    """Threads the table products run on: as many as numba's kernels use on this thread."""
    import numba

    return max(1, int(numba.get_num_threads()))


def _blocks_in_threads(fn: Any, n_blocks: int) -> None:
    """``fn(b)`` for b < n_blocks, on as many threads as the kernels use (numba's count for this
    thread), each product on one BLAS thread.

    The products of a chunk's tables (samples × layers by layers × 64 or 512) are too small for
    BLAS's own threads to pay: they reached about 24 GFLOP/s on two cores, and after each call
    they spin for a while, which slowed the kernel run right after the products by a fifth. A
    group of blocks per thread, BLAS single-threaded, reaches ~34 GFLOP/s, and the kernels then
    have the cores to themselves.
    """
    n_threads = min(_table_threads(), n_blocks)
    with _SingleThreadedBlas():
        if n_threads <= 1:
            for b in range(n_blocks):
                fn(b)
            return
        with ThreadPoolExecutor(n_threads, thread_name_prefix="tomoscope-tables") as ex:
            for _ in ex.map(fn, range(n_blocks)):
                pass


SCRATCH_KEEP_BYTES = 256 * 1024 * 1024
"""Idle table buffers kept for the next call, at most: one chunk's tables (CHUNK_TABLE_BYTES),
the products' temporaries and a gather's copies."""


class _Scratch:
    """Idle float64 buffers kept between calls. A fresh array of 100 MB costs 0.1-0.2 s of page
    faults at its first touch (as much as the products that fill it); a kept one nothing. Each
    buffer is lent whole to one caller at a time (``take``), and ``give`` returns it."""

    def __init__(self, keep: int) -> None:
        self.keep = keep
        self.idle: list[NDArray[np.float64]] = []
        self.lock = threading.Lock()

    def take(self, shape: tuple[int, ...]) -> NDArray[np.float64]:
        n = int(np.prod(shape))
        with self.lock:
            fits = [i for i, b in enumerate(self.idle) if b.size >= n]
            if fits:
                b = self.idle.pop(min(fits, key=lambda i: self.idle[i].size))
                return b[:n].reshape(shape)
        return np.empty(n).reshape(shape)

    def give(self, a: NDArray[np.float64] | None) -> None:
        if a is None:
            return
        root = a
        while isinstance(root.base, np.ndarray):
            root = root.base
        if root.dtype != np.float64 or root.ndim != 1 or root.nbytes > self.keep:
            return
        with self.lock:
            if any(b is root for b in self.idle):
                return
            self.idle.append(root)
            while sum(b.nbytes for b in self.idle) > self.keep:
                self.idle.pop(0)  # the longest idle

    def clear(self) -> None:
        with self.lock:
            self.idle.clear()


_SCRATCH = _Scratch(SCRATCH_KEEP_BYTES)


class _Tables:
    """The χ tables of a chunk of profiles, in blocks of lanes: ``re[b, i, l] + 1j im[b, i, l]``
    = χ_p(u_i) for profile p = b·lanes + l of the chunk.

    The lane kernel reads, at each node, a few samples of every lane of one block: with each
    block contiguous (n_table × lanes, a few MB) they stay in the core's cache, where one table
    of the whole chunk (samples × profiles) would be read 512 bytes per 8 kB row. Columns past
    the chunk's profiles repeat its last one. A few profiles get one lane per block, so that each
    profile's table is one contiguous row.
    """

    re: NDArray[np.float64]
    im: NDArray[np.float64]

    def __init__(self, js: NDArray[np.float64], cos_t: NDArray[np.float64],
                 sin_t: NDArray[np.float64]) -> None:
        n_rows = js.shape[0]
        self.n_rows = n_rows
        self.lanes = _lane_count(n_rows) if n_rows >= SERIAL_BELOW else 1
        cols = _padded(np.arange(n_rows), self.lanes)
        n_blocks = cols.size // self.lanes
        n_table = cos_t.shape[1]
        shape = (n_blocks, n_table, self.lanes)
        # memory already mapped: the previous chunk's or an earlier call's (~100 MB per chunk)
        self.re, self.im = _SCRATCH.take(shape), _SCRATCH.take(shape)
        cos_tt, sin_tt = cos_t.T, sin_t.T
        lanes = self.lanes

        # up to TABLE_GROUP_BLOCKS blocks in one product (samples × layers by layers × 512),
        # then each block's columns copied out: twice the rate of one product per block; fewer
        # when a small chunk would otherwise leave a thread idle
        per = max(1, min(TABLE_GROUP_BLOCKS, -(-n_blocks // _table_threads())))

        def group(g: int) -> None:
            b0 = g * per
            b1 = min(b0 + per, n_blocks)
            jb = js[cols[b0 * lanes : b1 * lanes]].T
            if b1 - b0 == 1:
                np.matmul(cos_tt, jb, out=self.re[b0])
                np.matmul(sin_tt, jb, out=self.im[b0])
                return
            tmp = _SCRATCH.take((n_table, (b1 - b0) * lanes))
            try:
                for t, dst in ((cos_tt, self.re), (sin_tt, self.im)):
                    np.matmul(t, jb, out=tmp)
                    dst[b0:b1] = tmp.reshape(n_table, b1 - b0, lanes).transpose(1, 0, 2)
            finally:
                _SCRATCH.give(tmp)

        _blocks_in_threads(group, -(-n_blocks // per))

    @classmethod
    def holding(cls, n_rows: int, n_table: int) -> _Tables:
        """Room for the tables of n_rows profiles, one lane per block, filled by the caller."""
        t = cls.__new__(cls)
        t.n_rows, t.lanes = n_rows, 1
        t.re, t.im = _SCRATCH.take((n_rows, n_table, 1)), _SCRATCH.take((n_rows, n_table, 1))
        return t

    def release(self) -> None:
        """Return the tables' memory to the scratch pool (the tables are not used after)."""
        _SCRATCH.give(self.re)
        _SCRATCH.give(self.im)

    def row(self, q: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One profile's table (re, im), contiguous."""
        b, lane = divmod(q, self.lanes)
        return (np.ascontiguousarray(self.re[b, :, lane]),
                np.ascontiguousarray(self.im[b, :, lane]))

    def complex(self) -> NDArray[np.complex128]:
        """(profiles × samples) complex, for the complex and scalar kernels."""
        t = (self.re + 1j * self.im).transpose(0, 2, 1).reshape(-1, self.re.shape[1])
        return np.ascontiguousarray(t[: self.n_rows])

    def blocks(self, todo: NDArray[np.int64]) -> tuple[Any, Any, NDArray[np.int64], int]:
        """Tables of the profiles ``todo`` in blocks for the lane kernel: the chunk's own when
        it is all of them, else gathered; with the chunk rows of the columns and the lanes."""
        if todo.size == self.n_rows and self.lanes > 1:
            cols = _padded(np.arange(self.n_rows), self.lanes)
            return self.re, self.im, cols, self.lanes
        lanes = _lane_count(todo.size)
        cols = _padded(todo, lanes)
        b, lane = np.divmod(cols, self.lanes)
        shape = (cols.size // lanes, self.re.shape[1], lanes)
        re, im = _SCRATCH.take(shape), _SCRATCH.take(shape)
        kernels.gather_lanes(self.re, self.im, b, lane, re, im)
        return re, im, cols, lanes


class _Level:
    """One quadrature level's profile-independent data, as the kernels take it."""

    def __init__(self, system: SystemConfig, level: int, asterism: float, du: float,
                 n_table: int, general: bool) -> None:
        self.nd, sl, self.idx, self.w, self.cj = _plan(
            system, level, asterism, du, n_table, general=general
        )
        self.centrosymmetric = "c" in sl
        self.slots = (sl["x"], sl["b"], sl["c"]) if self.centrosymmetric else (sl["x"], sl["d"])

    def spectra(self) -> tuple[Any, ...]:
        nd = self.nd
        return (nd.phi0, nd.pist, nd.eps, REG_FLOOR)


def _evaluate(tables: _Tables, todo: NDArray[np.int64], jt: NDArray[np.float64], lv: _Level,
              kernel: str) -> NDArray[np.float64]:
    """(∑ w T, ∑ w N) of the chunk's profiles ``todo`` at one level: the kernel dispatch.

    - many profiles: lanes of profiles (``integrate_*_lanes``, threaded over blocks);
    - a few: each profile alone, lanes of its nodes (``integrate_*_nodes``, this thread);
    - ``kernel="scalar"``: one profile and one node at a time, the reference of the others.

    The algebra is the real symmetric one for a centrosymmetric asterism, the complex Hermitian
    one otherwise (or always, with ``kernel="general"``).
    """
    if kernel == "scalar":
        out = np.empty((todo.size, 2))
        fn = kernels.integrate_centrosymmetric if lv.centrosymmetric else kernels.integrate_general
        fn(tables.complex(), todo, lv.idx, lv.w, lv.cj, *lv.slots, *lv.spectra(), jt,
           lv.nd.rule.weights, out)
        return out
    if todo.size >= SERIAL_BELOW and todo.size == tables.n_rows and tables.lanes > 1:
        return _evaluate_lanes(tables, todo, jt, lv)  # the chunk's own tables, no copy
    if todo.size < SERIAL_BELOW:
        return _evaluate_nodes(tables, todo, jt, lv)
    # the refined profiles' tables are gathered GATHER_ROWS at a time: the copies stay small
    out = np.empty((todo.size, 2))
    for k0 in range(0, todo.size, GATHER_ROWS):
        piece = todo[k0 : k0 + GATHER_ROWS]
        run = _evaluate_lanes if piece.size >= SERIAL_BELOW else _evaluate_nodes
        out[k0 : k0 + piece.size] = run(tables, piece, jt, lv)
    return out


def _lanes_kernel(lv: _Level) -> Any:
    """The lane kernel of a level: the one written out for its number of stars (unrolled.py),
    the generic one above MAX_UNROLLED stars, or with the complex solve at even K."""
    k = lv.slots[0].shape[0]
    if lv.centrosymmetric:
        return unrolled.CENTROSYMMETRIC_LANES.get(2 * k, kernels.integrate_centrosymmetric_lanes)
    return unrolled.GENERAL_LANES.get(k, kernels.integrate_general_lanes)


def _evaluate_lanes(tables: _Tables, todo: NDArray[np.int64], jt: NDArray[np.float64],
                    lv: _Level) -> NDArray[np.float64]:
    lanes_fn = _lanes_kernel(lv)
    tre, tim, cols, lanes = tables.blocks(todo)
    o = np.empty((cols.size, 2))
    lanes_fn(
        tre,
        tim,
        np.ascontiguousarray(tre[:, kernels.TABLE_GUARD, :].reshape(-1)),
        np.ascontiguousarray(jt[cols]),
        lv.idx,
        lv.w,
        lv.cj,
        *lv.slots,
        *lv.spectra(),
        lv.nd.rule.weights,
        o,
        lanes,
    )
    if tre is not tables.re:  # gathered copies
        _SCRATCH.give(tre)
        _SCRATCH.give(tim)
    return o[: todo.size]


def _evaluate_nodes(tables: _Tables, todo: NDArray[np.int64], jt: NDArray[np.float64],
                    lv: _Level) -> NDArray[np.float64]:
    nodes_fn = (kernels.integrate_centrosymmetric_nodes if lv.centrosymmetric
                else kernels.integrate_general_nodes)
    out = np.empty((todo.size, 2))
    for q, row in enumerate(todo):
        t_re, t_im = tables.row(int(row))
        nodes_fn(t_re, t_im, float(t_re[kernels.TABLE_GUARD]), float(jt[row]), lv.idx, lv.w,
                 lv.cj, *lv.slots, *lv.spectra(), lv.nd.rule.weights, out[q],
                 kernels.NODE_LANES)
    return out


@dataclass
class _Refinement:
    """Where the adaptive refinement of some rows stands: their sums at the last level
    evaluated, its error estimates and level, the rows still to refine (``todo``) and the level
    they go on at."""

    var_t: NDArray[np.float64]
    var_n: NDArray[np.float64]
    est: NDArray[np.float64]
    lev: NDArray[np.int64]
    previous: NDArray[np.float64]
    previous_diff: NDArray[np.float64]
    todo: NDArray[np.int64]
    level: int

    @classmethod
    def start(cls, n_rows: int) -> _Refinement:
        z = np.zeros(n_rows)
        return cls(z, z.copy(), z.copy(), np.zeros(n_rows, dtype=np.int64), z.copy(), z.copy(),
                   np.arange(n_rows), START_LEVEL)

    def take(self, todo: NDArray[np.int64]) -> _Refinement:
        """The rows ``todo`` alone (renumbered from 0), to go on elsewhere."""
        return _Refinement(self.var_t[todo], self.var_n[todo], self.est[todo], self.lev[todo],
                           self.previous[todo], self.previous_diff[todo],
                           np.arange(todo.size), self.level)


def _refine(evaluate: Any, state: _Refinement, rtol: float, until: int = MAX_LEVEL) -> _Refinement:
    """Adaptive refinement of one chunk at one asterism: ``evaluate(level, todo)`` gives
    (∑ w T, ∑ w N) of the rows ``todo``; updates ``state`` (the variances, error estimates and
    levels) level by level, through level ``until`` at the most, and returns it.

    Every row is evaluated at START_LEVEL and the next; it is accepted at the first level
    where half the relative difference from the level below is ≤ rtol, and past that first
    chance only when the last two differences both are (docs/engine.md, "The quadrature").
    A refinement stopped at ``until`` goes on from its state (its ``todo`` at its ``level``)
    with the same decisions as in one run.
    """
    st = state
    var_t, var_n, est, lev = st.var_t, st.var_n, st.est, st.lev
    previous, previous_diff = st.previous, st.previous_diff
    todo, level = st.todo, st.level
    while todo.size and level <= until:
        out = evaluate(level, todo)
        i0 = out[:, 0] + out[:, 1]
        var_t[todo] = out[:, 0]
        var_n[todo] = out[:, 1]
        lev[todo] = level
        if level > START_LEVEL:
            scale = np.where(i0 > 0, i0, 1.0)
            # relative errors in nm are half those of the variance
            e1 = 0.5 * np.abs(i0 - previous[todo]) / scale
            est[todo] = e1
            keep = e1 > rtol
            if level > START_LEVEL + 1:
                # Past the first accepted level, R(f) has features the coarse rules miss (few
                # discrete layers): two successive orders can then agree by chance, so two
                # successive differences must both be small.
                keep |= previous_diff[todo] > rtol
            previous_diff[todo] = e1
        else:
            keep = np.ones(todo.size, dtype=bool)
        if level >= MAX_LEVEL:
            todo = todo[:0]
            break
        previous[todo] = i0
        todo = todo[keep]
        level += 1
    st.todo, st.level = todo, level
    return st


def pool_rows(n_table: int) -> int:
    """Profiles the refinement pool holds for a χ table of ``n_table`` samples: POOL_ROWS
    within POOL_BYTES, or none when fewer than two full lane blocks would fit (each chunk then
    refines its own profiles)."""
    rows = min(POOL_ROWS, POOL_BYTES // (TABLE_PEAK_BYTES * max(int(n_table), 1)))
    return int(rows) if rows >= 2 * kernels.PROFILE_LANES else 0


class _Pool:
    """The profiles of the chunks done that are still refined past level START_LEVEL + 1: their
    tables (copied out of their chunk, one slot each) and, per asterism, where their refinement
    stands. ``flush`` refines them all together, asterism by asterism, in full lane blocks."""

    def __init__(self, capacity: int, n_table: int, n_asterisms: int, evaluate: Any,
                 store: Any, rtol: float) -> None:
        self.capacity = capacity
        self.tables = _Tables.holding(capacity, n_table)
        self.jt = np.empty(capacity)
        self.used = 0
        self.evaluate = evaluate  # (asterism index, level, tables, slots, jt) -> sums
        self.store = store  # (asterism index, rows of the call, refinement)
        self.rtol = rtol
        self.waiting: list[list[tuple[NDArray[np.int64], NDArray[np.int64], _Refinement]]] = [
            [] for _ in range(n_asterisms)]

    @classmethod
    def for_call(cls, n_profiles: int, n_table: int, n_asterisms: int, evaluate: Any,
                 store: Any, rtol: float) -> _Pool | None:
        rows = min(pool_rows(n_table), n_profiles)
        return cls(rows, n_table, n_asterisms, evaluate, store, rtol) if rows else None

    def add(self, tables: _Tables, jt: NDArray[np.float64], rows: NDArray[np.int64],
            states: list[_Refinement]) -> bool:
        """Take a chunk's profiles still to refine (``states[ia].todo``, chunk rows; ``rows``
        the call's rows of the chunk); False when they are more than the pool holds."""
        pending = np.unique(np.concatenate([st.todo for st in states]))
        if pending.size > self.capacity:
            return False
        if self.used + pending.size > self.capacity:
            self.flush()
        s0, s1 = self.used, self.used + pending.size
        b, lane = np.divmod(pending, tables.lanes)
        kernels.gather_lanes(tables.re, tables.im, b, lane,
                             self.tables.re[s0:s1], self.tables.im[s0:s1])
        self.jt[s0:s1] = jt[pending]
        slot = np.empty(rows.size, dtype=np.int64)
        slot[pending] = np.arange(s0, s1)
        for ia, st in enumerate(states):
            if st.todo.size:
                self.waiting[ia].append((rows[st.todo], slot[st.todo], st.take(st.todo)))
        self.used = s1
        return True

    def flush(self) -> None:
        for ia, parts in enumerate(self.waiting):
            if not parts:
                continue
            rows = np.concatenate([r for r, _, _ in parts])
            slots = np.concatenate([q for _, q, _ in parts])
            sts = [st for _, _, st in parts]
            st = _Refinement(
                np.concatenate([x.var_t for x in sts]), np.concatenate([x.var_n for x in sts]),
                np.concatenate([x.est for x in sts]), np.concatenate([x.lev for x in sts]),
                np.concatenate([x.previous for x in sts]),
                np.concatenate([x.previous_diff for x in sts]),
                np.arange(rows.size), sts[0].level)

            def evaluate(level: int, todo: NDArray[np.int64], ia: int = ia,
                         slots: NDArray[np.int64] = slots) -> NDArray[np.float64]:
                return self.evaluate(ia, level, self.tables, slots[todo], self.jt)

            self.store(ia, rows, _refine(evaluate, st, self.rtol))
        self.waiting = [[] for _ in self.waiting]
        self.used = 0

    def release(self) -> None:
        self.tables.release()


def _check_inputs(
    heights_m: ArrayLike, cn2dh: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    from tomoscope.atmosphere.profile import validate_layers

    h = np.asarray(heights_m, dtype=float)
    j = np.asarray(cn2dh, dtype=float)
    validate_layers(h, j)
    return h, j


def _check_asterisms(system: SystemConfig, asterisms_arcmin: ArrayLike | None) -> NDArray[Any]:
    if asterisms_arcmin is None:
        return np.array([system.asterism_diameter_arcmin], dtype=float)
    ast = np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float))
    if ast.ndim != 1 or ast.size == 0:
        raise SystemConfigError("asterisms_arcmin", "must be a non-empty list of diameters")
    if not np.all(np.isfinite(ast)) or np.any(ast < 0) or np.any(ast > MAX_ASTERISM_ARCMIN):
        raise SystemConfigError(
            "asterisms_arcmin", f"diameters must be within [0, {MAX_ASTERISM_ARCMIN}] arcmin"
        )
    return ast


def tomographic_error(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    system: SystemConfig | None = None,
    asterisms_arcmin: ArrayLike | None = None,
    *,
    rtol: float = 5e-3,
    kernel: str = "auto",
    cancelled: Any = None,
) -> EngineResult:
    """On-axis MMSE tomographic error of one or many profiles sharing an altitude grid.

    Parameters
    ----------
    heights_m : (L,) layer altitudes above the telescope at zenith, metres, strictly increasing.
    cn2dh : (..., L) integrated strengths J in m^(1/3) (zenith values; the system's zenith angle
        is applied here).
    system : the AO system (defaults: the reference system of DESIGN.md section 2).
    asterisms_arcmin : asterism diameters Θ to evaluate (default: the system's).
    rtol : target relative accuracy of ``total_nm``; profiles whose estimated quadrature error is
        larger are refined (up to the finest level).
    kernel : ``"auto"`` (the lane kernels: the real symmetric solve for centrosymmetric
        asterisms, the complex Hermitian one otherwise), ``"general"`` (the complex solve for
        every layout) or ``"scalar"`` (one profile and one node at a time): the last two are
        checks of the specialisations.
    cancelled : optional callable, asked between chunks of profiles (:func:`chunk_rows`); when it
        returns true the evaluation stops with :class:`Cancelled`.

    Returns
    -------
    EngineResult with arrays of shape ``cn2dh.shape[:-1] + (n_asterisms,)``.
    """
    system = SystemConfig() if system is None else system
    if kernel not in ("auto", "general", "scalar"):
        raise ValueError(f"kernel must be 'auto', 'general' or 'scalar', got {kernel!r}")
    h, j = _check_inputs(heights_m, cn2dh)
    ast = _check_asterisms(system, asterisms_arcmin)
    lead_shape = j.shape[:-1]
    jf = j.reshape(-1, h.size)
    n_prof = jf.shape[0]

    geo = layer_geometry(h, system)
    j_los = jf * geo.airmass
    j_tot = j_los.sum(axis=1)
    js = np.ascontiguousarray(j_los[:, geo.sensed])
    hs = geo.stretched_m[geo.sensed]
    j_sensed = js.sum(axis=1)

    var_t = np.zeros((n_prof, ast.size))
    var_n = np.zeros((n_prof, ast.size))
    est = np.zeros((n_prof, ast.size))
    lev = np.zeros((n_prof, ast.size), dtype=np.int64)

    # Nothing sensed (all layers above the LGS): the whole turbulence is the residual.
    blind = j_sensed <= 0
    if blind.any():
        nd = _node_data(system, MAX_LEVEL)
        var_t[blind] = (j_tot[blind] * np.dot(nd.rule.weights, nd.phi0))[:, None]
        lev[blind] = MAX_LEVEL

    general = kernel == "general"
    du, n_table = _table_spacing(
        float(hs.max()) if hs.size else 0.0, float(ast.max()), system.cutoff_frequency,
        _table_reach(system, float(ast.max()), general),
    )
    cos_t, sin_t = _phase_table(hs, du, n_table)

    live = np.flatnonzero(~blind)
    step = chunk_rows(n_table)

    def evaluate(ia: int, level: int, tables: _Tables, todo: NDArray[np.int64],
                 jt: NDArray[np.float64]) -> NDArray[np.float64]:
        lv = _Level(system, level, float(ast[ia]), du, n_table, general)
        return _evaluate(tables, todo, jt, lv, kernel)

    def store(ia: int, rows: NDArray[np.int64], st: _Refinement) -> None:
        var_t[rows, ia], var_n[rows, ia], est[rows, ia], lev[rows, ia] = (
            st.var_t, st.var_n, st.est, st.lev)

    # A chunk's profiles are evaluated at the first two levels; those refined further wait in
    # the pool, with the next chunks', to be refined in full lane blocks (a call of one chunk
    # refines them in the chunk, as does a chunk with more of them than the pool holds).
    pool = (_Pool.for_call(live.size, n_table, ast.size, evaluate, store, rtol)
            if kernel != "scalar" and live.size > step else None)
    until = START_LEVEL + 1 if pool is not None else MAX_LEVEL
    try:
        for c0 in range(0, live.size, step):
            if cancelled is not None and cancelled():
                raise Cancelled()
            rows = live[c0 : c0 + step]
            tables = _Tables(js[rows], cos_t, sin_t)
            jt = j_tot[rows]
            try:
                states = []
                for ia in range(ast.size):

                    def at(level: int, todo: NDArray[np.int64], ia: int = ia,
                           t: _Tables = tables, jt: NDArray[np.float64] = jt
                           ) -> NDArray[np.float64]:
                        return evaluate(ia, level, t, todo, jt)

                    st = _refine(at, _Refinement.start(rows.size), rtol, until)
                    store(ia, rows, st)
                    states.append((at, st))
                if pool is not None and not pool.add(tables, jt, rows, [st for _, st in states]):
                    for ia, (at, st) in enumerate(states):  # too many for the pool: here
                        if st.todo.size:
                            store(ia, rows, _refine(at, st, rtol))
            finally:
                tables.release()  # its memory, mapped, for the next chunk or call
        if pool is not None:
            if cancelled is not None and cancelled():
                raise Cancelled()
            pool.flush()
    finally:
        if pool is not None:
            pool.release()

    to_nm = system.wavelength_m * 1e9 / (2.0 * np.pi)
    var_t = np.maximum(var_t, 0.0)
    var_n = var_n * system.noise_variance_gain  # closed-loop convention, if asked (system.py)
    shape = lead_shape + (ast.size,)
    return EngineResult(
        asterisms_arcmin=ast,
        total_nm=(np.sqrt(var_t + var_n) * to_nm).reshape(shape),
        tomography_nm=(np.sqrt(var_t) * to_nm).reshape(shape),
        noise_nm=(np.sqrt(var_n) * to_nm).reshape(shape),
        rel_error_estimate=est.reshape(shape),
        level=lev.reshape(shape),
    )


class Cancelled(Exception):
    """An evaluation stopped because its ``cancelled`` callable said so."""


def _warm(n_lgs: int, system: SystemConfig | None = None) -> None:
    """One small evaluation through the lane and node kernels of an asterism of n_lgs stars."""
    s = (SystemConfig() if system is None else system).replace(n_lgs=n_lgs)
    h = np.array([0.0, 4000.0, 12000.0])
    j = np.array([2e-13, 6e-14, 3e-14])
    tomographic_error(h, j, s, [1.0])
    tomographic_error(h, np.tile(j, (SERIAL_BELOW, 1)), s, [1.0])
    t = np.zeros((1, 4, 8))
    kernels.gather_lanes(t, t, np.zeros(8, dtype=np.int64), np.arange(8), t.copy(), t.copy())


def _cached_on_disk(dispatcher: Any) -> bool:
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
    (a fresh 100 MB costs 0.1-0.2 s of page faults). One evaluation of PROFILE_CHUNK smooth
    profiles at that diameter; returns the seconds it took."""
    import time

    t0 = time.perf_counter()
    h = np.asarray(heights_m, dtype=float)
    j = np.full((PROFILE_CHUNK, h.size), 1e-13 / max(h.size, 1))
    j[::2] *= np.linspace(0.2, 3.0, h.size)  # two shapes: some refined, so a gather happens
    tomographic_error(h, j, system, [asterism_max_arcmin])
    return time.perf_counter() - t0


_WARM_EVEN = (*unrolled.CENTROSYMMETRIC_LANES, unrolled.MAX_UNROLLED + 2)
_WARM_ODD = (*unrolled.GENERAL_LANES, unrolled.MAX_UNROLLED + 1)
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


def warm_up(system: SystemConfig | None = None) -> float:
    """Compile (or load from numba's on-disk cache) every kernel the engine's default path runs.

    One small evaluation through each: lanes of profiles and lanes of nodes, with the real
    symmetric solve (even numbers of stars) and the complex one (odd). When the complex kernels
    are not in the on-disk cache yet (a fresh install), a child process compiles them into it
    while this one compiles the real ones (numba compiles one function at a time per process),
    and this process then loads them. A server calls this at start, in the background, so that
    no request pays the compilation; returns the seconds it took.
    """
    import subprocess
    import sys
    import time

    t0 = time.perf_counter()
    child = None
    odd_cached = all(_cached_on_disk(k) for k in unrolled.GENERAL_LANES.values())
    if (os.cpu_count() or 1) > 1 and not (odd_cached
                                         and _cached_on_disk(kernels.integrate_general_lanes)):
        try:
            child = subprocess.Popen(
                [sys.executable, "-c", "from tomoscope.fourier.engine import _WARM_ODD, _warm; "
                 "[_warm(k) for k in _WARM_ODD]"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )
        except OSError:
            child = None
    for k in _WARM_EVEN:
        _warm(k, system)
    if child is not None:
        try:
            child.wait(timeout=900)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    for k in _WARM_ODD:
        _warm(k, system)
    return time.perf_counter() - t0
