"""The one-node-at-a-time kernels: the reference the lane kernels are tested against.

Per profile (threaded over profiles) and per quadrature node: χ at the node's slots, the
normalised covariance A = X + ε I and x (see kernels.py), a Cholesky solve and the weighted
accumulation of T and N. ``integrate_centrosymmetric``: the real symmetric algebra of an
asterism with α_{k+M} = −α_k (slots ``(slot_x, slot_b, slot_c)``); ``integrate_general``: the
complex Hermitian one of any layout (slots ``(slot_x, slot_d)``). Written plainly, one solve at
a time, so that they check the lane kernels' bookkeeping.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.extending import overload

from tomoscope.fourier.interp import TABLE_GUARD, _get, _interp
from tomoscope.fourier.solves import _SQRT2


@nb.njit(inline="always")
def _solve_real(chi, js, er, slot_x, slot_b, slot_c, a, x, y):
    # Ã + εI and x̃ of the unitary change of basis (v_k ± v_{k+M})/√2; returns x̃ᵀy, ‖y‖²
    m = slot_x.shape[0]
    n2 = 2 * m
    for k in range(m):
        xv = _get(chi, slot_x[k])
        x[k] = _SQRT2 * xv.real
        x[m + k] = _SQRT2 * xv.imag
        for kk in range(k, m):
            if kk == k:
                b = complex(js, 0.0)
            else:
                b = _get(chi, slot_b[k, kk])
            c = _get(chi, slot_c[k, kk])
            a[k, kk] = b.real + c.real
            a[m + k, m + kk] = b.real - c.real
            a[k, m + kk] = c.imag - b.imag
            a[m + k, kk] = b.imag + c.imag
            if kk != k:
                # lower triangle of the 2×2 block structure: Ã is symmetric
                a[kk, k] = a[k, kk]
                a[m + kk, m + k] = a[m + k, m + kk]
                a[kk, m + k] = a[m + k, kk]
                a[m + kk, k] = a[k, m + kk]
    for k in range(n2):
        a[k, k] += er
    # Cholesky a = L Lᵀ in the lower triangle
    for j in range(n2):
        d = a[j, j]
        for k in range(j):
            d -= a[j, k] * a[j, k]
        d = np.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, n2):
            v = a[i, j]
            for k in range(j):
                v -= a[i, k] * a[j, k]
            a[i, j] = v / d
    # y = L⁻ᵀ L⁻¹ x, keeping x for the dot product
    for i in range(n2):
        v = x[i]
        for k in range(i):
            v -= a[i, k] * y[k]
        y[i] = v / a[i, i]
    for i in range(n2 - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, n2):
            v -= a[k, i] * y[k]
        y[i] = v / a[i, i]
    qv = 0.0
    nv = 0.0
    for i in range(n2):
        qv += x[i] * y[i]
        nv += y[i] * y[i]
    return qv, nv


@nb.njit(inline="always")
def _solve_complex(chi, js, er, slot_x, slot_d, a, x, y):
    # the K × K Hermitian A + εI and x, Cholesky A = L Lᴴ; returns Re xᴴy, ‖y‖²
    kn = slot_x.shape[0]
    for k in range(kn):
        x[k] = _get(chi, slot_x[k])
        a[k, k] = js + er
        for kk in range(k + 1, kn):
            v = _get(chi, slot_d[k, kk])  # χ(f·(α_k − α_kk))
            a[kk, k] = v.conjugate()
    for j in range(kn):
        d = a[j, j].real
        for k in range(j):
            d -= (a[j, k] * a[j, k].conjugate()).real
        d = np.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, kn):
            v = a[i, j]
            for k in range(j):
                v -= a[i, k] * a[j, k].conjugate()
            a[i, j] = v / d
    for i in range(kn):
        v = x[i]
        for k in range(i):
            v -= a[i, k] * y[k]
        y[i] = v / a[i, i].real
    for i in range(kn - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, kn):
            v -= a[k, i].conjugate() * y[k]
        y[i] = v / a[i, i].real
    qv = 0.0
    nv = 0.0
    for i in range(kn):
        qv += (x[i].conjugate() * y[i]).real
        nv += (y[i].conjugate() * y[i]).real
    return qv, nv


def solve_one(chi, js, er, slots, a, x, y):
    """x̃ᵀy and ‖y‖² of one node's solve, the algebra picked by the slots (compiled code only)."""
    raise NotImplementedError("solve_one is compiled into the kernels only")


def buffers_one(slots):
    """The matrix and vectors of :func:`solve_one` (compiled code only)."""
    raise NotImplementedError("buffers_one is compiled into the kernels only")


@overload(solve_one, inline="always")
def _solve_one_overload(chi, js, er, slots, a, x, y):
    if len(slots.types) == 3:
        def real(chi, js, er, slots, a, x, y):  # pragma: no cover
            return _solve_real(chi, js, er, slots[0], slots[1], slots[2], a, x, y)
        return real

    def complex_(chi, js, er, slots, a, x, y):  # pragma: no cover
        return _solve_complex(chi, js, er, slots[0], slots[1], a, x, y)
    return complex_


@overload(buffers_one, inline="always")
def _buffers_one_overload(slots):
    if len(slots.types) == 3:
        def real(slots):  # pragma: no cover
            n2 = 2 * slots[0].shape[0]
            return np.empty((n2, n2)), np.empty(n2), np.empty(n2)
        return real

    def complex_(slots):  # pragma: no cover
        kn = slots[0].shape[0]
        return (np.empty((kn, kn), dtype=np.complex128), np.empty(kn, dtype=np.complex128),
                np.empty(kn, dtype=np.complex128))
    return complex_


@nb.njit(inline="always")
def _one_profile(q, table, prof, idx, wts, cj, slots, phi0, pist, eps, eps_floor, j_tot, w_f,
                 out):
    p = prof[q]
    a, x, y = buffers_one(slots)
    chi = np.empty(idx.shape[1], dtype=np.complex128)
    tf = 0.0
    nf = 0.0
    js = table[p, TABLE_GUARD].real  # χ(0) = Σ J sensed
    jt = j_tot[p]
    for n in range(idx.shape[0]):
        for s in range(idx.shape[1]):
            chi[s] = _interp(table, p, idx, wts, cj, n, s)
        er = eps_floor * js if eps_floor * js > eps[n] else eps[n]
        qv, nv = solve_one(chi, js, er, slots, a, x, y)
        t = phi0[n] * (jt - qv - er * nv)
        nn = pist[n] * phi0[n] * eps[n] * nv
        tf += w_f[n] * t
        nf += w_f[n] * nn
    out[q, 0] = tf
    out[q, 1] = nf


@nb.njit(parallel=True, cache=True)
def integrate_centrosymmetric(table, prof, idx, wts, cj, slot_x, slot_b, slot_c, phi0, pist, eps,
                              eps_floor, j_tot, w_f, out):  # pragma: no cover
    """(∑ w T, ∑ w N) of profiles ``prof`` into ``out``, the real symmetric algebra."""
    for q in nb.prange(prof.shape[0]):
        _one_profile(q, table, prof, idx, wts, cj, (slot_x, slot_b, slot_c), phi0, pist, eps,
                     eps_floor, j_tot, w_f, out)


@nb.njit(parallel=True, cache=True)
def integrate_general(table, prof, idx, wts, cj, slot_x, slot_d, phi0, pist, eps, eps_floor,
                      j_tot, w_f, out):  # pragma: no cover
    """(∑ w T, ∑ w N) of profiles ``prof`` into ``out``, the complex Hermitian algebra."""
    for q in nb.prange(prof.shape[0]):
        _one_profile(q, table, prof, idx, wts, cj, (slot_x, slot_d), phi0, pist, eps, eps_floor,
                     j_tot, w_f, out)
