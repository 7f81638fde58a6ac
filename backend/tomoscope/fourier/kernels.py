"""Compiled (numba) kernels of the fast path: per frequency a small Hermitian solve per profile.

Every kernel reads χ(u) = Σ_l J_l exp(2iπ h'_l u), the one-dimensional transform of a profile's
sensed layers, from a table on a uniform grid (4-point Lagrange interpolation, interp.py), builds
the normalised covariance A = X + ε I of the guide-star measurements (X_kk' = χ(f·(α_k − α_k')),
right-hand side x_k = χ(f·α_k), ε = σ²/(|m|² φ0)), solves A y = x by Cholesky and accumulates

    T(f) = φ0 (J_tot − xᴴy − ε_r ‖y‖²)      N(f) = φ0 ε ‖y‖²      R = T + Π N

with the weights of the quadrature rule: ``out[q] = (∑ w T, ∑ w N)`` for profile ``prof[q]``.
For asterisms with α_{k+M} = −α_k (even numbers of evenly spaced stars) the unitary change of
basis (v_k ± v_{k+M})/√2 makes A real symmetric and x real, halving the work twice over
(``*_centrosymmetric_*``); any layout takes the complex Cholesky (``*_general_*``).

The lane kernels here are what the engine runs: many profiles (``*_lanes``, threaded over blocks
of profiles) or many nodes of one profile (``*_nodes``, on the calling thread, releasing the GIL)
solved side by side. Each node loop is written once, for both algebras: the solve and its buffers
come from solves.py, chosen by the slots the kernel is given. The one-node-at-a-time kernels
(scalar.py) are the reference they are tested against; unrolled.py holds the lane kernels with
the solve written out for each number of stars up to eight.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from tomoscope.fourier.interp import (
    INTERP_BACK,
    INTERP_POINTS,
    TABLE_GUARD,
    _interp_block,
    _interp_nodes,
    gather_lanes,
)
from tomoscope.fourier.scalar import integrate_centrosymmetric, integrate_general
from tomoscope.fourier.solves import scratch, solve

__all__ = ["INTERP_BACK", "INTERP_POINTS", "NODE_LANES", "PROFILE_LANES", "TABLE_GUARD",
           "gather_lanes", "integrate_centrosymmetric", "integrate_centrosymmetric_lanes",
           "integrate_centrosymmetric_nodes", "integrate_general", "integrate_general_lanes",
           "integrate_general_nodes"]

PROFILE_LANES = 64
"""Profiles solved together by ``integrate_*_lanes`` (one per lane, at one node)."""
NODE_LANES = 32
"""Nodes solved together for one profile by ``integrate_*_nodes``."""
# The lane kernels run many independent small solves side by side, the lane index innermost. The
# lane count is a run-time argument, not a constant: loops of a constant short count are unrolled
# into scalar code, while loops of a run-time count are vectorised (SIMD, with a run-time alias
# check), and their independent lanes overlap the long-latency square roots and divisions.


@nb.njit(inline="always")
def _buffers(n_slots, slots, nl):
    # χ at the slots (re, im), the solve's own buffers, its results x̃ᵀy and ‖y‖², and ε_r
    return (np.empty((n_slots, nl)), np.empty((n_slots, nl)), scratch(slots, nl), np.empty(nl),
            np.empty(nl), np.empty(nl))


@nb.njit(inline="always")
def _profile_block(blk, tab_re, tab_im, js_all, jt_all, idx, wts, cj, slots, phi0, pist, eps,
                   eps_floor, w_f, out, nl):
    """The profiles of block ``blk``, one per lane, over every node.

    The χ tables come in blocks of ``nl`` profiles, ``tab_re[b, i, l] + 1j tab_im[b, i, l]`` =
    χ_p(u_i) for p = b·nl + l, so that the interpolation of one node reads the lanes' samples
    from adjacent memory, and a block's table stays in the core's cache.
    """
    n_nodes = idx.shape[0]
    p0 = blk * nl
    chr_, chi_, sc, qv, nv, er = _buffers(idx.shape[1], slots, nl)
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
        solve(chr_, chi_, js, er, slots, sc, qv, nv)
        wt = w_f[n] * phi0[n]
        wn = wt * pist[n] * eps[n]
        for lane in range(nl):
            tf[lane] += wt * (jt[lane] - qv[lane] - er[lane] * nv[lane])
            nf[lane] += wn * nv[lane]
    for lane in range(nl):
        out[p0 + lane, 0] = tf[lane]
        out[p0 + lane, 1] = nf[lane]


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


@nb.njit(inline="always")
def _profile_nodes(tab_re, tab_im, js1, jt1, idx, wts, cj, slots, phi0, pist, eps, eps_floor,
                   w_f, out, nl):
    """One profile, ``nl`` nodes at a time, one per lane.

    ``tab_re + 1j tab_im`` is the profile's χ table; ``out[0:2]`` receives (∑ w T, ∑ w N).
    Nodes past the end of a last, partial group repeat the last node with weight 0.
    """
    n_nodes = idx.shape[0]
    chr_, chi_, sc, qv, nv, er = _buffers(idx.shape[1], slots, nl)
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
        solve(chr_, chi_, js, er, slots, sc, qv, nv)
        for lane in range(nl):
            n = node[lane]
            wt = wl[lane] * phi0[n]
            tf += wt * (jt1 - qv[lane] - er[lane] * nv[lane])
            nf += wt * pist[n] * eps[n] * nv[lane]
    out[0] = tf
    out[1] = nf


# The kernels: the same node loops, given the slots of one algebra or the other.
_LANES = nb.njit(parallel=True, cache=True, fastmath=True)
_NODES = nb.njit(cache=True, nogil=True, fastmath=True)


@_LANES
def integrate_centrosymmetric_lanes(tab_re, tab_im, js_all, jt_all, idx, wts, cj, slot_x, slot_b,
                                    slot_c, phi0, pist, eps, eps_floor, w_f, out,
                                    nl):  # pragma: no cover
    """``integrate_centrosymmetric`` for ``nl`` profiles at a time, one per lane."""
    for blk in nb.prange(tab_re.shape[0]):
        _profile_block(blk, tab_re, tab_im, js_all, jt_all, idx, wts, cj, (slot_x, slot_b, slot_c),
                       phi0, pist, eps, eps_floor, w_f, out, nl)


@_LANES
def integrate_general_lanes(tab_re, tab_im, js_all, jt_all, idx, wts, cj, slot_x, slot_d, phi0,
                            pist, eps, eps_floor, w_f, out, nl):  # pragma: no cover
    """``integrate_general`` for ``nl`` profiles at a time, one per lane."""
    for blk in nb.prange(tab_re.shape[0]):
        _profile_block(blk, tab_re, tab_im, js_all, jt_all, idx, wts, cj, (slot_x, slot_d), phi0,
                       pist, eps, eps_floor, w_f, out, nl)


@_NODES
def integrate_centrosymmetric_nodes(tab_re, tab_im, js1, jt1, idx, wts, cj, slot_x, slot_b,
                                    slot_c, phi0, pist, eps, eps_floor, w_f, out,
                                    nl):  # pragma: no cover
    """``integrate_centrosymmetric`` for one profile, ``nl`` nodes at a time, one per lane."""
    _profile_nodes(tab_re, tab_im, js1, jt1, idx, wts, cj, (slot_x, slot_b, slot_c), phi0, pist,
                   eps, eps_floor, w_f, out, nl)


@_NODES
def integrate_general_nodes(tab_re, tab_im, js1, jt1, idx, wts, cj, slot_x, slot_d, phi0, pist,
                            eps, eps_floor, w_f, out, nl):  # pragma: no cover
    """``integrate_general`` for one profile, ``nl`` nodes at a time, one per lane."""
    _profile_nodes(tab_re, tab_im, js1, jt1, idx, wts, cj, (slot_x, slot_d), phi0, pist, eps,
                   eps_floor, w_f, out, nl)
