"""The per-lane solves of the lane kernels: many small guide-star solves side by side.

Each solve builds, per lane, the normalised covariance A = X + ε I of the guide-star measurements
(X_kk' = χ(f·(α_k − α_k'))) and x_k = χ(f·α_k) from the χ samples of one node, solves A y = x by
Cholesky and returns xᴴy and ‖y‖². Two algebras: the real symmetric one of a centrosymmetric
asterism (slots ``(slot_x, slot_b, slot_c)``, see ``integrate_centrosymmetric``) and the complex
Hermitian one of any layout (slots ``(slot_x, slot_d)``). :func:`solve` and :func:`scratch` pick
the algebra from the slots at compile time, so that a kernel's node loop is written once for both.

Every step is its own loop over the lanes, the lane index innermost: a loop of a run-time count
is vectorised (SIMD), and independent lanes overlap the long-latency square roots and divisions.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.extending import overload

from tomoscope.fourier.interp import _slot_sign

_SQRT2 = np.sqrt(2.0)


@nb.njit(inline="always")
def _solve_real(chr_, chi_, js, er, slot_x, slot_b, slot_c, sc, qv, nv):
    """Per lane: build the real symmetric Ã + εI and x̃ from the χ samples, solve, return x̃ᵀy
    and ‖y‖² in ``qv`` and ``nv`` (the algebra of ``integrate_centrosymmetric``)."""
    a, dinv, x, y, v = sc
    m = slot_x.shape[0]
    n2 = 2 * m
    nl = v.shape[0]
    for k in range(m):
        sx, gx = _slot_sign(slot_x[k])
        for lane in range(nl):
            x[k, lane] = _SQRT2 * chr_[sx, lane]
            x[m + k, lane] = _SQRT2 * gx * chi_[sx, lane]
        for kk in range(k, m):
            sc, gc = _slot_sign(slot_c[k, kk])
            if kk == k:
                for lane in range(nl):
                    cr = chr_[sc, lane]
                    ci = gc * chi_[sc, lane]
                    a[k, k, lane] = js[lane] + cr
                    a[m + k, m + k, lane] = js[lane] - cr
                    a[k, m + k, lane] = ci
                    a[m + k, k, lane] = ci
            else:
                sb, gb = _slot_sign(slot_b[k, kk])
                for lane in range(nl):
                    br = chr_[sb, lane]
                    bi = gb * chi_[sb, lane]
                    cr = chr_[sc, lane]
                    ci = gc * chi_[sc, lane]
                    a[k, kk, lane] = br + cr
                    a[m + k, m + kk, lane] = br - cr
                    a[k, m + kk, lane] = ci - bi
                    a[m + k, kk, lane] = bi + ci
                    a[kk, k, lane] = br + cr
                    a[m + kk, m + k, lane] = br - cr
                    a[kk, m + k, lane] = bi + ci
                    a[m + kk, k, lane] = ci - bi
    for k in range(n2):
        for lane in range(nl):
            a[k, k, lane] += er[lane]
    # Cholesky a = L Lᵀ in the lower triangle, with the reciprocals of the diagonal
    for j in range(n2):
        for lane in range(nl):
            v[lane] = a[j, j, lane]
        for k in range(j):
            for lane in range(nl):
                v[lane] -= a[j, k, lane] * a[j, k, lane]
        for lane in range(nl):
            d = np.sqrt(v[lane])
            a[j, j, lane] = d
            dinv[j, lane] = 1.0 / d
        for i in range(j + 1, n2):
            for lane in range(nl):
                v[lane] = a[i, j, lane]
            for k in range(j):
                for lane in range(nl):
                    v[lane] -= a[i, k, lane] * a[j, k, lane]
            for lane in range(nl):
                a[i, j, lane] = v[lane] * dinv[j, lane]
    for i in range(n2):
        for lane in range(nl):
            v[lane] = x[i, lane]
        for k in range(i):
            for lane in range(nl):
                v[lane] -= a[i, k, lane] * y[k, lane]
        for lane in range(nl):
            y[i, lane] = v[lane] * dinv[i, lane]
    for i in range(n2 - 1, -1, -1):
        for lane in range(nl):
            v[lane] = y[i, lane]
        for k in range(i + 1, n2):
            for lane in range(nl):
                v[lane] -= a[k, i, lane] * y[k, lane]
        for lane in range(nl):
            y[i, lane] = v[lane] * dinv[i, lane]
    for lane in range(nl):
        qv[lane] = 0.0
        nv[lane] = 0.0
    for i in range(n2):
        for lane in range(nl):
            qv[lane] += x[i, lane] * y[i, lane]
            nv[lane] += y[i, lane] * y[i, lane]


@nb.njit(inline="always")
def _solve_complex(chr_, chi_, js, er, slot_x, slot_d, sc, qv, nv):
    """Per lane: the K × K Hermitian A = X + εI (X_kk' = χ(f·(α_k − α_k'))) and x from the χ
    samples, its Cholesky A = L Lᴴ, y = A⁻¹x; returns Re xᴴy and ‖y‖² in ``qv`` and ``nv``
    (the algebra of ``integrate_general``, real and imaginary parts in separate arrays)."""
    ar, ai, dinv, xr, xi, yr, yi, vr, vi = sc
    kn = slot_x.shape[0]
    nl = qv.shape[0]
    for k in range(kn):
        sx, gx = _slot_sign(slot_x[k])
        for lane in range(nl):
            xr[k, lane] = chr_[sx, lane]
            xi[k, lane] = gx * chi_[sx, lane]
            ar[k, k, lane] = js[lane] + er[lane]
        for kk in range(k + 1, kn):
            sd, gd = _slot_sign(slot_d[k, kk])
            for lane in range(nl):
                # the lower triangle: A_kk,k = conj χ(f·(α_k − α_kk))
                ar[kk, k, lane] = chr_[sd, lane]
                ai[kk, k, lane] = -gd * chi_[sd, lane]
    for j in range(kn):
        for lane in range(nl):
            vr[lane] = ar[j, j, lane]
        for k in range(j):
            for lane in range(nl):
                vr[lane] -= ar[j, k, lane] * ar[j, k, lane] + ai[j, k, lane] * ai[j, k, lane]
        for lane in range(nl):
            d = np.sqrt(vr[lane])
            ar[j, j, lane] = d
            dinv[j, lane] = 1.0 / d
        for i in range(j + 1, kn):
            for lane in range(nl):
                vr[lane] = ar[i, j, lane]
                vi[lane] = ai[i, j, lane]
            for k in range(j):
                for lane in range(nl):
                    # v −= L_ik conj(L_jk)
                    vr[lane] -= ar[i, k, lane] * ar[j, k, lane] + ai[i, k, lane] * ai[j, k, lane]
                    vi[lane] -= ai[i, k, lane] * ar[j, k, lane] - ar[i, k, lane] * ai[j, k, lane]
            for lane in range(nl):
                ar[i, j, lane] = vr[lane] * dinv[j, lane]
                ai[i, j, lane] = vi[lane] * dinv[j, lane]
    for i in range(kn):
        for lane in range(nl):
            vr[lane] = xr[i, lane]
            vi[lane] = xi[i, lane]
        for k in range(i):
            for lane in range(nl):
                vr[lane] -= ar[i, k, lane] * yr[k, lane] - ai[i, k, lane] * yi[k, lane]
                vi[lane] -= ar[i, k, lane] * yi[k, lane] + ai[i, k, lane] * yr[k, lane]
        for lane in range(nl):
            yr[i, lane] = vr[lane] * dinv[i, lane]
            yi[i, lane] = vi[lane] * dinv[i, lane]
    for i in range(kn - 1, -1, -1):
        for lane in range(nl):
            vr[lane] = yr[i, lane]
            vi[lane] = yi[i, lane]
        for k in range(i + 1, kn):
            for lane in range(nl):
                # v −= conj(L_ki) y_k
                vr[lane] -= ar[k, i, lane] * yr[k, lane] + ai[k, i, lane] * yi[k, lane]
                vi[lane] -= ar[k, i, lane] * yi[k, lane] - ai[k, i, lane] * yr[k, lane]
        for lane in range(nl):
            yr[i, lane] = vr[lane] * dinv[i, lane]
            yi[i, lane] = vi[lane] * dinv[i, lane]
    for lane in range(nl):
        qv[lane] = 0.0
        nv[lane] = 0.0
    for i in range(kn):
        for lane in range(nl):
            qv[lane] += xr[i, lane] * yr[i, lane] + xi[i, lane] * yi[i, lane]
            nv[lane] += yr[i, lane] * yr[i, lane] + yi[i, lane] * yi[i, lane]


def solve(chr_, chi_, js, er, slots, sc, qv, nv):
    """Per lane: x̃ᵀy into ``qv`` and ‖y‖² into ``nv`` for the χ samples ``chr_ + 1j chi_``
    (slots × lanes), the diagonal ``js`` and the regularisation ``er`` (per lane), with the
    buffers ``sc`` of :func:`scratch`. Compiled code only (numba picks the algebra)."""
    raise NotImplementedError("solve is compiled into the kernels only")


def scratch(slots, nl):
    """The buffers of :func:`solve` for ``nl`` lanes. Compiled code only."""
    raise NotImplementedError("scratch is compiled into the kernels only")


def _centrosymmetric(slots):
    # (slot_x, slot_b, slot_c): the real symmetric algebra; (slot_x, slot_d): the complex one
    return len(slots.types) == 3


@overload(solve, inline="always")
def _solve_overload(chr_, chi_, js, er, slots, sc, qv, nv):
    if _centrosymmetric(slots):
        def real(chr_, chi_, js, er, slots, sc, qv, nv):  # pragma: no cover
            _solve_real(chr_, chi_, js, er, slots[0], slots[1], slots[2], sc, qv, nv)
        return real

    def complex_(chr_, chi_, js, er, slots, sc, qv, nv):  # pragma: no cover
        _solve_complex(chr_, chi_, js, er, slots[0], slots[1], sc, qv, nv)
    return complex_


@overload(scratch, inline="always")
def _scratch_overload(slots, nl):
    if _centrosymmetric(slots):
        def real(slots, nl):  # pragma: no cover
            n2 = 2 * slots[0].shape[0]
            return (np.empty((n2, n2, nl)), np.empty((n2, nl)), np.empty((n2, nl)),
                    np.empty((n2, nl)), np.empty(nl))
        return real

    def complex_(slots, nl):  # pragma: no cover
        kn = slots[0].shape[0]
        return (np.empty((kn, kn, nl)), np.empty((kn, kn, nl)), np.empty((kn, nl)),
                np.empty((kn, nl)), np.empty((kn, nl)), np.empty((kn, nl)), np.empty((kn, nl)),
                np.empty(nl), np.empty(nl))
    return complex_
