"""The fast Fourier engine: on-axis MMSE tomographic error of many profiles in one call.

Model (docs/engine.md#model; Neichel, Fusco & Conan 2009, JOSA A 26, 219): per spatial frequency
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

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.fourier import dispatch, refine
from tomoscope.fourier.chi import Tables
from tomoscope.fourier.geometry import layer_geometry
from tomoscope.fourier.levels import Level, node_data
from tomoscope.fourier.phase import phase_table
from tomoscope.fourier.plan import EnginePlan, make_plan, plan_call
from tomoscope.fourier.quadrature import MAX_LEVEL
from tomoscope.fourier.refine import Pool, Refinement
from tomoscope.fourier.system import MAX_ASTERISM_ARCMIN, SystemConfig, SystemConfigError
from tomoscope.fourier.warmup import ENGINE_KERNELS, prime, warm_up

ENGINE_VERSION = "2.3.0"
"""Changes whenever a result of the engine changes; error databases store it (staleness)."""

__all__ = ["ENGINE_KERNELS", "ENGINE_VERSION", "Cancelled", "EnginePlan", "EngineResult",
           "plan_call", "prime", "tomographic_error", "warm_up"]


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



def check_inputs(
    heights_m: ArrayLike, cn2dh: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    from tomoscope.atmosphere.profile import validate_layers

    h = np.asarray(heights_m, dtype=float)
    j = np.asarray(cn2dh, dtype=float)
    validate_layers(h, j)
    return h, j


def check_asterisms(system: SystemConfig, asterisms_arcmin: ArrayLike | None) -> NDArray[Any]:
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
    system : the AO system (defaults: the reference system, docs/design.md#reference-system).
    asterisms_arcmin : asterism diameters Θ to evaluate (default: the system's).
    rtol : target relative accuracy of ``total_nm``; profiles whose estimated quadrature error is
        larger are refined (up to the finest level).
    kernel : ``"auto"`` (the lane kernels: the real symmetric solve for centrosymmetric
        asterisms, the complex Hermitian one otherwise), ``"general"`` (the complex solve for
        every layout) or ``"scalar"`` (one profile and one node at a time): the last two are
        checks of the specialisations.
    cancelled : optional callable, asked between chunks of profiles (``plan_call(...).chunk``
        of them); when it returns true the evaluation stops with :class:`Cancelled`.

    Returns
    -------
    EngineResult with arrays of shape ``cn2dh.shape[:-1] + (n_asterisms,)``.
    """
    t_start = time.perf_counter()
    system = SystemConfig() if system is None else system
    if kernel not in ("auto", "general", "scalar"):
        raise ValueError(f"kernel must be 'auto', 'general' or 'scalar', got {kernel!r}")
    h, j = check_inputs(heights_m, cn2dh)
    ast = check_asterisms(system, asterisms_arcmin)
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
        nd = node_data(system, MAX_LEVEL)
        var_t[blind] = (j_tot[blind] * np.dot(nd.rule.weights, nd.phi0))[:, None]
        lev[blind] = MAX_LEVEL

    live = np.flatnonzero(~blind)
    # the sizes the call runs by, those its cost was estimated from (fourier/plan.py)
    plan = make_plan(h, system, ast, int(live.size), kernel, geo.sensed, geo.stretched_m)
    du, n_table, general = plan.du, plan.n_table, plan.general
    cos_t, sin_t = phase_table(hs, du, n_table)
    step = plan.chunk

    def evaluate(ia: int, level: int, tables: Tables, todo: NDArray[np.int64],
                 jt: NDArray[np.float64]) -> NDArray[np.float64]:
        lv = Level(system, level, float(ast[ia]), du, n_table, general)
        return dispatch.evaluate(tables, todo, jt, lv, kernel)

    def store(ia: int, rows: NDArray[np.int64], st: Refinement) -> None:
        var_t[rows, ia], var_n[rows, ia], est[rows, ia], lev[rows, ia] = (
            st.var_t, st.var_n, st.est, st.lev)

    # A chunk's profiles are evaluated at the first two levels; those refined further wait in
    # the pool, with the next chunks', to be refined in full lane blocks (a call of one chunk
    # refines them in the chunk, as does a chunk with more of them than the pool holds).
    pool = Pool(plan.pool, n_table, ast.size, evaluate, store, rtol) if plan.pool else None
    until = plan.until
    try:
        for c0 in range(0, live.size, step):
            if cancelled is not None and cancelled():
                raise Cancelled()
            rows = live[c0 : c0 + step]
            tables = Tables(js[rows], cos_t, sin_t)
            jt = j_tot[rows]
            try:
                states = []
                for ia in range(ast.size):

                    def at(level: int, todo: NDArray[np.int64], ia: int = ia,
                           t: Tables = tables, jt: NDArray[np.float64] = jt
                           ) -> NDArray[np.float64]:
                        return evaluate(ia, level, t, todo, jt)

                    st = refine.refine(at, Refinement.start(rows.size), rtol, until)
                    store(ia, rows, st)
                    states.append((at, st))
                if pool is not None and not pool.add(tables, jt, rows, [st for _, st in states]):
                    for ia, (at, st) in enumerate(states):  # too many for the pool: here
                        if st.todo.size:
                            store(ia, rows, refine.refine(at, st, rtol))
            finally:
                tables.release()  # its memory, mapped, for the next chunk or call
        if pool is not None:
            if cancelled is not None and cancelled():
                raise Cancelled()
            pool.flush()
    finally:
        if pool is not None:
            pool.release()

    plan.observe(time.perf_counter() - t_start)  # the machine's speed, for the next estimates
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

