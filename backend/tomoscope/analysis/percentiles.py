"""Percentile of each profile at one asterism against another (Farley et al. 2019, §4.2, Fig. 5).

A profile's rank in the error distribution changes with the asterism diameter when its
turbulence moves between altitudes that small and large asterisms weigh differently; the
profiles far off the diagonal are the ones a simulation at the wrong asterism would misjudge.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.analysis.distribution import percentile_ranks
from tomoscope.serialize import to_json


@dataclass
class PercentileShift:
    """Percentiles (0-100) of every profile at asterisms ``a`` and ``b``.

    ``movers`` are the row indices of the ``n_named`` profiles with the largest |shift|
    (shift = percentile at b − percentile at a), largest first.
    """

    asterism_a_arcmin: float
    asterism_b_arcmin: float
    percentile_a: NDArray[np.float64]
    percentile_b: NDArray[np.float64]
    shift: NDArray[np.float64]
    spearman_rho: float
    movers: NDArray[np.int64]
    mover_ids: list[str] | None

    def to_dict(self, full: bool = True) -> dict[str, Any]:
        """JSON-native dict; ``full=False`` leaves out the per-profile arrays."""
        m = self.movers
        out: dict[str, Any] = {
            "asterism_a_arcmin": self.asterism_a_arcmin,
            "asterism_b_arcmin": self.asterism_b_arcmin,
            "spearman_rho": self.spearman_rho,
            "movers": {
                "index": m, "id": self.mover_ids, "percentile_a": self.percentile_a[m],
                "percentile_b": self.percentile_b[m], "shift": self.shift[m],
            },
        }
        if full:
            out.update(percentile_a=self.percentile_a, percentile_b=self.percentile_b)
        return to_json(out)


def percentile_shift(
    errors_nm: ArrayLike,
    asterisms_arcmin: ArrayLike,
    a_arcmin: float,
    b_arcmin: float,
    n_named: int = 10,
    ids: Sequence[str] | None = None,
) -> PercentileShift:
    """Percentile of each profile at asterism ``a_arcmin`` against ``b_arcmin``.

    Parameters
    ----------
    errors_nm : (P, A) errors in nm.
    asterisms_arcmin : (A,) asterism diameters of the columns.
    a_arcmin, b_arcmin : the two diameters compared (must be columns).
    n_named : how many of the profiles that move most to name.
    ids : optional profile ids (P,) used to name them.
    """
    e = np.asarray(errors_nm, dtype=float)
    ast = np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float))
    if e.ndim != 2 or e.shape[1] != ast.size:
        raise ValueError(f"errors_nm: shape {e.shape} does not match {ast.size} asterisms")
    cols = []
    for name, v in (("a_arcmin", a_arcmin), ("b_arcmin", b_arcmin)):
        hit = np.flatnonzero(np.isclose(ast, v, rtol=0, atol=1e-9))
        if hit.size == 0:
            built = ", ".join(f"{x:g}" for x in ast)
            raise ValueError(f"{name}: {v:g} arcmin is not a column (have {built})")
        cols.append(int(hit[0]))
    if ids is not None and len(ids) != e.shape[0]:
        raise ValueError(f"ids: has {len(ids)} entries for {e.shape[0]} profiles")
    pa = percentile_ranks(e[:, cols[0]])
    pb = percentile_ranks(e[:, cols[1]])
    shift = pb - pa
    k = max(0, min(int(n_named), e.shape[0]))
    order = np.argsort(-np.abs(shift), kind="stable")[:k]
    # Spearman's rho is Pearson's r of the ranks
    rho = float(np.corrcoef(pa, pb)[0, 1]) if e.shape[0] > 1 else float("nan")
    return PercentileShift(float(ast[cols[0]]), float(ast[cols[1]]), pa, pb, shift, rho,
                           order.astype(np.int64),
                           None if ids is None else [str(ids[i]) for i in order])
