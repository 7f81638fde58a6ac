"""The general (slow, direct) path of the Fourier model: any guide-star layout, any frequencies.

This is docs/design.md#the-formula written plainly with numpy: per frequency the K × K
covariance of the guide-star measurements is built layer by layer and solved with a batched
complex solve. It serves three purposes: the residual PSD on a user's frequency grid, the
converged reference that the fast quadrature is tested against (a fine uniform grid refined
until it stops moving), and a check of the fast kernels' algebra.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.fourier.geometry import layer_geometry
from tomoscope.fourier.spectrum import piston_filter, sh_response2, von_karman_unit_psd
from tomoscope.fourier.system import SystemConfig

REG_FLOOR = 1e-9
"""Relative floor of the regularisation (× Σ J sensed) added to the diagonal of the normalised
covariance: keeps noise-free problems solvable where the guide stars see identical phases
(f → 0, a single layer). It changes noise-free errors by ~1e-9 relative."""


@dataclass
class ResidualPSD:
    """Residual PSDs in rad² m² at the science wavelength, on the frequencies given."""

    fx: NDArray[np.float64]
    fy: NDArray[np.float64]
    turbulence: NDArray[np.float64]  # s(f) = Σ_l Φ_l(f), piston-filtered
    tomography: NDArray[np.float64]  # T(f)
    noise: NDArray[np.float64]  # Π(f) N(f): propagated noise, piston-filtered
    total: NDArray[np.float64]  # R = T + Π N


def residual_psd(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    system: SystemConfig,
    fx: ArrayLike,
    fy: ArrayLike,
    asterism_diameter_arcmin: float | None = None,
    *,
    chunk: int = 4096,
) -> ResidualPSD:
    """MMSE residual PSD of one profile at arbitrary frequencies (m⁻¹), any guide-star layout.

    Parameters
    ----------
    heights_m, cn2dh : (L,) one profile (altitudes at zenith in m, J in m^(1/3)).
    system : the AO system; ``asterism_diameter_arcmin`` overrides its Θ.
    fx, fy : frequencies in m⁻¹, same shape; f = 0 gives zeros.
    """
    h = np.asarray(heights_m, dtype=float)
    j = np.asarray(cn2dh, dtype=float)
    fx = np.asarray(fx, dtype=float)
    fy = np.asarray(fy, dtype=float)
    shape = fx.shape
    fxr, fyr = fx.ravel(), fy.ravel()
    geo = layer_geometry(h, system)
    j_los = j * geo.airmass
    js = j_los[geo.sensed]
    hs = geo.stretched_m[geo.sensed]
    j_tot = j_los.sum()
    j_sensed = js.sum()
    alpha = system.guide_star_directions(asterism_diameter_arcmin)  # (K, 2)
    sigma2 = system.noise_rad2_at_science
    lam = system.wavelength_m

    out = {k: np.zeros(fxr.shape) for k in ("s", "t", "n")}
    for a in range(0, fxr.size, chunk):
        sl = slice(a, a + chunk)
        ffx, ffy = fxr[sl], fyr[sl]
        f = np.hypot(ffx, ffy)
        ok = f > 0
        pist = piston_filter(f, system.telescope_diameter_m)
        phi0 = von_karman_unit_psd(f**2, lam, system.outer_scale_m) * pist
        g = sh_response2(ffx, ffy, system.subaperture_m) * phi0
        with np.errstate(divide="ignore", invalid="ignore"):
            eps = np.where(g > 0, sigma2 / g, np.inf)
        eps_r = np.maximum(eps, REG_FLOOR * j_sensed)
        # phase of layer l seen by guide star k: 2iπ h'_l f·α_k
        fa = ffx[:, None] * alpha[None, :, 0] + ffy[:, None] * alpha[None, :, 1]  # (n, K)
        e = np.exp(2j * np.pi * fa[:, :, None] * hs[None, None, :])  # (n, K, Ls)
        x = e @ js  # (n, K): χ(f·α_k)
        X = np.einsum("nkl,l,nml->nkm", e, js, e.conj())
        K = alpha.shape[0]
        good = ok & np.isfinite(eps_r)
        A = X[good] + eps_r[good, None, None] * np.eye(K)
        y = np.linalg.solve(A, x[good][..., None])[..., 0]
        q = np.real(np.einsum("nk,nk->n", x[good].conj(), y))
        nrm = np.real(np.einsum("nk,nk->n", y.conj(), y))
        t = np.zeros(ffx.shape)
        n = np.zeros(ffx.shape)
        t[good] = phi0[good] * (j_tot - q - eps_r[good] * nrm)
        n[good] = phi0[good] * np.where(np.isfinite(eps[good]), eps[good], 0.0) * nrm
        # where nothing is measured (f = 0, g = 0) the whole turbulence stays
        t[ok & ~good] = phi0[ok & ~good] * j_tot
        out["s"][sl] = phi0 * j_tot
        out["t"][sl] = t
        out["n"][sl] = pist * n
    s, t, n = (out[k].reshape(shape) for k in ("s", "t", "n"))
    return ResidualPSD(fx, fy, s, t, n, t + n)


def reference_error(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    system: SystemConfig,
    asterism_diameter_arcmin: float | None = None,
    n_grid: int = 512,
) -> dict[str, float]:
    """Variances (rad²) by the midpoint rule on a uniform n × n grid over the controlled square.

    The grid has no node at f = 0 (n even); R(f) = R(−f) halves the work. On a uniform grid
    exp(2iπ h' f·v) = exp(2iπ h' fx vx) exp(2iπ h' fy vy) separates, so χ(f·v) on the whole grid is
    one matrix product per direction v (K(K+1)/2 directions), then one batched K × K complex
    solve per grid row. Returns ``{"tomography", "noise", "total"}`` in rad² at the science
    wavelength.
    """
    if n_grid % 2:
        raise ValueError("n_grid must be even")
    h = np.asarray(heights_m, dtype=float)
    j = np.asarray(cn2dh, dtype=float)
    geo = layer_geometry(h, system)
    j_los = j * geo.airmass
    js = j_los[geo.sensed]
    hs = geo.stretched_m[geo.sensed]
    j_tot = float(j_los.sum())
    j_sensed = float(js.sum())
    alpha = system.guide_star_directions(asterism_diameter_arcmin)
    K = alpha.shape[0]
    sigma2 = system.noise_rad2_at_science
    fc = system.cutoff_frequency
    df = 2.0 * fc / n_grid
    cx = -fc + df * (np.arange(n_grid) + 0.5)
    cy = cx[n_grid // 2 :]  # fy > 0 half plane

    FX, FY = np.meshgrid(cx, cy, indexing="ij")
    f = np.hypot(FX, FY)
    pist = piston_filter(f, system.telescope_diameter_m)
    phi0 = von_karman_unit_psd(f**2, system.wavelength_m, system.outer_scale_m) * pist
    g = sh_response2(FX, FY, system.subaperture_m) * phi0
    eps = sigma2 / g
    eps_r = np.maximum(eps, REG_FLOOR * j_sensed)
    t = phi0 * j_tot
    n = np.zeros(f.shape)
    if j_sensed > 0:
        pairs = [(k, kk) for k in range(K) for kk in range(k + 1, K)]
        # rows of fx in blocks keep the K × K systems of a block within ~100 MB
        block = max(1, int(2e6 // (cy.size * K * K)))
        for a in range(0, n_grid, block):
            rows = slice(a, a + block)
            sub_x = cx[rows]

            def chi(v: NDArray[np.float64], sub_x: NDArray[np.floating] = sub_x) -> NDArray:
                ex = np.exp(2j * np.pi * np.outer(sub_x * v[0], hs)) * js
                ey = np.exp(2j * np.pi * np.outer(cy * v[1], hs))
                return ex @ ey.T

            x = np.stack([chi(alpha[k]) for k in range(K)], axis=-1)
            A = np.empty(x.shape[:2] + (K, K), dtype=complex)
            for k in range(K):
                A[:, :, k, k] = j_sensed + eps_r[rows]
            for k, kk in pairs:
                c = chi(alpha[k] - alpha[kk])
                A[:, :, k, kk] = c
                A[:, :, kk, k] = c.conj()
            y = np.linalg.solve(A, x[..., None])[..., 0]
            q = np.real(np.einsum("abk,abk->ab", x.conj(), y))
            nrm = np.real(np.einsum("abk,abk->ab", y.conj(), y))
            t[rows] = phi0[rows] * (j_tot - q - eps_r[rows] * nrm)
            n[rows] = pist[rows] * phi0[rows] * eps[rows] * nrm
    w = 2.0 * df * df
    return {
        "tomography": float(t.sum() * w),
        "noise": float(n.sum() * w),
        "total": float((t + n).sum() * w),
    }


def converged_reference(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    system: SystemConfig,
    asterism_diameter_arcmin: float | None = None,
    n_start: int = 256,
    rtol: float = 2e-4,
    n_max: int = 2048,
) -> dict[str, float]:
    """Midpoint grids refined by 2 until the Richardson-extrapolated total stops moving.

    The midpoint rule converges as h²; extrapolating two grids, I = I_2n + (I_2n − I_n)/3, and
    stopping when two successive extrapolations agree within ``rtol`` gives a reference far
    tighter than the 0.5 % that the fast engine is held to. Returns variances in rad² and the
    last relative change under ``"change"`` and the grid under ``"n_grid"``.
    """
    prev = reference_error(heights_m, cn2dh, system, asterism_diameter_arcmin, n_start)
    n = n_start
    extrap_prev: dict[str, float] | None = None
    while True:
        n *= 2
        cur = reference_error(heights_m, cn2dh, system, asterism_diameter_arcmin, n)
        extrap = {k: cur[k] + (cur[k] - prev[k]) / 3.0 for k in cur}
        if extrap_prev is not None:
            change = abs(extrap["total"] - extrap_prev["total"]) / extrap["total"]
            if change < rtol or n >= n_max:
                return {**extrap, "change": change, "n_grid": float(n)}
        elif n >= n_max:
            change = abs(cur["total"] - prev["total"]) / cur["total"]
            return {**extrap, "change": change, "n_grid": float(n)}
        prev, extrap_prev = cur, extrap
