"""Reading a χ table in compiled code: the slots, 4-point Lagrange interpolation, lane gathers.

A χ table holds χ(u) = Σ_l J_l exp(2iπ h'_l u) of one profile (or of a block of profiles, one
per lane) on a uniform grid in u; a quadrature node needs it at a few distinct points, its slots
(slots.py), each read by interpolation. A negative slot s stands for the conjugate of slot
−(s + 1) (χ(−u) = conj χ(u)).
"""

from __future__ import annotations

import numba as nb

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
def _slot_sign(s):
    # slot s, or the conjugate of slot −(s + 1): the row to read and the sign of its imaginary part
    if s >= 0:
        return s, 1.0
    return -s - 1, -1.0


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
