"""Polar Gauss quadrature over one quadrant of the DM-controlled square, in a sequence of orders.

The residual PSD R(f) of K evenly spaced guide stars (one on the x axis) is symmetric under
fy → −fy and f → −f, so one quadrant [0, fc]² carries the whole integral. Its structure sets the
rule:

- R is smooth in angle between the mirror lines of the asterism (multiples of π/K for even K,
  of π/(2K) for odd K once f → −f is added; 30° for the hexagon), where it has its sharp
  features: ridges and troughs where two guide stars project onto the same u = f·α. Angular
  panels end on those lines, so that a Gauss rule inside each converges fast;
- in radius R rises over f ≈ 1/D (piston filter, outer scale) and, at very low f, turns over
  where the noise overtakes the signal of the slopes; annuli graded geometrically (octaves,
  from fc down to fc/2^12) resolve both, with a few nodes in the inner, smooth annuli and most of
  them in the outer octaves that hold most of the integral; the middle octaves below them, where
  R still oscillates in angle for wide asterisms and high layers, get the outer angular nodes;
- the two corners fc < |f| < edge of the square are mapped to rectangles
  r = fc + s (r_e(θ) − fc), r_e(θ) = fc / max(cos θ, sin θ), split at 45° (where r_e has a kink)
  and at the asterism's mirror lines.

Each panel is a tensor product of Gauss-Legendre rules. The orders of the sequence grow by about
1.5 per step; the rules are not nested, so two successive orders are two independent samplings of
R and their difference estimates the error of the coarser one. Convergence and accuracy are
documented in docs/engine.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

ORDERS = (4, 6, 9, 13, 19, 28)
"""Gauss nodes per outer octave in radius and per 30° of angle, by level (the angular ones
× :func:`angular_scale`: 2 for five, seven and more guide stars)."""
MAX_LEVEL = len(ORDERS) - 1
GRADING_DEPTH = 12
"""Annuli are octaves from fc down to fc/2^GRADING_DEPTH, plus the disk inside."""
OUTER_OCTAVES = 4
"""Annuli with order-dependent node counts in radius and angle."""
MIDDLE_OCTAVES = 1
MIDDLE_UNTIL_ARCMIN = 6.0
"""Octaves below the outer ones with the outer angular nodes and half the radial ones: one for
asterisms up to MIDDLE_UNTIL_ARCMIN, one more per doubling beyond (:func:`middle_octaves`).
R(f) oscillates in angle wherever f h Θ is of order one or more: for a layer at 20 km and
Θ = 4′ from f ≈ fc/40 on, far inside the four outer octaves. With the inner rule there, three
stars at 4′ were 1.2-3.3 % off on the default profiles while their two levels agreed; the
hexagon at 6′ 1.1 % (docs/engine.md, "The quadrature"). The remaining inner annuli keep a
fixed small rule."""
INNER_RADIAL = 4
INNER_ANGULAR = 2
"""Least nodes of an inner annulus: in radius, and per 30° of angle (they grow as order/2 and
order/4 at the finer levels, so that every part of the rule converges)."""
CORNER_RADIAL_FRACTION = 0.5
"""Radial nodes of a corner panel, as a fraction of the order."""
DOUBLE_ANGULAR_BELOW = 5
PLAIN_ANGULAR = 6
"""Asterisms of at least DOUBLE_ANGULAR_BELOW guide stars, the hexagon (PLAIN_ANGULAR) apart,
get twice the angular nodes of the order in the outer and middle annuli and the corners. With
more pairs of stars R(f) has more structure in angle between the mirror lines: at the plain
orders five stars at 2′ were up to 0.66 % off on the default profiles with their two levels
agreeing, and a quarter to a third of the evaluations of seven or eight stars were refined to
levels 4-5; with twice the angular nodes they are accepted at level 2 and within 0.1-0.2 %.
The hexagon, whose 30° panels end on all of its ridges, and up to four stars stay within
0.3 % at the plain orders (docs/engine.md)."""


@dataclass(frozen=True)
class PolarRule:
    """Nodes (fx, fy ≥ 0) and weights of one quadrant, ×4 for the whole square."""

    fx: NDArray[np.float64]
    fy: NDArray[np.float64]
    weights: NDArray[np.float64]
    level: int

    @property
    def size(self) -> int:
        return int(self.fx.size)


@lru_cache(maxsize=64)
def _gauss(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.polynomial.legendre.leggauss(n)


def _gauss_on(n: int, a: float, b: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x, w = _gauss(n)
    return 0.5 * (a + b) + 0.5 * (b - a) * x, 0.5 * (b - a) * w


def mirror_angles(n_stars: int) -> NDArray[np.float64]:
    """The asterism's mirror lines in [0, π/2] (with f → −f), as angular panel edges (rad)."""
    step = np.pi / n_stars if n_stars % 2 == 0 else np.pi / (2 * n_stars)
    k = int(np.floor((np.pi / 2) / step + 1e-9))
    edges = [i * step for i in range(k + 1)]
    if edges[-1] < np.pi / 2 - 1e-12:
        edges.append(np.pi / 2)
    return np.array(edges)


def angular_scale(n_stars: int) -> float:
    """Factor of the angular nodes of the outer annuli and the corners for K guide stars."""
    return 2.0 if n_stars >= DOUBLE_ANGULAR_BELOW and n_stars != PLAIN_ANGULAR else 1.0


def middle_octaves(asterism_arcmin: float) -> int:
    """Middle octaves of the rule for an asterism of diameter Θ (arcmin)."""
    if asterism_arcmin <= MIDDLE_UNTIL_ARCMIN:
        return MIDDLE_OCTAVES
    return MIDDLE_OCTAVES + int(np.ceil(np.log2(asterism_arcmin / MIDDLE_UNTIL_ARCMIN) - 1e-12))


def _angular_nodes(order: float, width: float, minimum: int = 2) -> int:
    return max(minimum, int(round(order * width / (np.pi / 6))))


@lru_cache(maxsize=64)
def polar_rule(cutoff: float, level: int, n_stars: int = 6,
               middle: int = MIDDLE_OCTAVES) -> PolarRule:
    """Quadrature of ∬ over |fx|, |fy| < cutoff of a function with the quadrant symmetry.

    Parameters
    ----------
    cutoff : fc = 1/(2 pitch), m⁻¹.
    level : index into ``ORDERS``.
    n_stars : number of evenly spaced guide stars (sets the angular panels).
    middle : octaves below the outer ones with their angular nodes (:func:`middle_octaves`).
    """
    if not 0 <= level <= MAX_LEVEL:
        raise ValueError(f"level must be in [0, {MAX_LEVEL}]")
    if n_stars < 1:
        raise ValueError("n_stars must be at least 1")
    order = ORDERS[level]
    angular_order = angular_scale(n_stars) * order
    ang = mirror_angles(n_stars)
    fxs, fys, ws = [], [], []

    def add(r, th, jac, wr, wt):
        fxs.append((r * np.cos(th)).ravel())
        fys.append((r * np.sin(th)).ravel())
        ws.append((4.0 * jac * np.outer(wr, wt)).ravel())

    edges = [0.0] + [cutoff * 2.0 ** (-k) for k in range(GRADING_DEPTH, -1, -1)]
    n_annuli = len(edges) - 1
    for p in range(n_annuli):
        middle_p = n_annuli - OUTER_OCTAVES - middle <= p < n_annuli - OUTER_OCTAVES
        outer = p >= n_annuli - OUTER_OCTAVES or middle_p
        n_r = order if outer and not middle_p else max(INNER_RADIAL, order // 2)
        rr, wr = _gauss_on(n_r, edges[p], edges[p + 1])
        inner_angular = max(INNER_ANGULAR, order // 4)
        for a, b in zip(ang[:-1], ang[1:], strict=True):
            n_th = _angular_nodes(angular_order, b - a) if outer else max(
                1, int(round(inner_angular * (b - a) / (np.pi / 6)))
            )
            tt, wt = _gauss_on(n_th, a, b)
            R, TH = np.meshgrid(rr, tt, indexing="ij")
            add(R, TH, R, wr, wt)
    corner_edges = np.unique(np.round(np.concatenate([ang, [np.pi / 4]]), 12))
    ss, wss = _gauss_on(max(2, int(np.ceil(order * CORNER_RADIAL_FRACTION))), 0.0, 1.0)
    for a, b in zip(corner_edges[:-1], corner_edges[1:], strict=True):
        # at least 3 nodes: r_e(θ) = fc / max(cos θ, sin θ) is not a polynomial in θ
        tt, wt = _gauss_on(_angular_nodes(angular_order, b - a, 3), a, b)
        S, TH = np.meshgrid(ss, tt, indexing="ij")
        re = cutoff / np.maximum(np.cos(TH), np.sin(TH))
        R = cutoff + S * (re - cutoff)
        add(R, TH, R * (re - cutoff), wss, wt)
    return PolarRule(np.concatenate(fxs), np.concatenate(fys), np.concatenate(ws), level)
