"""The one-node-at-a-time kernels: the reference the lane kernels are tested against.

Per profile (threaded over profiles) and per quadrature node: χ at the node's slots, the
normalised covariance A = X + ε I and x (see kernels.py), a Cholesky solve and the weighted
accumulation of T and N. ``integrate_centrosymmetric``: the real symmetric algebra of an
asterism with α_{k+M} = −α_k; ``integrate_general``: the complex Hermitian one of any layout.
Written plainly, one solve at a time, so that they check the lane kernels' bookkeeping.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from tomoscope.fourier.interp import TABLE_GUARD, _get, _interp
from tomoscope.fourier.solves import _SQRT2


def _integrate_centrosymmetric(
    table,
    prof,
    idx,
    wts,
    cj,
    slot_x,
    slot_b,
    slot_c,
    phi0,
    pist,
    eps,
    eps_floor,
    j_tot,
    w_f,
    out,
):  # pragma: no cover
    n_nodes = idx.shape[0]
    m = slot_x.shape[0]
    n2 = 2 * m
    for q in nb.prange(prof.shape[0]):
        p = prof[q]
        a = np.empty((n2, n2))
        x = np.empty(n2)
        chi = np.empty(idx.shape[1], dtype=np.complex128)
        tf = 0.0
        nf = 0.0
        y = np.empty(n2)
        js = table[p, TABLE_GUARD].real  # χ(0) = Σ J sensed
        jt = j_tot[p]
        for n in range(n_nodes):
            for s in range(idx.shape[1]):
                chi[s] = _interp(table, p, idx, wts, cj, n, s)
            er = eps_floor * js if eps_floor * js > eps[n] else eps[n]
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
            t = phi0[n] * (jt - qv - er * nv)
            nn = pist[n] * phi0[n] * eps[n] * nv
            tf += w_f[n] * t
            nf += w_f[n] * nn
        out[q, 0] = tf
        out[q, 1] = nf


def _integrate_general(
    table,
    prof,
    idx,
    wts,
    cj,
    slot_x,
    slot_d,
    phi0,
    pist,
    eps,
    eps_floor,
    j_tot,
    w_f,
    out,
):  # pragma: no cover
    n_nodes = idx.shape[0]
    kn = slot_x.shape[0]
    for q in nb.prange(prof.shape[0]):
        p = prof[q]
        a = np.empty((kn, kn), dtype=np.complex128)
        x = np.empty(kn, dtype=np.complex128)
        y = np.empty(kn, dtype=np.complex128)
        chi = np.empty(idx.shape[1], dtype=np.complex128)
        tf = 0.0
        nf = 0.0
        js = table[p, TABLE_GUARD].real
        jt = j_tot[p]
        for n in range(n_nodes):
            for s in range(idx.shape[1]):
                chi[s] = _interp(table, p, idx, wts, cj, n, s)
            er = eps_floor * js if eps_floor * js > eps[n] else eps[n]
            for k in range(kn):
                x[k] = _get(chi, slot_x[k])
                a[k, k] = js + er
                for kk in range(k + 1, kn):
                    v = _get(chi, slot_d[k, kk])  # χ(f·(α_k − α_kk))
                    a[kk, k] = v.conjugate()
            # Cholesky a = L Lᴴ (lower triangle)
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
            t = phi0[n] * (jt - qv - er * nv)
            nn = pist[n] * phi0[n] * eps[n] * nv
            tf += w_f[n] * t
            nf += w_f[n] * nn
        out[q, 0] = tf
        out[q, 1] = nf


integrate_centrosymmetric = nb.njit(parallel=True, cache=True)(_integrate_centrosymmetric)
integrate_general = nb.njit(parallel=True, cache=True)(_integrate_general)
