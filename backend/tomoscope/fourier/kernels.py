"""Compiled (numba) kernels of the fast path: per frequency a small Hermitian solve per profile.

Both kernels read χ(u) = Σ_l J_l exp(2iπ h'_l u), the one-dimensional transform of a profile's
sensed layers, from a table on a uniform grid (4-point Lagrange interpolation), build the
normalised covariance A = X + ε I of the guide-star measurements (X_kk' = χ(f·(α_k − α_k')),
right-hand side x_k = χ(f·α_k), ε = σ²/(|m|² φ0)), solve A y = x by Cholesky and accumulate

    T(f) = φ0 (J_tot − xᴴy − ε_r ‖y‖²)      N(f) = φ0 ε ‖y‖²      R = T + Π N

with the weights of the quadrature rule: ``out[q] = (∑ w T, ∑ w N)`` for profile ``prof[q]``.
``integrate_centrosymmetric`` is the specialisation for asterisms with α_{k+M} = −α_k (even
numbers of evenly spaced stars): there the unitary change of basis (v_k ± v_{k+M})/√2 makes A
real symmetric and x real, halving the work twice over; ``integrate_general`` handles any
layout with a complex Cholesky. The lane kernels below run either solve for many profiles (or
many nodes of one profile) side by side, vectorised: these are what the engine runs; the
one-node-at-a-time kernels are kept as the reference they are tested against.
"""

from __future__ import annotations

import types

import numba as nb
import numpy as np

_SQRT2 = np.sqrt(2.0)


INTERP_POINTS = 4
"""Lagrange interpolation of the χ table: INTERP_POINTS samples from i − INTERP_BACK on, around
u = (i + t) Δu, 0 ≤ t < 1."""
INTERP_BACK = INTERP_POINTS // 2 - 1
assert INTERP_POINTS == 4, "_interp_block writes out four Lagrange terms"
TABLE_GUARD = 3
"""Samples below u = 0 at the start of a χ table: the table holds χ((i − TABLE_GUARD) Δu)."""


@nb.njit(inline="always")
def _get(chi, s):
    # slot s, or the conjugate of slot −(s + 1)
    if s >= 0:
        return chi[s]
    return chi[-s - 1].conjugate()


@nb.njit(inline="always")
def _interp(table, p, idx, wts, cj, n, s):
    # 4-point Lagrange on the uniform table: error ~ 0.023 (2π/n)^4 at n samples per period
    i = idx[n, s]
    re = 0.0
    im = 0.0
    for k in range(INTERP_POINTS):
        t = table[p, i - INTERP_BACK + k]
        wk = wts[n, s, k]
        re += wk * t.real
        im += wk * t.imag
    if cj[n, s]:
        im = -im
    return complex(re, im)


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


PROFILE_LANES = 64
"""Profiles solved together by ``integrate_centrosymmetric_lanes`` (one per lane, at one node)."""
NODE_LANES = 32
"""Nodes solved together for one profile by ``integrate_centrosymmetric_nodes``."""
# The lane kernels run many independent small solves side by side, the lane index innermost. The
# lane count is a run-time argument, not a constant: loops of a constant short count are unrolled
# into scalar code, while loops of a run-time count are vectorised (SIMD, with a run-time alias
# check), and their independent lanes overlap the long-latency square roots and divisions.


@nb.njit(inline="always")
def _slot_sign(s):
    # slot s, or the conjugate of slot −(s + 1): the row to read and the sign of its imaginary part
    if s >= 0:
        return s, 1.0
    return -s - 1, -1.0


@nb.njit(inline="always")
def _solve_lanes(chr_, chi_, js, er, slot_x, slot_b, slot_c, a, dinv, x, y, v, qv, nv):
    """Per lane: build the real symmetric Ã + εI and x̃ from the χ samples, solve, return x̃ᵀy
    and ‖y‖² in ``qv`` and ``nv`` (the algebra of ``integrate_centrosymmetric``)."""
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
def _lane_scratch(n2, n_slots, nl):
    return (
        np.empty((n_slots, nl)),
        np.empty((n_slots, nl)),
        np.empty((n2, n2, nl)),
        np.empty((n2, nl)),
        np.empty((n2, nl)),
        np.empty((n2, nl)),
        np.empty(nl),
        np.empty(nl),
        np.empty(nl),
    )


@nb.njit(inline="always")
def _interp_block(tab_re, tab_im, blk, idx, wts, cj, n, chr_, chi_):
    """χ at the slots of node ``n`` for every lane of block ``blk`` (lanes are profiles).

    One pass over the lanes per slot, the four Lagrange terms written out (INTERP_POINTS = 4):
    a loop per term costs a loop's set-up per term, more than its arithmetic at 64 lanes."""
    nl = chr_.shape[1]
    for s in range(idx.shape[1]):
        i0 = idx[n, s] - INTERP_BACK
        w0 = wts[n, s, 0]
        w1 = wts[n, s, 1]
        w2 = wts[n, s, 2]
        w3 = wts[n, s, 3]
        g = -1.0 if cj[n, s] else 1.0
        r0 = tab_re[blk, i0]
        r1 = tab_re[blk, i0 + 1]
        r2 = tab_re[blk, i0 + 2]
        r3 = tab_re[blk, i0 + 3]
        m0 = tab_im[blk, i0]
        m1 = tab_im[blk, i0 + 1]
        m2 = tab_im[blk, i0 + 2]
        m3 = tab_im[blk, i0 + 3]
        cr = chr_[s]
        ci = chi_[s]
        for lane in range(nl):
            cr[lane] = w0 * r0[lane] + w1 * r1[lane] + w2 * r2[lane] + w3 * r3[lane]
            ci[lane] = g * (w0 * m0[lane] + w1 * m1[lane] + w2 * m2[lane] + w3 * m3[lane])


@nb.njit(inline="always")
def _interp_nodes(tab_re, tab_im, node, idx, wts, cj, chr_, chi_):
    """χ at the slots of nodes ``node[lane]`` of one profile's table (lanes are nodes)."""
    nl = chr_.shape[1]
    for s in range(idx.shape[1]):
        for lane in range(nl):
            n = node[lane]
            i0 = idx[n, s] - INTERP_BACK
            re = 0.0
            im = 0.0
            for k in range(INTERP_POINTS):
                wk = wts[n, s, k]
                re += wk * tab_re[i0 + k]
                im += wk * tab_im[i0 + k]
            chr_[s, lane] = re
            chi_[s, lane] = -im if cj[n, s] else im


@nb.njit(inline="always")
def _node_group(n0, n_nodes, w_f, node, wl):
    # nodes n0 … n0 + nl − 1; past the end, the last node again with weight 0
    for lane in range(node.shape[0]):
        n = n0 + lane
        if n < n_nodes:
            node[lane] = n
            wl[lane] = w_f[n]
        else:
            node[lane] = n_nodes - 1
            wl[lane] = 0.0


def _integrate_centrosymmetric_lanes(
    tab_re,
    tab_im,
    js_all,
    jt_all,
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
    w_f,
    out,
    nl,
):  # pragma: no cover
    """``integrate_centrosymmetric`` for ``nl`` profiles at a time, one per lane.

    The χ tables come in blocks of ``nl`` profiles, ``tab_re[b, i, l] + 1j tab_im[b, i, l]`` =
    χ_p(u_i) for p = b·nl + l, so that the interpolation of one node reads the lanes' samples
    from adjacent memory, and a block's table stays in the core's cache.
    """
    n_nodes = idx.shape[0]
    n_slots = idx.shape[1]
    n2 = 2 * slot_x.shape[0]
    n_blocks = tab_re.shape[0]
    for blk in nb.prange(n_blocks):
        p0 = blk * nl
        chr_, chi_, a, dinv, x, y, v, qv, nv = _lane_scratch(n2, n_slots, nl)
        er = np.empty(nl)
        js = np.empty(nl)
        jt = np.empty(nl)
        tf = np.zeros(nl)
        nf = np.zeros(nl)
        for lane in range(nl):
            js[lane] = js_all[p0 + lane]
            jt[lane] = jt_all[p0 + lane]
        for n in range(n_nodes):
            _interp_block(tab_re, tab_im, blk, idx, wts, cj, n, chr_, chi_)
            for lane in range(nl):
                fl = eps_floor * js[lane]
                er[lane] = fl if fl > eps[n] else eps[n]
            _solve_lanes(chr_, chi_, js, er, slot_x, slot_b, slot_c, a, dinv, x, y, v, qv, nv)
            wt = w_f[n] * phi0[n]
            wn = wt * pist[n] * eps[n]
            for lane in range(nl):
                tf[lane] += wt * (jt[lane] - qv[lane] - er[lane] * nv[lane])
                nf[lane] += wn * nv[lane]
        for lane in range(nl):
            out[p0 + lane, 0] = tf[lane]
            out[p0 + lane, 1] = nf[lane]


def _integrate_centrosymmetric_nodes(
    tab_re,
    tab_im,
    js1,
    jt1,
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
    w_f,
    out,
    nl,
):  # pragma: no cover
    """``integrate_centrosymmetric`` for one profile, ``nl`` nodes at a time, one per lane.

    ``tab_re + 1j tab_im`` is the profile's χ table; ``out[0:2]`` receives (∑ w T, ∑ w N).
    Nodes past the end of a last, partial group repeat the last node with weight 0.
    """
    n_nodes = idx.shape[0]
    n_slots = idx.shape[1]
    n2 = 2 * slot_x.shape[0]
    chr_, chi_, a, dinv, x, y, v, qv, nv = _lane_scratch(n2, n_slots, nl)
    er = np.empty(nl)
    js = np.full(nl, js1)
    node = np.empty(nl, dtype=np.int64)
    wl = np.empty(nl)
    tf = 0.0
    nf = 0.0
    fl = eps_floor * js1
    for n0 in range(0, n_nodes, nl):
        _node_group(n0, n_nodes, w_f, node, wl)
        _interp_nodes(tab_re, tab_im, node, idx, wts, cj, chr_, chi_)
        for lane in range(nl):
            e = eps[node[lane]]
            er[lane] = fl if fl > e else e
        _solve_lanes(chr_, chi_, js, er, slot_x, slot_b, slot_c, a, dinv, x, y, v, qv, nv)
        for lane in range(nl):
            n = node[lane]
            wt = wl[lane] * phi0[n]
            tf += wt * (jt1 - qv[lane] - er[lane] * nv[lane])
            nf += wt * pist[n] * eps[n] * nv[lane]
    out[0] = tf
    out[1] = nf


# -- any layout: the complex Hermitian solve on lanes ----------------------------------------------


@nb.njit(inline="always")
def _solve_lanes_general(chr_, chi_, js, er, slot_x, slot_d, sc, qv, nv):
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


@nb.njit(inline="always")
def _general_scratch(kn, nl):
    return (
        np.empty((kn, kn, nl)),
        np.empty((kn, kn, nl)),
        np.empty((kn, nl)),
        np.empty((kn, nl)),
        np.empty((kn, nl)),
        np.empty((kn, nl)),
        np.empty((kn, nl)),
        np.empty(nl),
        np.empty(nl),
    )


def _integrate_general_lanes(
    tab_re,
    tab_im,
    js_all,
    jt_all,
    idx,
    wts,
    cj,
    slot_x,
    slot_d,
    phi0,
    pist,
    eps,
    eps_floor,
    w_f,
    out,
    nl,
):  # pragma: no cover
    """``integrate_general`` for ``nl`` profiles at a time, one per lane (tables as for
    ``integrate_centrosymmetric_lanes``)."""
    n_nodes = idx.shape[0]
    n_slots = idx.shape[1]
    kn = slot_x.shape[0]
    n_blocks = tab_re.shape[0]
    for blk in nb.prange(n_blocks):
        p0 = blk * nl
        chr_ = np.empty((n_slots, nl))
        chi_ = np.empty((n_slots, nl))
        sc = _general_scratch(kn, nl)
        qv = np.empty(nl)
        nv = np.empty(nl)
        er = np.empty(nl)
        js = np.empty(nl)
        jt = np.empty(nl)
        tf = np.zeros(nl)
        nf = np.zeros(nl)
        for lane in range(nl):
            js[lane] = js_all[p0 + lane]
            jt[lane] = jt_all[p0 + lane]
        for n in range(n_nodes):
            _interp_block(tab_re, tab_im, blk, idx, wts, cj, n, chr_, chi_)
            for lane in range(nl):
                fl = eps_floor * js[lane]
                er[lane] = fl if fl > eps[n] else eps[n]
            _solve_lanes_general(chr_, chi_, js, er, slot_x, slot_d, sc, qv, nv)
            wt = w_f[n] * phi0[n]
            wn = wt * pist[n] * eps[n]
            for lane in range(nl):
                tf[lane] += wt * (jt[lane] - qv[lane] - er[lane] * nv[lane])
                nf[lane] += wn * nv[lane]
        for lane in range(nl):
            out[p0 + lane, 0] = tf[lane]
            out[p0 + lane, 1] = nf[lane]


def _integrate_general_nodes(
    tab_re,
    tab_im,
    js1,
    jt1,
    idx,
    wts,
    cj,
    slot_x,
    slot_d,
    phi0,
    pist,
    eps,
    eps_floor,
    w_f,
    out,
    nl,
):  # pragma: no cover
    """``integrate_general`` for one profile, ``nl`` nodes at a time, one per lane."""
    n_nodes = idx.shape[0]
    n_slots = idx.shape[1]
    kn = slot_x.shape[0]
    chr_ = np.empty((n_slots, nl))
    chi_ = np.empty((n_slots, nl))
    sc = _general_scratch(kn, nl)
    qv = np.empty(nl)
    nv = np.empty(nl)
    er = np.empty(nl)
    js = np.full(nl, js1)
    node = np.empty(nl, dtype=np.int64)
    wl = np.empty(nl)
    tf = 0.0
    nf = 0.0
    fl = eps_floor * js1
    for n0 in range(0, n_nodes, nl):
        _node_group(n0, n_nodes, w_f, node, wl)
        _interp_nodes(tab_re, tab_im, node, idx, wts, cj, chr_, chi_)
        for lane in range(nl):
            e = eps[node[lane]]
            er[lane] = fl if fl > e else e
        _solve_lanes_general(chr_, chi_, js, er, slot_x, slot_d, sc, qv, nv)
        for lane in range(nl):
            n = node[lane]
            wt = wl[lane] * phi0[n]
            tf += wt * (jt1 - qv[lane] - er[lane] * nv[lane])
            nf += wt * pist[n] * eps[n] * nv[lane]
    out[0] = tf
    out[1] = nf


def _variant(fn, suffix):
    # numba names its on-disk cache after the function: each compiled variant needs its own name
    out = types.FunctionType(
        fn.__code__, fn.__globals__, fn.__name__ + suffix, fn.__defaults__, fn.__closure__
    )
    out.__qualname__ = fn.__qualname__ + suffix
    return out


# The lane kernels (what the engine runs): threaded over blocks of profiles, or one profile's
# nodes in lanes on the calling thread (releasing the GIL). The one-node-at-a-time kernels,
# threaded over profiles, are the reference the lane kernels are tested against.
integrate_centrosymmetric_lanes = nb.njit(parallel=True, cache=True, fastmath=True)(
    _variant(_integrate_centrosymmetric_lanes, "_parallel")
)
integrate_centrosymmetric_nodes = nb.njit(cache=True, nogil=True, fastmath=True)(
    _variant(_integrate_centrosymmetric_nodes, "_serial")
)
integrate_general_lanes = nb.njit(parallel=True, cache=True, fastmath=True)(
    _variant(_integrate_general_lanes, "_parallel")
)
integrate_general_nodes = nb.njit(cache=True, nogil=True, fastmath=True)(
    _variant(_integrate_general_nodes, "_serial")
)
integrate_centrosymmetric = nb.njit(parallel=True, cache=True)(
    _variant(_integrate_centrosymmetric, "_parallel")
)
integrate_general = nb.njit(parallel=True, cache=True)(_variant(_integrate_general, "_parallel"))



@nb.njit(parallel=True, cache=True)
def gather_lanes(src_re, src_im, blk, lane, out_re, out_im):  # pragma: no cover
    """Profiles ``(blk[k], lane[k])`` of a chunk's block tables into new blocks: column k of the
    output is ``out[k // nl, :, k % nl]``. Rows go 64 at a time per column, so that each source
    cache line is read once while it is warm (4× numpy's fancy indexing and its temporary)."""
    nl = out_re.shape[2]
    n = src_re.shape[1]
    for ob in nb.prange(out_re.shape[0]):
        for i0 in range(0, n, 64):
            i1 = min(i0 + 64, n)
            for l in range(nl):
                k = ob * nl + l
                b = blk[k]
                q = lane[k]
                for i in range(i0, i1):
                    out_re[ob, i, l] = src_re[b, i, q]
                    out_im[ob, i, l] = src_im[b, i, q]
