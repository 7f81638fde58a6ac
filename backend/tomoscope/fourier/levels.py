"""One quadrature level's profile-independent data: nodes, spectra and interpolation plan."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.cache import MemoryCache
from tomoscope.fourier import kernels
from tomoscope.fourier.quadrature import MIDDLE_OCTAVES, PolarRule, middle_octaves, polar_rule
from tomoscope.fourier.reference import REG_FLOOR
from tomoscope.fourier.refine import START_LEVEL
from tomoscope.fourier.slots import slots
from tomoscope.fourier.spectrum import piston_filter, sh_response2, von_karman_unit_psd
from tomoscope.fourier.system import SystemConfig


def interp_plan(u: NDArray[np.float64], du: float, n_table: int):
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


PLAN_BLOCK_ELEMENTS = 1 << 14
"""Node × slot elements of an interpolation plan made at a time: the temporaries of making it
(positions, floors, the Lagrange factors: about 80 bytes an element) stay near 1 MiB
beside the plan itself, whatever the level."""


def interp_plan_of(fx: NDArray[np.float64], fy: NDArray[np.float64],
                   vecs: NDArray[np.float64], du: float, n_table: int):
    """:func:`interp_plan` of u = fx v_x + fy v_y (nodes × slots), made PLAN_BLOCK_ELEMENTS
    at a time into the arrays it returns (each element's values are those of one call)."""
    n, m = fx.size, vecs.shape[0]
    idx = np.empty((n, m), dtype=np.int64)
    w = np.empty((n, m, kernels.INTERP_POINTS))
    cj = np.empty((n, m), dtype=bool)
    rows = max(1, PLAN_BLOCK_ELEMENTS // max(m, 1))
    for r0 in range(0, n, rows):
        r = slice(r0, r0 + rows)
        u = np.outer(fx[r], vecs[:, 0]) + np.outer(fy[r], vecs[:, 1])
        idx[r], w[r], cj[r] = interp_plan(u, du, n_table)
    return idx, w, cj


@dataclass
class NodeData:
    rule: PolarRule
    phi0: NDArray[np.float64]
    pist: NDArray[np.float64]
    eps: NDArray[np.float64]


def node_data(system: SystemConfig, level: int, middle: int = MIDDLE_OCTAVES) -> NodeData:
    rule = polar_rule(system.cutoff_frequency, level, system.n_lgs, middle)
    f = np.hypot(rule.fx, rule.fy)
    pist = piston_filter(f, system.telescope_diameter_m)
    phi0 = von_karman_unit_psd(f**2, system.wavelength_m, system.outer_scale_m) * pist
    g = sh_response2(rule.fx, rule.fy, system.subaperture_m) * phi0
    eps = system.noise_rad2_at_science / g
    return NodeData(rule, phi0, pist, eps)


KEPT_THROUGH = START_LEVEL + 1
"""Levels whose interpolation plans are kept between chunks and calls (every profile is
evaluated at them); those of the deeper levels are made when a refinement reaches them."""
NODE_CACHE_BYTES = 32 * 1024 * 1024
PLAN_CACHE_BYTES = 160 * 1024 * 1024
"""Memory kept for spectra at the nodes and for interpolation plans, shared by every thread
(least recently used out first; tomoscope.cache)."""
NODES = MemoryCache(NODE_CACHE_BYTES)
PLANS = MemoryCache(PLAN_CACHE_BYTES)


def cached(cache: MemoryCache, key: tuple[Any, ...], make: Any) -> Any:
    return cache.get_or_compute(key, make)


def level_data(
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
    user asks for) share it; the plans of levels past KEPT_THROUGH are not kept.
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
    nd = cached(NODES, node_key, lambda: node_data(system, level, middle))

    def interpolation() -> tuple[Any, ...]:
        sl = slots(system, asterism, general)
        return (sl, *interp_plan_of(nd.rule.fx, nd.rule.fy, sl["vecs"], du, n_table))

    if level > KEPT_THROUGH:
        # a deeper level serves the few profiles refined past the first two: made for them
        # and dropped after, so that a call holds at most one such plan (the plan's memory
        # counts it so: tomoscope.fourier.plan)
        sl, idx, w, cj = interpolation()
    else:
        plan_key = (system.cutoff_frequency, system.n_lgs, level, asterism, du, n_table,
                    general)
        sl, idx, w, cj = cached(PLANS, plan_key, interpolation)
    return nd, sl, idx, w, cj


class Level:
    """One quadrature level's profile-independent data, as the kernels take it."""

    def __init__(self, system: SystemConfig, level: int, asterism: float, du: float,
                 n_table: int, general: bool) -> None:
        self.nd, sl, self.idx, self.w, self.cj = level_data(
            system, level, asterism, du, n_table, general=general
        )
        self.centrosymmetric = "c" in sl
        self.slots = (sl["x"], sl["b"], sl["c"]) if self.centrosymmetric else (sl["x"], sl["d"])

    def spectra(self) -> tuple[Any, ...]:
        nd = self.nd
        return (nd.phi0, nd.pist, nd.eps, REG_FLOOR)
