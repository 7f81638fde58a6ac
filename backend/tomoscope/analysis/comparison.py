"""Comparison profile sets placed on every error distribution (docs/database.md).

The sets (the ESO 35-layer median and seeing quartiles, the database's category means and its
shape clusters) are made by :mod:`tomoscope.database.comparison_sets`, where each is described,
and their names are importable from here as well.

Farley et al. (2019, MNRAS 488, 213, Table 2) compare the tomographic error of these sets with the
database's distribution: :func:`comparison_table` builds that table.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from tomoscope.analysis.distribution import percentile_of
from tomoscope.database.comparison_sets import (
    CategoryThresholds,
    ClusterResult,
    ComparisonCandidate,
    category_masks,
    category_means,
    comparison_candidates,
    eso35_candidates,
    shape_clusters,
    shape_features,
)
from tomoscope.serialize import to_json

__all__ = [
    "CategoryThresholds",
    "ClusterResult",
    "ComparisonCandidate",
    "ComparisonRow",
    "ComparisonTable",
    "category_masks",
    "category_means",
    "comparison_candidates",
    "comparison_table",
    "eso35_candidates",
    "shape_clusters",
    "shape_features",
]


# ---------------------------------------------------------------------------------------------
# The comparison table (Farley et al. 2019, Table 2)
# ---------------------------------------------------------------------------------------------

class _HasErrors(Protocol):
    name: str
    kind: str
    errors: Any  # ErrorTable-like: asterisms_arcmin (A,), total_nm (1, A)


@dataclass
class ComparisonRow:
    """One row of the comparison table.

    ``q1_nm``, ``median_nm``, ``q3_nm`` (A,) are the quartiles over the row's profiles; for a
    single profile all three are its error. ``percentile`` (A,) is the position of the row's
    median in the database distribution (0-100).
    """

    name: str
    kind: str
    n_profiles: int
    q1_nm: NDArray[np.float64]
    median_nm: NDArray[np.float64]
    q3_nm: NDArray[np.float64]
    percentile: NDArray[np.float64]

    def to_dict(self) -> dict[str, Any]:
        return to_json({"name": self.name, "kind": self.kind, "n_profiles": self.n_profiles,
                        "q1_nm": self.q1_nm, "median_nm": self.median_nm, "q3_nm": self.q3_nm,
                        "percentile": self.percentile})


@dataclass
class ComparisonTable:
    """Database quartiles per asterism and each comparison entry's error, with group rows
    (kind ``"group"``) summarising the category, cluster-mean and cluster-medoid sets."""

    asterisms_arcmin: NDArray[np.float64]
    kind_of_error: str
    rows: list[ComparisonRow]

    def to_dict(self) -> dict[str, Any]:
        return {"asterisms_arcmin": to_json(self.asterisms_arcmin),
                "kind_of_error": self.kind_of_error,
                "rows": [r.to_dict() for r in self.rows]}

    def to_frame(self) -> pd.DataFrame:
        """Long table: one row per entry, columns ``<stat>_<Θ>`` (e.g. ``median_nm_2``)."""
        recs = []
        for r in self.rows:
            rec: dict[str, Any] = {"name": r.name, "kind": r.kind, "n_profiles": r.n_profiles}
            for i, a in enumerate(self.asterisms_arcmin):
                t = f"{a:g}"
                rec[f"q1_nm_{t}"] = r.q1_nm[i]
                rec[f"median_nm_{t}"] = r.median_nm[i]
                rec[f"q3_nm_{t}"] = r.q3_nm[i]
                rec[f"percentile_{t}"] = r.percentile[i]
            recs.append(rec)
        return pd.DataFrame.from_records(recs)


def _match_columns(asterisms: NDArray[np.float64], entry_ast: NDArray[np.float64],
                   name: str) -> NDArray[np.intp]:
    idx = []
    for a in asterisms:
        hit = np.flatnonzero(np.isclose(entry_ast, a, rtol=0, atol=1e-9))
        if hit.size == 0:
            raise ValueError(f"comparisons: entry {name!r} has no error at {a:g} arcmin")
        idx.append(int(hit[0]))
    return np.asarray(idx)


def comparison_table(
    errors_nm: ArrayLike,
    asterisms_arcmin: ArrayLike,
    comparisons: Sequence[_HasErrors] = (),
    kind: str = "total",
) -> ComparisonTable:
    """Table 2 of Farley et al. (2019): database Q1/median/Q3 per asterism and the comparisons.

    Parameters
    ----------
    errors_nm : (P, A) database errors in nm.
    asterisms_arcmin : (A,) asterism diameters of the columns.
    comparisons : entries with ``name``, ``kind`` and ``errors`` (an ``ErrorTable`` of one row,
        e.g. ``ComparisonProfile``); their errors are matched to the columns by asterism.
    kind : which error: ``total``, ``tomography`` or ``noise`` (attribute ``<kind>_nm``).
    """
    e = np.asarray(errors_nm, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    ast = np.atleast_1d(np.asarray(asterisms_arcmin, dtype=float))
    if e.ndim != 2 or e.shape[1] != ast.size:
        raise ValueError(f"errors_nm: shape {e.shape} does not match {ast.size} asterisms")
    if kind not in ("total", "tomography", "noise"):
        raise ValueError(f"kind: must be total, tomography or noise, got {kind!r}")
    q = np.percentile(e, [25, 50, 75], axis=0)
    ordered = np.sort(e, axis=0)

    def pct_of(v: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array([float(percentile_of(ordered[:, i], v[i])) for i in range(ast.size)])

    rows = [ComparisonRow("database", "database", e.shape[0], q[0], q[1], q[2], pct_of(q[1]))]
    groups: dict[str, list[NDArray[np.float64]]] = {}
    for c in comparisons:
        vals = np.asarray(getattr(c.errors, f"{kind}_nm"), float).reshape(-1)
        cols = _match_columns(ast, np.asarray(c.errors.asterisms_arcmin, float).reshape(-1),
                              c.name)
        v = vals[cols]
        pct = pct_of(v)
        rows.append(ComparisonRow(c.name, c.kind, 1, v, v.copy(), v.copy(), pct))
        groups.setdefault(c.kind, []).append(v)
    for g, vs in groups.items():
        if g == "eso35" or len(vs) < 2:
            continue
        arr = np.stack(vs)
        gq = np.percentile(arr, [25, 50, 75], axis=0)
        pct = pct_of(gq[1])
        rows.append(ComparisonRow(f"{g} (all {len(vs)})", "group", len(vs), gq[0], gq[1], gq[2],
                                  pct))
    return ComparisonTable(ast, kind, rows)
