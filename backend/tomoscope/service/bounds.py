"""Work bounds: the memory and time a request will take, estimated before anything is allocated.

The engine's cost is set by a few sizes it derives from the system and the profile
(DESIGN.md section 3, fourier/engine.py):

- the χ table: samples of the profile transform χ(u) = Σ J e^{2iπ h' u} from u = 0 to
  √2 fc Θ_max, spaced to resolve the highest stretched altitude h'_max (rounded up to 5 km)
  with ``POINTS_PER_PERIOD`` samples a period, so ``T ≈ 96 √2 fc Θ h'_max``. fc = 1/(2 pitch)
  grows as the pitch shrinks, h' = h / (1 − h/H) without bound as a layer nears the LGS from
  below, and natural guide stars see every layer at its own altitude;
- the phase table cos, sin(2π h'_l u_i) of the sensed layers (L_s × T), the χ tables of the
  profiles of a chunk (P × T), and the interpolation plan of each quadrature level (nodes ×
  table samples used per node);
- the quadrature nodes (a few hundred to some 13 000 per level) times the K × K solves.

The estimate is an upper bound of the peak (every refinement level counted, every temporary
of the table build counted) computed in microseconds from those sizes; ``tests/service``
checks it against the peak measured by tracemalloc. A request over a limit is refused naming
the field that drives the cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier import engine, kernels
from tomoscope.fourier.geometry import layer_geometry
from tomoscope.fourier.quadrature import MAX_LEVEL, MIDDLE_OCTAVES, middle_octaves, polar_rule
from tomoscope.fourier.system import ARCMIN, SystemConfig
from tomoscope.service.errors import InvalidRequest, Loc
from tomoscope.service.limits import GIB, MIB, Limits

POINTS_PER_PERIOD = engine.POINTS_PER_PERIOD
TABLE_GUARD = 8
LANES = kernels.PROFILE_LANES

# Bytes per element of each array family at its peak (temporaries included).
PHASE_BYTES = 24  # outer product, 2π × it, cos and sin (three live at once)
CHI_BYTES = engine.TABLE_PEAK_BYTES  # re and im of the chunk (gathered copies: see estimate)
PLAN_BYTES = 96  # a plan being made: u (×3 while built), position, index, weights, flag
PLAN_KEPT_BYTES = 41  # a plan made: index (8), 4 Lagrange weights (32), conjugation flag (1)
BASE_BYTES = 8 * MIB

# Seconds per unit of work, measured on a shared 2-core EPYC (benchmarks/bounds.py prints the
# measured against the estimated times). The estimates are upper bounds on a moderately loaded
# machine (up to ~30× above a warm engine for lists: every refinement level is counted for every
# profile); on one loaded 6× over its cores a single request took up to 1.5× its estimate.
PHASE_S = 400e-9  # per phase-table element (cos and sin of the outer product)
MATMUL_S = 2e-9  # per profile × layer × table sample (the χ tables)
TABLE_S = 120e-9  # per profile × table sample × level (a refined profile's table is gathered)
SLOT_S = 160e-6  # per K² × slots of a level's plan (distinct samples found pair by pair)
PLAN_S = 100e-9  # per node × slot of a level's interpolation plan
NODE_S = 150e-9  # per node and profile, beside the solve
SOLVE_S_CENTRO = 8e-9  # per node × m³ of the real m × m Cholesky (m = K/2)
SOLVE_S_GENERAL = 5e-9  # per node × K³ of the complex K × K solve
CALL_S = 5e-3  # fixed cost of an engine call


def _threads() -> int:
    """Threads the engine's table products run on at most (numba's pool)."""
    import numba

    return max(1, int(numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]


@lru_cache(maxsize=64)
def _nodes(n_stars: int, middle: int = MIDDLE_OCTAVES) -> tuple[int, ...]:
    """Quadrature nodes per level (independent of the cut-off frequency)."""
    return tuple(polar_rule(1.0, level, n_stars, middle).size for level in range(MAX_LEVEL + 1))


def _slots(k: int) -> int:
    """Upper bound of the distinct table samples a node needs."""
    if k % 2 == 0:
        m = k // 2
        return m + m * m
    return k + k * (k - 1) // 2


@dataclass(frozen=True)
class Estimate:
    """Estimated peak memory (bytes) and time (s) of one engine call, and what drives them."""

    bytes: int
    seconds: float
    table_samples: int
    sensed_layers: int
    profiles: int
    driver: str
    """'pitch', 'height', 'asterism', 'layers', 'profiles' or 'guide_stars'."""
    driver_layer: int
    """Index of the layer with the highest stretched altitude (-1 if none is sensed)."""
    stretched_max_m: float


def estimate(heights_m: NDArray[np.float64], system: SystemConfig,
             asterisms_arcmin: NDArray[np.float64] | None = None,
             n_profiles: int = 1, plan: bool = True) -> Estimate:
    """Upper bound of the memory and time of ``tomographic_error(heights, J (n_profiles, L),
    system, asterisms)``; ``plan=False`` leaves out the profile-independent set-up (the
    quadrature plans, the phase table) that an identical earlier call has already made."""
    ast = (np.array([system.asterism_diameter_arcmin]) if asterisms_arcmin is None
           else np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float)))
    geo = layer_geometry(np.asarray(heights_m, dtype=float), system)
    hs = geo.stretched_m[geo.sensed]
    n_sensed = int(hs.size)
    if n_sensed:
        i_max = int(np.flatnonzero(geo.sensed)[int(np.argmax(hs))])
        h_max = float(hs.max())
    else:
        i_max, h_max = -1, 0.0
    if not math.isfinite(h_max):
        h_max = 1e300
    fc = system.cutoff_frequency
    theta = float(ast.max()) if ast.size else 0.0
    hq = 5000.0 * math.ceil(max(h_max, 1.0) / 5000.0)
    u_max = math.sqrt(2.0) * fc * theta * ARCMIN
    samples = u_max * hq * POINTS_PER_PERIOD + 2 * TABLE_GUARD + 2
    t = samples if samples < 1e18 else 1e18
    k = system.n_lgs
    nodes = _nodes(k, middle_octaves(theta))  # the widest asterism's, the most
    total_nodes = sum(nodes)
    slots = _slots(k)
    # the engine's chunk: PROFILE_CHUNK profiles, fewer for a long table (engine.chunk_rows)
    chunk = min(max(n_profiles, 1), engine.chunk_rows(int(min(t, 1e15))))
    chunk_padded = LANES * math.ceil(chunk / LANES) if chunk >= engine.SERIAL_BELOW else chunk
    live = n_profiles if n_sensed else 0
    n_ast = int(ast.size)
    # the plans made stay in the engine's plan cache (bounded, least recent out) while the
    # next one, of one level of one asterism, is made at its peak (no level below START_LEVEL
    # is ever planned)
    per_asterism = sum(nodes[engine.START_LEVEL:]) * slots
    plans = (min(PLAN_KEPT_BYTES * per_asterism * n_ast, engine.PLAN_CACHE_BYTES)
             + PLAN_BYTES * max(nodes) * slots)
    gathered = min(engine.GATHER_ROWS, chunk_padded)  # refined profiles' tables, copied
    # the products' temporaries: one group of blocks per thread (engine.TABLE_GROUP_BLOCKS)
    grouped = min(engine.TABLE_GROUP_BLOCKS * LANES, chunk_padded) * _threads()
    # refined profiles of the chunks done wait in the pool (a call of more than one chunk);
    # the products' temporaries live only while a chunk's tables are made, the gathered copies
    # only after (from the same scratch buffers): the larger of the two counts
    pooled = min(engine.pool_rows(int(min(t, 1e15))), live) if live > chunk else 0
    tables = ((CHI_BYTES * (chunk_padded + pooled)
               + max(engine.GATHER_PEAK_BYTES * gathered, 8 * grouped)) * t if live else 0)
    mem = BASE_BYTES + PHASE_BYTES * n_sensed * t + tables + plans
    if k % 2 == 0:
        per_node = NODE_S + SOLVE_S_CENTRO * (k // 2) ** 3
    else:
        per_node = NODE_S + SOLVE_S_GENERAL * k**3
    levels = len(nodes)
    setup = (PHASE_S * n_sensed * t
             + (SLOT_S * k * k * slots * levels + PLAN_S * total_nodes * slots) * n_ast)
    secs = (CALL_S + (setup if plan else 0.0) + MATMUL_S * live * n_sensed * t
            + TABLE_S * live * t * levels * n_ast + per_node * total_nodes * live * n_ast)
    ratios = {
        "pitch": fc / 1.0,
        "height": hq / 35000.0,
        "asterism": theta / 4.0,
        "layers": n_sensed / 100.0,
        "profiles": n_profiles / 100.0,
        "guide_stars": k / 6.0,
    }
    driver = max(ratios, key=lambda name: ratios[name])
    return Estimate(int(min(mem, 1e30)), float(min(secs, 1e30)), int(t), n_sensed, n_profiles,
                    driver, i_max, h_max)


def _size(n: float) -> str:
    if n >= GIB:
        return f"{n / GIB:.3g} GiB"
    return f"{n / MIB:.3g} MiB"


def blame(est: Estimate, heights_m: NDArray[np.float64], system: SystemConfig,
          profile_loc: Loc, system_loc: Loc, list_loc: Loc | None = None,
          asterism_loc: Loc | None = None) -> tuple[Loc, str]:
    """The field that drives a costly estimate, and why."""
    h = np.asarray(heights_m, dtype=float)
    if est.driver == "height" and est.driver_layer >= 0:
        i = est.driver_layer
        hl = float(h[i]) * system.airmass
        H = system.lgs_range_m
        if H is not None and est.stretched_max_m > 2.0 * hl:
            why = (f"the layer at {h[i]:.9g} m is {H - hl:.6g} m below the LGS "
                   f"({system.lgs_altitude_m:.9g} m): the cone stretches it to "
                   f"{est.stretched_max_m:.3g} m")
        else:
            why = f"the layer at {h[i]:.9g} m is seen at {est.stretched_max_m:.3g} m"
        return (*profile_loc, "heights_m", i), why
    if est.driver == "pitch":
        return (*system_loc, "dm_pitch_m"), (
            f"a DM pitch of {system.dm_pitch_m:.3g} m controls frequencies up to "
            f"{system.cutoff_frequency:.3g} m⁻¹")
    if est.driver == "asterism":
        return (asterism_loc or (*system_loc, "asterism_diameter_arcmin")), (
            "the asterism is wide")
    if est.driver == "guide_stars":
        return (*system_loc, "n_lgs"), f"{system.n_lgs} guide stars"
    if est.driver == "profiles" and list_loc is not None:
        return list_loc, f"{est.profiles} profiles"
    return (*profile_loc, "heights_m"), f"{est.sensed_layers} sensed layers"


def check(est: Estimate, limits: Limits, loc: Loc, why: str,
          max_seconds: float | None = None) -> None:
    """Refuse (:class:`InvalidRequest` at ``loc``) an estimate over the limits."""
    limit_s = limits.max_request_seconds if max_seconds is None else max_seconds
    if est.bytes > limits.max_request_bytes:
        raise InvalidRequest.one(loc, (
            f"{why}; the evaluation would need about {_size(est.bytes)} (χ table of "
            f"{est.table_samples:.3g} samples × {est.sensed_layers} layers), over the limit of "
            f"{_size(limits.max_request_bytes)} per request"), "work_limit")
    if est.seconds > limit_s:
        raise InvalidRequest.one(loc, (
            f"{why}; the evaluation would take about {est.seconds:.3g} s, over the limit of "
            f"{limit_s:g} s per request"), "work_limit")
