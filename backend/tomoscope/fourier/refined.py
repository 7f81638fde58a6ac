"""How many profiles a call is expected to refine, as the work estimate counts them.

A profile whose quadrature error at level START_LEVEL + 1 exceeds the accuracy asked for is
evaluated at the next two levels, and some of those at the finest (:mod:`tomoscope.fourier.
refine`). Which profiles do depends on the profile and on the asterism's geometry in ways no
closed form follows: on the shipped database the share goes from none (one or two stars) to
most of the profiles (nine stars at 6′ and 45°), and it does not grow steadily with the
diameter. So the estimate reads the shares measured on a sample of that database
(:mod:`tomoscope.fourier.refinement_table`, made by benchmarks/refinement.py) at the grid
point at or above the call's diameter and zenith angle (the larger of the two neighbours in
between, the shares being uneven), with a floor for profiles unlike those of the sample.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence

from tomoscope.fourier import refinement_table as table

SHARE_FLOOR = 0.0005
"""Least share of refined profiles counted (none of the sample refines with one or two stars;
a user's profiles may): a call of a few thousand profiles counts one refined."""
FINEST_OF_REFINED = 0.01
"""Least share of the refined profiles counted at the finest level."""


def _neighbours(grid: tuple[float, ...], x: float) -> tuple[int, ...]:
    """Indices of the grid points around x (one at or beyond an end)."""
    i = bisect.bisect_left(grid, x)
    if i == 0:
        return (0,)
    if i >= len(grid):
        return (len(grid) - 1,)
    return (i,) if grid[i] == x else (i - 1, i)


def _zenith_deg(airmass: float) -> float:
    return math.degrees(math.acos(min(1.0, 1.0 / max(airmass, 1.0))))


def _lookup(shares: Mapping[int, Sequence[Sequence[float]]], asterism_arcmin: float,
            airmass: float, n_stars: int) -> float:
    """The table's share at the cells around (Θ, zenith), the largest of them; above the
    table's numbers of stars, the largest over every number of stars."""
    stars = [n_stars] if n_stars in shares else list(shares)
    zs = _neighbours(table.ZENITH_DEG, _zenith_deg(airmass))
    ts = _neighbours(table.THETA_ARCMIN, max(asterism_arcmin, 0.0))
    return max(shares[k][z][t] for k in stars for z in zs for t in ts)


def refined_share(asterism_arcmin: float, airmass: float = 1.0, n_stars: int = 6) -> float:
    """Share of a call's profiles expected refined past level START_LEVEL + 1."""
    return max(SHARE_FLOOR, _lookup(table.REFINED, asterism_arcmin, airmass, n_stars))


def finest_share(asterism_arcmin: float, airmass: float = 1.0, n_stars: int = 6,
                 of_refined: float = FINEST_OF_REFINED) -> float:
    """Share of a call's profiles expected at the finest level: the measured one, or
    ``of_refined`` of the refined ones if that is more."""
    return max(of_refined * refined_share(asterism_arcmin, airmass, n_stars),
               _lookup(table.FINEST, asterism_arcmin, airmass, n_stars))
