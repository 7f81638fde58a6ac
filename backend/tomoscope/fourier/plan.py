"""The plan of one engine call, and its cost: what :func:`~tomoscope.fourier.engine.
tomographic_error` will allocate and how long it will take, stated before anything is allocated.

The plan holds every size the call runs by (the χ table's spacing and length, the profiles per
chunk, the refinement pool's rows, the quadrature nodes of each level and the table samples a
node needs), all from :mod:`tomoscope.fourier.sizing` and the quadrature: the engine runs the
plan it is given, and the cost is counted from the same numbers. Nothing of a profile is needed
but the altitude grid and how many there are, so a caller can ask for the plan of a request
before accepting it (``plan_call``).

Memory: the peak the call allocates (numpy arrays, as tracemalloc counts them), made of the
profiles' line-of-sight copies and answers, the phase table (while made and kept), one chunk's
χ tables with its products' temporaries or its gathered copies, the refinement pool, and the
interpolation plans (those of the first two levels, kept in the engine's plan cache; one of a
deeper level, made for the refined profiles and dropped after; the temporaries of the block of
one being made). Time:
the same sizes times unit costs (:data:`NOMINAL`), scaled to this machine now by the engine's
own recent calls in this process of the same number of stars (the median of their measured
over nominal times: :func:`machine_speed`), with a stated margin (:data:`MARGIN`).

Both count the levels a profile is refined to on average, not the finest level for every
profile: profiles that refine deeper cost more, and the estimate says so with a margin
(:mod:`tomoscope.fourier.refined`, :func:`deepest_level`). The time is in this machine's
units from the start: a server's warm-up measures the speed factor
(``warmup.measure_speed``).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.fourier import dispatch, quadrature, refined, sizing, unrolled
from tomoscope.fourier.chi import SERIAL_BELOW, TABLE_GROUP_BLOCKS, TABLE_TILE_ROWS, lane_count
from tomoscope.fourier.geometry import layer_geometry
from tomoscope.fourier.levels import KEPT_THROUGH, PLAN_BLOCK_ELEMENTS, PLAN_CACHE_BYTES
from tomoscope.fourier.phase import PHASE_ROUND
from tomoscope.fourier.quadrature import MAX_LEVEL, middle_octaves, polar_rule
from tomoscope.fourier.refine import START_LEVEL
from tomoscope.fourier.refined import FINEST_OF_REFINED
from tomoscope.fourier.slots import candidate_vectors, reach_per_arcmin, table_reach
from tomoscope.fourier.system import MAX_ASTERISM_ARCMIN, MAX_GUIDE_STARS, SystemConfig

COMPRESSED_FINEST_SHARE = 0.4
"""Share of the refined profiles that reach the finest level when each profile is compressed
to a few equivalent layers (a strong layer high up): on 200 profiles of the shipped database
compressed to 1-16 layers, 36 % of the refined ones at 10′, 25 % at 4′ (5 % uncompressed)."""


REFINED_COUNTED = 0.3
"""Profiles expected refined from which the plan of the level they are refined to is counted
(with 0.3 expected, one profile or more is refined in about one call in four: that call
makes the deeper level's plan, a few MB to tens of MB)."""
FINEST_COUNTED = 0.3
"""Profiles expected at the finest level from which its plan is counted: at 0.3, one of them
appears in about one call in four (twelve stars at 3′ and 30°, 0.9 expected of 385: one did)."""
LIKELY_SHARE = 0.15
"""A call of few profiles counts their refinement when this share of profiles refines (one
profile with six stars at 6′ is refined one time in three on the shipped database, at 2′ one
time in eight; see :mod:`tomoscope.fourier.refined`)."""


def deepest_level(n_refined: float, share: float = 0.0, n_finest: float = 0.0) -> int:
    """Finest level whose interpolation plan the memory estimate counts, for the number of
    profiles expected to be refined (of a share ``share`` of them) and of those expected at
    the finest level: none, level START_LEVEL + 1; enough that one may be refined
    (REFINED_COUNTED, or a call of few profiles, one of which is likely refined), + 3; enough
    that one of them may reach the finest level (FINEST_COUNTED), MAX_LEVEL."""
    if n_refined < REFINED_COUNTED and share < LIKELY_SHARE:
        return START_LEVEL + 1
    if n_finest < FINEST_COUNTED:
        return START_LEVEL + 3
    return MAX_LEVEL


# bytes per element of each array family at its peak (temporaries included)
PHASE_MAKE_BYTES = 24  # the phase, then cos and sin: three live at once
PHASE_GRID_BYTES = 8  # per table sample: the grid u the phase is made of
PHASE_KEPT_BYTES = 16  # cos and sin
PLAN_MAKE_BYTES = 80  # u, position, index, offsets, 4 weights and a temporary (one block)
NODE_KEPT_BYTES = 48  # per node of a level: fx, fy, weight and three spectra, kept
NODE_MAKE_BYTES = 48  # per node of the level being made: its temporaries
PLAN_KEPT_BYTES = 41  # index (8), 4 Lagrange weights (32), conjugation flag (1)
PROFILE_BYTES = 8 * 2  # the line-of-sight copy of J and its sensed part, per layer
ANSWER_BYTES = 8 * 9  # variances, estimate, level and the answers made of them, per asterism
STATE_BYTES = 8 * 7  # a chunk's refinement state, per profile and asterism
BASE_BYTES = 256 * 1024  # slots, small arrays

GATHERED_OVER_EXPECTED = 4.0
"""The refined profiles whose tables the memory estimate counts gathered, over the number
expected to be refined (at most dispatch.GATHER_ROWS at a time)."""

GENERAL_SOLVE = 0.1
"""Cost of the complex K × K solve per K³, in units of the real solve's per m³."""
GENERIC_KERNEL = 1.5
"""Cost of the generic lane kernels' solve (above MAX_UNROLLED stars) against a written-out
one's."""
TABLE_COPY_LAYERS = 8
"""A chunk's tables copied out of their products, counted as this many layers more."""


@lru_cache(maxsize=128)
def _nodes(n_stars: int, middle: int) -> tuple[int, ...]:
    """Quadrature nodes per level (independent of the cut-off frequency)."""
    return tuple(polar_rule(1.0, level, n_stars, middle).size
                 for level in range(quadrature.MAX_LEVEL + 1))


@lru_cache(maxsize=128)
def _slot_count(n_lgs: int, general: bool) -> int:
    """Distinct table samples a node needs: the vectors :func:`tomoscope.fourier.slots.slots`
    keeps, counted equal up to sign at once rather than pair by pair (their number does not
    depend on the diameter Θ > 0; at Θ = 0 they are fewer)."""
    vecs = candidate_vectors(n_lgs, 1.0, general)
    scale = max(float(np.abs(vecs).max()), 1e-300)
    q = np.round(vecs / (1e-9 * scale)).astype(np.int64)
    # v and −v are one slot: the sign that makes the first non-zero component positive
    flip = (q[:, 0] < 0) | ((q[:, 0] == 0) & (q[:, 1] < 0))
    q[flip] *= -1
    return int(len(np.unique(q, axis=0)))


def prepare(max_stars: int = MAX_GUIDE_STARS) -> None:
    """Make ahead what a plan of any number of stars needs (the nodes of every level, the
    slot counts and the table's reach): a server does it at start, so that a refusal, which
    asks for the plans of several numbers of stars, is prompt."""
    for k in range(1, max_stars + 1):
        for middle in {middle_octaves(0.0), middle_octaves(MAX_ASTERISM_ARCMIN)}:
            _nodes(k, middle)
        for general in (False, True):
            _slot_count(k, general)
            reach_per_arcmin(k, general)


@dataclass(frozen=True)
class Cost:
    """Estimated peak memory (bytes) and time (s) of one engine call."""

    bytes: int
    seconds: float


@dataclass(frozen=True)
class EnginePlan:
    """The sizes one call of the engine runs by (see the module's docstring)."""

    system: SystemConfig
    asterisms_arcmin: NDArray[np.float64]
    kernel: str
    n_profiles: int
    """Profiles evaluated (those with sensed turbulence)."""
    n_layers: int
    n_sensed: int
    stretched_max_m: float
    driver_layer: int
    """Index of the layer with the highest stretched altitude (-1 if none is sensed)."""
    du: float
    n_table: int
    chunk: int
    """Profiles per chunk."""
    pool: int
    """Rows of the refinement pool (0: each chunk refines its own profiles)."""
    nodes: tuple[tuple[int, ...], ...]
    """Quadrature nodes per level, per asterism."""
    n_slots: int
    finest_share: float = FINEST_OF_REFINED
    """Least share of the refined profiles counted at the finest level (COMPRESSED_FINEST_SHARE
    for profiles of a few equivalent layers)."""

    def shares(self, asterism_arcmin: float) -> tuple[float, float]:
        """(refined, finest) shares of the profiles expected at diameter Θ
        (:mod:`tomoscope.fourier.refined`)."""
        x, k = self.system.airmass, self.system.n_lgs
        return (refined.refined_share(asterism_arcmin, x, k),
                refined.finest_share(asterism_arcmin, x, k, self.finest_share))

    @property
    def general(self) -> bool:
        return self.kernel == "general"

    @property
    def serial(self) -> bool:
        """One profile: the node kernel, on one thread (its own per-call fixed cost)."""
        return self.n_profiles < SERIAL_BELOW

    @property
    def until(self) -> int:
        """Level through which a chunk refines its own profiles (the pool takes them on)."""
        return START_LEVEL + 1 if self.pool else MAX_LEVEL

    def _chunk_padded(self) -> tuple[int, int]:
        """(profiles of a chunk padded to its lane blocks, lanes)."""
        rows = min(self.chunk, self.n_profiles)
        if rows < SERIAL_BELOW:
            return rows, 1
        lanes = lane_count(rows)
        return lanes * -(-rows // lanes), lanes

    def memory_parts(self, threads: int | None = None,
                     every_level: bool = False) -> dict[str, float]:
        """The peak's parts in bytes: ``inputs`` (the profiles' copies and answers) beside the
        larger of ``phase_made`` (the phase table while it is made) and the working set:
        ``phase`` kept, a chunk's ``tables``, their ``temporaries`` or ``gathered`` copies
        (the larger), the ``pool`` and the interpolation ``plans`` (the first two levels' of
        every asterism, the deepest level's the expected refinement reaches, or with
        ``every_level`` the finest level's: the bound of a call whose profiles refine to it),
        with the nodes and spectra of the levels counted)."""
        n = self.n_profiles
        n_ast = int(self.asterisms_arcmin.size)
        t = float(self.n_table)
        n_made = float(PHASE_ROUND * -(-self.n_table // PHASE_ROUND))
        threads = _threads() if threads is None else threads
        parts = {"base": float(BASE_BYTES),
                 "inputs": (PROFILE_BYTES * n * self.n_layers + ANSWER_BYTES * n * n_ast
                            + STATE_BYTES * min(self.chunk, n) * n_ast)}
        if n == 0:
            return parts
        padded, lanes = self._chunk_padded()
        blocks = max(padded // max(lanes, 1), 1)
        per = max(1, min(TABLE_GROUP_BLOCKS, -(-blocks // threads)))
        groups = min(threads, -(-blocks // per))
        shares = [self.shares(float(a)) for a in self.asterisms_arcmin]
        depths = [MAX_LEVEL if every_level
                  else min(deepest_level(n * q, q, n * f), MAX_LEVEL) for q, f in shares]
        if max(depths) > START_LEVEL + 1:  # some profiles refined: their tables gathered
            expected = n * max(q for q, _ in shares)
            rows = min(dispatch.GATHER_ROWS, padded,
                       max(SERIAL_BELOW, math.ceil(GATHERED_OVER_EXPECTED * expected)))
            gathered = (dispatch.GATHER_PEAK_BYTES * lane_count(rows)
                        * -(-rows // lane_count(rows)) * t
                        if rows >= SERIAL_BELOW else 0.0)
        else:
            gathered = 0.0
        # the first two levels' plans are kept (every asterism's); a deeper one is made for
        # the refined profiles and dropped after (levels.KEPT_THROUGH): one at a time
        kept = sum(sum(lv[START_LEVEL:KEPT_THROUGH + 1]) for lv in self.nodes) * self.n_slots
        deeper = max((lv[d] if d > KEPT_THROUGH else 0)
                     for lv, d in zip(self.nodes, depths, strict=True)) * self.n_slots
        largest_level = max(max(lv[START_LEVEL:d + 1])
                            for lv, d in zip(self.nodes, depths, strict=True))
        largest = largest_level * self.n_slots
        n_nodes = sum(sum(lv[START_LEVEL:d + 1]) for lv, d in zip(self.nodes, depths,
                                                                   strict=True))
        parts.update({
            "phase_made": (PHASE_MAKE_BYTES * self.n_sensed + PHASE_GRID_BYTES) * n_made,
            "phase": PHASE_KEPT_BYTES * self.n_sensed * n_made,
            "tables": sizing.TABLE_PEAK_BYTES * padded * t,
            "temporaries": (8 * per * lanes * (min(t, TABLE_TILE_ROWS) + self.n_sensed) * groups
                            if blocks > 1 else 0.0),
            "gathered": gathered,
            "pool": sizing.TABLE_PEAK_BYTES * self.pool * t,
            "plans": (min(PLAN_KEPT_BYTES * kept, PLAN_CACHE_BYTES) + PLAN_KEPT_BYTES * deeper
                      + PLAN_MAKE_BYTES * min(largest, PLAN_BLOCK_ELEMENTS)
                      + NODE_KEPT_BYTES * n_nodes + NODE_MAKE_BYTES * largest_level),
        })
        return parts

    def memory_bytes(self, threads: int | None = None, every_level: bool = False) -> int:
        """Peak bytes the call allocates (see :meth:`memory_parts`)."""
        p = self.memory_parts(threads, every_level)
        if "tables" not in p:
            return int(p["base"] + p["inputs"])
        working = (p["phase"] + p["tables"] + p["pool"] + max(p["temporaries"], p["gathered"])
                   + p["plans"])
        return int(min(p["base"] + p["inputs"] + max(p["phase_made"], working), 1e30))

    def terms(self, set_up: bool = True) -> dict[str, float]:
        """The counts the time is made of, one per unit cost of :class:`Speed`."""
        n = self.n_profiles
        k = self.system.n_lgs
        if k % 2 == 0 and not self.general:
            solve = float((k // 2) ** 3)  # the real m × m Cholesky, m = K/2
        else:
            solve = GENERAL_SOLVE * k**3  # the complex K × K one
        if k > unrolled.MAX_UNROLLED:
            solve *= GENERIC_KERNEL  # no written-out kernel: the generic lanes
        evaluations = 0.0
        planned = 0.0
        refined_shares = 0.0
        levels_planned = 0
        for a, lv in zip(self.asterisms_arcmin, self.nodes, strict=True):
            q, f = self.shares(float(a))
            deeper = lv[START_LEVEL + 2:MAX_LEVEL]  # the next two levels
            evaluations += n * (lv[START_LEVEL] + lv[START_LEVEL + 1] + q * sum(deeper)
                                + f * lv[MAX_LEVEL])
            d = min(deepest_level(n * q, q, n * f), MAX_LEVEL)
            planned += sum(lv[START_LEVEL:d + 1])
            levels_planned += d + 1 - START_LEVEL
            refined_shares += q
        t = float(self.n_table)
        n_made = float(PHASE_ROUND * -(-self.n_table // PHASE_ROUND))
        return {
            "node_s": evaluations,
            "slot_s": evaluations * self.n_slots,
            "solve_s": evaluations * solve,
            "table_s": n * (self.n_sensed + TABLE_COPY_LAYERS) * t,
            "gather_s": refined_shares * n * t,
            "phase_s": self.n_sensed * n_made if set_up else 0.0,
            "plan_s": planned * self.n_slots if set_up else 0.0,
            "find_s": k * k * self.n_slots * levels_planned if set_up else 0.0,
            "call_s": 1.0,
        }

    def seconds(self, speed: Speed | None = None, set_up: bool = True) -> float:
        """Estimated wall time on this machine now: MARGIN times the per-call fixed cost
        measured at warm-up for this number of stars plus the rest of the work at the speed
        factor in force (:func:`machine_speed`, :func:`fixed_seconds`); with ``speed``, the
        work at those unit costs, the per-call cost included. ``set_up=False`` leaves out what
        an identical earlier call has made and kept (the phase table and the interpolation
        plans)."""
        if speed is not None:
            work = sum(getattr(speed, name) * count
                       for name, count in self.terms(set_up).items())
            return float(min(work, 1e30))
        k = self.system.n_lgs
        work = (MARGIN * fixed_seconds(k, self.serial)
                + self.evaluation_seconds(machine_speed(k), set_up))
        return float(min(work, 1e30))

    def evaluation_seconds(self, speed: Speed | None = None, set_up: bool = True) -> float:
        """The work at the unit costs ``speed`` (NOMINAL when None) without the per-call cost
        (``call_s``): the part that grows with the call's profiles, levels and asterisms."""
        s = NOMINAL if speed is None else speed
        work = sum(getattr(s, name) * count for name, count in self.terms(set_up).items()
                   if name != "call_s")
        return float(min(work, 1e30))

    def observe(self, elapsed_s: float) -> None:
        """Tell the machine's speed the wall time of this plan's call (:func:`machine_speed`):
        its time less the per-call fixed cost, over its nominal work."""
        expected = self.evaluation_seconds(NOMINAL, set_up=False)
        set_up = self.evaluation_seconds(NOMINAL, set_up=True) - expected
        if expected >= OBSERVE_ABOVE_S and set_up < 0.25 * expected:
            _observe((elapsed_s - fixed_seconds(self.system.n_lgs, self.serial)) / expected,
                     self.system.n_lgs)

    def cost(self, set_up: bool = True) -> Cost:
        return Cost(self.memory_bytes(), self.seconds(set_up=set_up))


def _threads() -> int:
    """Threads the table products run on at most (numba's pool)."""
    import numba

    return max(1, int(numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]


def make_plan(heights_m: NDArray[np.float64], system: SystemConfig,
              asterisms: NDArray[np.float64], n_profiles: int, kernel: str,
              sensed: NDArray[np.bool_] | None = None,
              stretched_m: NDArray[np.float64] | None = None,
              finest_share: float = FINEST_OF_REFINED) -> EnginePlan:
    """The plan of a call on ``n_profiles`` profiles (``sensed``, ``stretched_m``: the layer
    geometry, when the caller has it)."""
    if sensed is None or stretched_m is None:
        geo = layer_geometry(heights_m, system)
        sensed, stretched_m = geo.sensed, geo.stretched_m
    hs = stretched_m[sensed]
    n_sensed = int(hs.size)
    if n_sensed:
        h_max = float(hs.max())
        driver = int(np.flatnonzero(sensed)[int(np.argmax(hs))])
    else:
        h_max, driver = 0.0, -1
    general = kernel == "general"
    theta = float(asterisms.max())
    h_table = h_max if math.isfinite(h_max) and h_max < 1e200 else 1e200
    du, n_table = _spacing(h_table, theta, system, general)
    chunk = sizing.chunk_rows(n_table)
    live = n_profiles if n_sensed else 0
    pool = (min(sizing.pool_rows(n_table), live)
            if kernel != "scalar" and live > chunk else 0)
    nodes = tuple(_nodes(system.n_lgs, middle_octaves(float(a))) for a in asterisms)
    return EnginePlan(system, asterisms, kernel, live, int(np.size(heights_m)), n_sensed,
                      h_max, driver, du, n_table, chunk, pool, nodes,
                      _slot_count(system.n_lgs, general), finest_share)


def _spacing(h_max: float, theta: float, system: SystemConfig, general: bool
             ) -> tuple[float, int]:
    """The table's spacing and length; a length past any memory (a layer just under the LGS)
    is kept as a float-sized int rather than overflowing."""
    reach = table_reach(system, theta, general)
    hq = 5000.0 * math.ceil(max(h_max, 1.0) / 5000.0)
    samples = system.cutoff_frequency * reach * hq * sizing.POINTS_PER_PERIOD
    if samples > 1e15:
        return 1.0 / (hq * sizing.POINTS_PER_PERIOD), int(1e15)
    return sizing.table_spacing(h_max, theta, system.cutoff_frequency, reach)


def plan_call(heights_m: ArrayLike, system: SystemConfig | None = None,
              asterisms_arcmin: ArrayLike | None = None, n_profiles: int = 1,
              kernel: str = "auto", finest_share: float = FINEST_OF_REFINED) -> EnginePlan:
    """The plan of ``tomographic_error(heights_m, J (n_profiles, L), system, asterisms)``,
    made from the altitude grid alone (every profile counted as sensed; ``finest_share`` of
    the refined ones at the finest level)."""
    system = SystemConfig() if system is None else system
    ast = (np.array([system.asterism_diameter_arcmin]) if asterisms_arcmin is None
           else np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float)))
    return make_plan(np.asarray(heights_m, dtype=float), system, ast, int(n_profiles), kernel,
                     finest_share=finest_share)


@dataclass(frozen=True)
class Speed:
    """Unit costs (s) of this machine: per node and profile evaluated (beside the solve), per
    table sample a node reads, per unit of the solve (m³ real, GENERAL_SOLVE K³ complex), per
    profile × layer × table sample of the χ tables, per gathered table sample, per phase-table
    element, per node × slot of an interpolation plan, per pair × slot compared while the
    slots of a level are found, and per call (checks, geometry, dispatch)."""

    node_s: float
    slot_s: float
    solve_s: float
    table_s: float
    gather_s: float
    phase_s: float
    plan_s: float
    find_s: float
    call_s: float

    def scaled(self, factor: float) -> Speed:
        return Speed(*(factor * getattr(self, f) for f in self.__dataclass_fields__))


NOMINAL = Speed(node_s=10e-9, slot_s=0.6e-9, solve_s=1.2e-9, table_s=0.15e-9, gather_s=2e-9,
                phase_s=25e-9, plan_s=40e-9, find_s=5e-6, call_s=3e-3)
"""Unit costs of the reference machine (2 cores of an AMD EPYC Zen 4, both threads of the lane
kernels), fitted to the per-node costs of benchmarks/engine_k.py (34 ns per node and profile
for six stars, 21 for three, 2.8 and 1.8 times the hexagon's evaluation for eight and five)
and to the percentile track of benchmarks/bounds.py (seven stars 2.4 times three); the
estimate scales them by the machine's speed now against it."""
MARGIN = 2.0
"""Factor over the speed measured: the time of one call varies by up to that much with the
machine's load and the profiles' refinement."""
OBSERVE_ABOVE_S = 0.02
"""Calls expected to take less (at NOMINAL) do not measure the speed: fixed costs dominate
(nor do calls whose set-up, made once and kept, would be a quarter of their work)."""
SPEED_CALLS = 9
"""The speed factor is the median of the last SPEED_CALLS calls' measured over nominal times."""
SPEED_RANGE = (0.3, 20.0)

_SPEED: dict[str, Any] = {"recent": [], "by_stars": {}, "fixed": {}, "fixed_serial": {},
                          "paused": 0}
_SPEED_LOCK = threading.Lock()


def _observe(ratio: float, n_stars: int | None = None) -> None:
    """Keep a call's measured over nominal time: among the recent calls, and among those of
    its number of stars (each kernel's speed against its nominal cost is its own, and changes
    when a kernel does: the estimate follows what is measured)."""
    if not math.isfinite(ratio) or ratio <= 0:
        return
    with _SPEED_LOCK:
        if _SPEED["paused"]:
            return
        r = min(max(ratio, SPEED_RANGE[0]), SPEED_RANGE[1])
        lists = [_SPEED["recent"]]
        if n_stars is not None:
            lists.append(_SPEED["by_stars"].setdefault(int(n_stars), []))
        for recent in lists:
            recent.append(r)
            del recent[:-SPEED_CALLS]


class unobserved:  # noqa: N801 - used as a context, like contextlib's
    """Calls made inside do not measure the machine's speed (warm-up and priming: their time
    is compilation and first-touch page faults, not the kernels')."""

    def __enter__(self) -> None:
        with _SPEED_LOCK:
            _SPEED["paused"] += 1

    def __exit__(self, *exc: object) -> None:
        with _SPEED_LOCK:
            _SPEED["paused"] -= 1


def machine_speed(n_stars: int | None = None) -> Speed:
    """NOMINAL scaled to this machine now: by the median of measured over nominal time of the
    engine's last calls in this process of ``n_stars`` stars (each call's plan observes its own
    time; the warm-up measures every number of stars: ``warmup.measure_speed``), of any number
    when none of them was measured, times MARGIN. Before any call has been measured, NOMINAL
    times MARGIN."""
    return NOMINAL.scaled(MARGIN * speed_factor(n_stars))


def speed_factor(n_stars: int | None = None) -> float:
    """The factor of measured over nominal time of the recent calls of ``n_stars`` stars, or
    of any number (1 before any call)."""
    with _SPEED_LOCK:
        recent = sorted(_SPEED["by_stars"].get(n_stars) or _SPEED["recent"])
    return float(recent[len(recent) // 2]) if recent else 1.0


def observe_primed(plan: EnginePlan, elapsed_s: float) -> None:
    """Keep the measured over nominal time of a call whose set-up an identical call made just
    before (the warm-up's measure: its calls are short, and their set-up known to be made),
    its per-call fixed cost (:func:`fixed_seconds`) taken off first."""
    expected = plan.evaluation_seconds(NOMINAL, set_up=False)
    if expected > 0:
        _observe((elapsed_s - fixed_seconds(plan.system.n_lgs, plan.serial)) / expected,
                 plan.system.n_lgs)


def split_fixed(small_s: float, small_work: float, big_s: float, big_work: float
                ) -> tuple[float, float]:
    """(per-call fixed seconds, factor of measured over nominal work) of two calls of nominal
    work ``small_work`` < ``big_work`` (s, without the per-call cost) that took ``small_s`` and
    ``big_s``: the line through both, its fixed part kept within [0, half the big call's time]
    (a load spike on the short call must not leave the long ones' factor below half its
    measure)."""
    if not (big_work > small_work > 0) or not (big_s > 0 and small_s > 0):
        return 0.0, big_s / big_work if big_work > 0 and big_s > 0 else 1.0
    fixed = (small_s * big_work - big_s * small_work) / (big_work - small_work)
    fixed = min(max(fixed, 0.0), 0.5 * big_s, small_s)
    return fixed, (big_s - fixed) / big_work


def set_fixed_seconds(n_stars: int, seconds: float, serial: bool = False) -> None:
    """Keep the per-call fixed cost measured for ``n_stars`` stars (the warm-up's measure), of
    a call of profiles in lanes or, with ``serial``, of one profile (the node kernel)."""
    if math.isfinite(seconds) and seconds >= 0:
        with _SPEED_LOCK:
            _SPEED["fixed_serial" if serial else "fixed"][int(n_stars)] = float(seconds)


def fixed_seconds(n_stars: int | None = None, serial: bool = False) -> float:
    """The per-call fixed cost (s: checks, geometry, dispatch, the threads' start) measured at
    warm-up for ``n_stars`` stars, of a call in lanes of profiles or, with ``serial``, of one
    profile; before it, NOMINAL's ``call_s`` at the speed factor in force."""
    with _SPEED_LOCK:
        fixed = _SPEED["fixed_serial" if serial else "fixed"].get(n_stars)
    return float(fixed) if fixed is not None else NOMINAL.call_s * speed_factor(n_stars)
