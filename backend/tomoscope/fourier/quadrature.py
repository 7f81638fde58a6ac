"""Nested polar quadrature over one quadrant of the DM-controlled square.

The residual PSD R(f) of an evenly spaced asterism with a star on the x axis is symmetric under
fy → −fy (the asterism's mirror) and f → −f (real phases), so one quadrant [0, fc]² carries the
whole integral. R is nearly isotropic near f = 0, where it rises over f ≈ 1/D (piston filter, outer
scale, noise), and carries angular ridges at large f for high layers and wide asterisms. The rule:

- the quarter disk |f| < fc is cut into annuli graded geometrically towards f = 0 (fine there,
  where R rises over 1/D compared to fc), with fewer angles in the inner annuli (nearly
  isotropic) than in the outer ones;
- the two corners fc < |f| < edge of the square, one each side of 45°, are each mapped to a
  rectangle r = fc + s (r_e(θ) − fc), with r_e(θ) = fc / max(cos θ, sin θ) smooth inside each;
- in each panel, a tensor product of Fejér's second rule in radius and angle.

Fejér-2 rules with 2^k − 1 nodes are nested: the rule of level ℓ − 1 is a subset of level ℓ, so
one evaluation at level ℓ gives the integrals of levels ℓ, ℓ − 1 and ℓ − 2, whose differences
estimate the quadrature error. Convergence and accuracy are
documented in docs/engine.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

N_PANELS = 8
"""Radial panels: t in [0, 2^-7], [2^-7, 2^-6], …, [1/2, 1]."""
RADIAL_BITS = 2
"""Level-0 radial nodes per panel: 2^RADIAL_BITS − 1."""
ANGULAR_BITS_OUTER = 4
"""Level-0 angular nodes over 90° in the outer annulus: 2^ANGULAR_BITS_OUTER − 1; one bit less
per annulus inwards, down to 1 node."""
CORNER_RADIAL_BITS = 1
CORNER_ANGULAR_BITS = 3
"""Level-0 nodes of each corner fc < |f| < edge: 2^bits − 1 radially and over 45°."""
MAX_LEVEL = 5


@lru_cache(maxsize=16)
def fejer2(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fejér's second rule on [−1, 1] with n = 2^k − 1 nodes (open, nested under n → 2n + 1)."""
    k = np.arange(1, n + 1)
    th = k * np.pi / (n + 1)
    j = np.arange(1, (n + 1) // 2 + 1)
    s = np.sin(np.outer(th, 2 * j - 1)) / (2 * j - 1)
    w = 4.0 * np.sin(th) / (n + 1) * s.sum(axis=1)
    return np.cos(th)[::-1].copy(), w[::-1].copy()


@dataclass(frozen=True)
class PolarRule:
    """Nodes (fx, fy ≥ 0) and weights of one quadrant, ×4 for the whole square.

    ``weights`` integrate at this level, ``weights_coarse`` and ``weights_coarse2`` at the one
    and two levels below with the subsets of nodes they share (zero elsewhere).
    """

    fx: NDArray[np.float64]
    fy: NDArray[np.float64]
    weights: NDArray[np.float64]
    weights_coarse: NDArray[np.float64]
    weights_coarse2: NDArray[np.float64]
    level: int

    @property
    def size(self) -> int:
        return int(self.fx.size)


def _panel_rule(n: int, a: float, b: float) -> tuple[NDArray[np.float64], ...]:
    """Nodes and weights of Fejér-2 on [a, b] with n nodes, and of its two nested sub-rules.

    A rule too small to have a sub-rule stands for it (its error is then not estimated).
    """
    x, w = fejer2(n)
    t = 0.5 * (a + b) + 0.5 * (b - a) * x
    wf = 0.5 * (b - a) * w
    wc = wf.copy()
    wc2 = wf.copy()
    if n >= 3:
        wc = np.zeros(n)
        wc[1::2] = 0.5 * (b - a) * fejer2((n - 1) // 2)[1]
        wc2 = wc.copy()
    if n >= 7:
        wc2 = np.zeros(n)
        wc2[3::4] = 0.5 * (b - a) * fejer2((n - 3) // 4)[1]
    return t, wf, wc, wc2


@lru_cache(maxsize=32)
def polar_rule(cutoff: float, level: int) -> PolarRule:
    """Quadrature of ∬ over |fx|, |fy| < cutoff of a function with the quadrant symmetry."""
    if not 0 <= level <= MAX_LEVEL:
        raise ValueError(f"level must be in [0, {MAX_LEVEL}]")
    fxs, fys, ws, wcs, wc2s = [], [], [], [], []

    def add(r, th, jac, rr, tt):
        fxs.append((r * np.cos(th)).ravel())
        fys.append((r * np.sin(th)).ravel())
        ws.append((4.0 * jac * np.outer(rr[1], tt[1])).ravel())
        wcs.append((4.0 * jac * np.outer(rr[2], tt[2])).ravel())
        wc2s.append((4.0 * jac * np.outer(rr[3], tt[3])).ravel())

    # annuli of the quarter disk r < fc: R is nearly isotropic there, fewer angles inwards
    edges = [0.0] + [cutoff * 2.0 ** (-(N_PANELS - 1 - i)) for i in range(N_PANELS)]
    for p in range(N_PANELS):
        depth = N_PANELS - 1 - p  # 0 for the outer annulus
        nr = 2 ** (RADIAL_BITS + level) - 1
        nth = 2 ** (max(0, ANGULAR_BITS_OUTER - depth) + level) - 1
        rr = _panel_rule(nr, edges[p], edges[p + 1])
        tt = _panel_rule(nth, 0.0, np.pi / 2)
        R, TH = np.meshgrid(rr[0], tt[0], indexing="ij")
        add(R, TH, R, rr, tt)
    # the two corners fc < r < r_e(θ), each over 45°, r = fc + s (r_e − fc)
    nr = 2 ** (CORNER_RADIAL_BITS + level) - 1
    nth = 2 ** (CORNER_ANGULAR_BITS + level) - 1
    ss = _panel_rule(nr, 0.0, 1.0)
    for th_lo, th_hi in ((0.0, np.pi / 4), (np.pi / 4, np.pi / 2)):
        tt = _panel_rule(nth, th_lo, th_hi)
        S, TH = np.meshgrid(ss[0], tt[0], indexing="ij")
        re = cutoff / np.maximum(np.cos(TH), np.sin(TH))
        R = cutoff + S * (re - cutoff)
        add(R, TH, R * (re - cutoff), ss, tt)
    return PolarRule(
        np.concatenate(fxs),
        np.concatenate(fys),
        np.concatenate(ws),
        np.concatenate(wcs),
        np.concatenate(wc2s),
        level,
    )
