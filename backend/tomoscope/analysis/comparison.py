"""Comparison profile sets placed on every error distribution (DESIGN.md section 4).

- the ESO 35-layer median and seeing-quartile profiles (Sarazin et al. 2013, ESO-258292);
- category means of the database in the style of Sarazin et al. (2017, ESO 2nd AO4ELT-era
  "Defining reference turbulence profiles for E-ELT AO performance simulations"): *good* (weak
  integrated turbulence), *high* (dominated by turbulence above the ground layer), *low*
  (dominated by the ground layer) and *all*; the thresholds are not published, so they are
  parameters here (:class:`CategoryThresholds`);
- shape clusters in the style of Farley et al. (2018, MNRAS 481, 4030): hierarchical (Ward)
  clustering of profiles normalised by their integrated Cn², each cluster represented by its
  average profile and by its medoid, a real member.

Farley et al. (2019, MNRAS 488, 213, Table 2) compare the tomographic error of these sets with the
database's distribution: :func:`comparison_table` builds that table.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.cluster import hierarchy

from tomoscope.analysis._serialize import to_json
from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile


@dataclass
class ComparisonCandidate:
    """A profile to be evaluated by the engine and stored as a comparison set entry.

    ``kind`` is ``"eso35"``, ``"category"``, ``"cluster-mean"`` or ``"cluster-medoid"``; ``info``
    holds JSON-native details (thresholds, member counts, the medoid's row index).
    """

    name: str
    kind: str
    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    info: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return to_json({"name": self.name, "kind": self.kind, "heights_m": self.heights_m,
                        "cn2dh": self.cn2dh, "info": self.info})


# ---------------------------------------------------------------------------------------------
# ESO 35-layer profiles
# ---------------------------------------------------------------------------------------------

def eso35_candidates() -> list[ComparisonCandidate]:
    """The five ESO 35-layer profiles (median, Q1…Q4) as comparison candidates."""
    out = []
    for name in ESO35_NAMES:
        p = reference_profile(name)
        out.append(ComparisonCandidate(name, "eso35", p.heights_m, p.cn2dh,
                                       {"r0_m": float(p.r0_m)}))
    return out


# ---------------------------------------------------------------------------------------------
# Category means
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CategoryThresholds:
    """Membership rules of the good / high / low categories (all = every profile).

    Attributes
    ----------
    good_r0_percentile : a profile is *good* when its r0 is at or above this percentile of the
        database's r0 (default 75: the quarter of the profiles with the weakest integrated
        turbulence).
    high_max_gl_fraction : *high* when the share of Σ J below ``ground_layer_m`` is at most this
        (default 0.5: more than half of the turbulence above the ground layer).
    low_min_gl_fraction : *low* when that share is at least this (default 0.8: the ground layer
        carries four fifths or more).
    ground_layer_m : top of the ground layer in metres (default 1 km, as for ``gl_fraction``).

    With the Paranal statistics of DESIGN.md section 4 (median ground fraction 0.625) the defaults
    give categories of roughly a quarter to a third of the database each.
    """

    good_r0_percentile: float = 75.0
    high_max_gl_fraction: float = 0.5
    low_min_gl_fraction: float = 0.8
    ground_layer_m: float = 1000.0

    def __post_init__(self) -> None:
        if not 0 <= self.good_r0_percentile <= 100:
            raise ValueError("good_r0_percentile: must be within [0, 100]")
        for name in ("high_max_gl_fraction", "low_min_gl_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name}: must be within [0, 1]")
        if not self.ground_layer_m > 0:
            raise ValueError("ground_layer_m: must be > 0")

    def to_dict(self) -> dict[str, Any]:
        return {"good_r0_percentile": self.good_r0_percentile,
                "high_max_gl_fraction": self.high_max_gl_fraction,
                "low_min_gl_fraction": self.low_min_gl_fraction,
                "ground_layer_m": self.ground_layer_m}


def category_masks(
    cn2dh: ArrayLike,
    heights_m: ArrayLike,
    params: pd.DataFrame | None = None,
    thresholds: CategoryThresholds | None = None,
) -> dict[str, NDArray[np.bool_]]:
    """Boolean membership (P,) of each category: keys ``good``, ``high``, ``low``, ``all``.

    ``params`` may supply ``r0_m`` (and ``gl_fraction`` when ``ground_layer_m`` is 1 km) to avoid
    recomputing them; anything missing is computed from the profiles.
    """
    th = thresholds or CategoryThresholds()
    j = np.atleast_2d(np.asarray(cn2dh, dtype=float))
    h = np.asarray(heights_m, dtype=float)
    prof.validate_layers(h, j)
    if params is not None and len(params) != j.shape[0]:
        raise ValueError(f"params: has {len(params)} rows for {j.shape[0]} profiles")
    if params is not None and "r0_m" in params:
        r0 = params["r0_m"].to_numpy(float)
    else:
        r0 = prof.r0_from_cn2dh(j)
    if params is not None and "gl_fraction" in params and th.ground_layer_m == 1000.0:
        gl = params["gl_fraction"].to_numpy(float)
    else:
        gl = prof.ground_fraction(j, h, th.ground_layer_m)
    return {
        "good": r0 >= np.percentile(r0, th.good_r0_percentile),
        "high": gl <= th.high_max_gl_fraction,
        "low": gl >= th.low_min_gl_fraction,
        "all": np.ones(j.shape[0], dtype=bool),
    }


def category_means(
    cn2dh: ArrayLike,
    heights_m: ArrayLike,
    params: pd.DataFrame | None = None,
    thresholds: CategoryThresholds | None = None,
    skip_empty: bool = True,
) -> list[ComparisonCandidate]:
    """Mean profile (J averaged layer by layer, m^(1/3)) of each category good/high/low/all.

    A category without members (possible in a small database) is left out, or, with
    ``skip_empty=False``, raises ``ValueError`` naming its threshold. ``all`` is never empty.
    """
    th = thresholds or CategoryThresholds()
    j = np.atleast_2d(np.asarray(cn2dh, dtype=float))
    h = np.asarray(heights_m, dtype=float)
    masks = category_masks(j, h, params, th)
    rule = {"good": "good_r0_percentile", "high": "high_max_gl_fraction",
            "low": "low_min_gl_fraction", "all": "all"}
    out = []
    for name, mask in masks.items():
        n = int(mask.sum())
        if n == 0 and skip_empty:
            continue
        if n == 0:
            raise ValueError(f"{rule[name]}: category {name!r} has no member profiles")
        mean = j[mask].mean(axis=0)
        out.append(ComparisonCandidate(
            f"category-{name}", "category", h.copy(), mean,
            {"category": name, "n_members": n, "fraction": n / j.shape[0],
             "thresholds": th.to_dict(), "r0_m": float(prof.r0_from_cn2dh(mean))},
        ))
    return out


# ---------------------------------------------------------------------------------------------
# Shape clusters
# ---------------------------------------------------------------------------------------------

LOG_FLOOR = 1e-5
"""Floor added to normalised strengths before the logarithm (bins with zero turbulence occur;
1e-5 of Σ J is below anything a Stereo-SCIDAR bin resolves)."""


def shape_features(cn2dh: ArrayLike, floor: float = LOG_FLOOR) -> NDArray[np.float64]:
    """Log-normalised profiles log10(J / Σ J + floor), shape (P, L): the clustering features.

    Normalising by Σ J removes the integrated strength, so the clusters group profile *shapes*
    (Farley et al. 2018); the logarithm keeps weak high layers from being ignored next to the
    ground layer.
    """
    j = np.atleast_2d(np.asarray(cn2dh, dtype=float))
    return np.asarray(np.log10(j / j.sum(axis=-1, keepdims=True) + floor))


@dataclass
class ClusterResult:
    """Shape clusters: ``labels`` (P,) in 0..n_clusters-1 (clusters ordered by decreasing size),
    ``medoid_index`` (n_clusters,) row of each cluster's medoid, ``sizes`` (n_clusters,),
    ``sample_index`` the rows that entered the linkage (all rows when none were left out), and the
    comparison candidates (for each cluster its mean profile then its medoid)."""

    labels: NDArray[np.int64]
    medoid_index: NDArray[np.int64]
    sizes: NDArray[np.int64]
    sample_index: NDArray[np.int64]
    candidates: list[ComparisonCandidate]

    def to_dict(self) -> dict[str, Any]:
        return to_json({"labels": self.labels, "medoid_index": self.medoid_index,
                        "sizes": self.sizes, "n_sampled": int(self.sample_index.size),
                        "candidates": [c.to_dict() for c in self.candidates]})


def shape_clusters(
    cn2dh: ArrayLike,
    heights_m: ArrayLike,
    n_clusters: int = 18,
    *,
    max_linkage: int = 5000,
    seed: int = 0,
    floor: float = LOG_FLOOR,
    ids: Sequence[str] | None = None,
) -> ClusterResult:
    """Hierarchical shape clusters (Ward linkage on :func:`shape_features`), cut at ``n_clusters``.

    Ward linkage needs the P(P-1)/2 pairwise distances: 460 MB and tens of seconds for the
    10 691 Paranal profiles. Above ``max_linkage`` profiles a seeded random sample of that size
    is clustered and every other profile joins the cluster whose centroid (in feature space) is
    nearest, which is the assignment Ward's criterion itself favours.

    Each cluster is represented by the mean of its members' J (m^(1/3), layer by layer) and by
    its medoid: the member minimising the summed squared feature distance to the other members,
    which is exactly the member nearest to the cluster's feature centroid, since
    Σⱼ ‖xᵢ − xⱼ‖² = n ‖xᵢ − c‖² + Σⱼ ‖xⱼ − c‖².
    """
    j = np.atleast_2d(np.asarray(cn2dh, dtype=float))
    h = np.asarray(heights_m, dtype=float)
    prof.validate_layers(h, j)
    p = j.shape[0]
    if isinstance(n_clusters, bool) or not isinstance(n_clusters, (int, np.integer)):
        raise ValueError(f"n_clusters: must be an integer, got {n_clusters!r}")
    if not 1 <= n_clusters <= p:
        raise ValueError(f"n_clusters: must be within [1, {p}] (the number of profiles)")
    if max_linkage < n_clusters:
        raise ValueError("max_linkage: must be at least n_clusters")
    if ids is not None and len(ids) != p:
        raise ValueError(f"ids: has {len(ids)} entries for {p} profiles")
    x = shape_features(j, floor)
    if p > max_linkage:
        rng = np.random.default_rng(seed)
        sample = np.sort(rng.choice(p, size=max_linkage, replace=False))
    else:
        sample = np.arange(p)
    if sample.size == 1:
        raw = np.zeros(1, dtype=np.int64)
    else:
        z = hierarchy.linkage(x[sample], method="ward")
        raw = hierarchy.fcluster(z, t=n_clusters, criterion="maxclust").astype(np.int64) - 1
    k = int(raw.max()) + 1  # fewer than asked only when profiles are identical
    centroids = np.stack([x[sample][raw == c].mean(axis=0) for c in range(k)])
    if sample.size < p:
        d2 = (
            (x**2).sum(axis=1)[:, None]
            - 2.0 * x @ centroids.T
            + (centroids**2).sum(axis=1)[None, :]
        )
        labels = np.argmin(d2, axis=1)
        labels[sample] = raw  # sampled profiles keep their linkage cluster
    else:
        labels = raw
    # order clusters by decreasing size, ties by first member, for stable names
    sizes = np.bincount(labels, minlength=k)
    first = np.array([np.flatnonzero(labels == c)[0] if sizes[c] else p for c in range(k)])
    order = np.lexsort((first, -sizes))
    remap = np.empty(k, dtype=np.int64)
    remap[order] = np.arange(k)
    labels = remap[labels]
    keep = sizes[order] > 0
    k = int(keep.sum())
    sizes = sizes[order][:k]

    medoids = np.empty(k, dtype=np.int64)
    candidates: list[ComparisonCandidate] = []
    for c in range(k):
        members = np.flatnonzero(labels == c)
        centre = x[members].mean(axis=0)
        medoids[c] = members[np.argmin(((x[members] - centre) ** 2).sum(axis=1))]
        name = f"cluster-{c + 1:02d}"
        base = {"cluster": c + 1, "n_members": int(members.size),
                "fraction": members.size / p}
        mean = j[members].mean(axis=0)
        candidates.append(ComparisonCandidate(
            f"{name}-mean", "cluster-mean", h.copy(), mean,
            {**base, "r0_m": float(prof.r0_from_cn2dh(mean))}))
        med = int(medoids[c])
        info = {**base, "medoid_index": med, "r0_m": float(prof.r0_from_cn2dh(j[med]))}
        if ids is not None:
            info["medoid_id"] = str(ids[med])
        candidates.append(ComparisonCandidate(f"{name}-medoid", "cluster-medoid", h.copy(),
                                              j[med].copy(), info))
    return ClusterResult(labels.astype(np.int64), medoids, sizes.astype(np.int64),
                         sample.astype(np.int64), candidates)


def comparison_candidates(
    cn2dh: ArrayLike,
    heights_m: ArrayLike,
    params: pd.DataFrame | None = None,
    *,
    thresholds: CategoryThresholds | None = None,
    n_clusters: int = 18,
    ids: Sequence[str] | None = None,
    **cluster_options: Any,
) -> list[ComparisonCandidate]:
    """Every comparison set: ESO 35-layer, category means, then cluster means and medoids."""
    clusters = shape_clusters(cn2dh, heights_m, n_clusters, ids=ids, **cluster_options)
    return (eso35_candidates() + category_means(cn2dh, heights_m, params, thresholds)
            + clusters.candidates)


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


def percentile_of(database_nm: NDArray[np.float64], values_nm: ArrayLike) -> NDArray[np.float64]:
    """Percentile (0-100) of each value in a sorted-or-not database column: the mean of the
    strict and non-strict empirical CDFs, so ties count half."""
    d = np.sort(np.asarray(database_nm, float))
    v = np.asarray(values_nm, float)
    lo = np.searchsorted(d, v, side="left")
    hi = np.searchsorted(d, v, side="right")
    return np.asarray(50.0 * (lo + hi) / d.size)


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
    rows = [ComparisonRow("database", "database", e.shape[0], q[0], q[1], q[2],
                          np.array([percentile_of(e[:, i], q[1, i]) for i in range(ast.size)]))]
    groups: dict[str, list[NDArray[np.float64]]] = {}
    for c in comparisons:
        vals = np.asarray(getattr(c.errors, f"{kind}_nm"), float).reshape(-1)
        cols = _match_columns(ast, np.asarray(c.errors.asterisms_arcmin, float).reshape(-1),
                              c.name)
        v = vals[cols]
        pct = np.array([percentile_of(e[:, i], v[i]) for i in range(ast.size)])
        rows.append(ComparisonRow(c.name, c.kind, 1, v, v.copy(), v.copy(), pct))
        groups.setdefault(c.kind, []).append(v)
    for g, vs in groups.items():
        if g == "eso35" or len(vs) < 2:
            continue
        arr = np.stack(vs)
        gq = np.percentile(arr, [25, 50, 75], axis=0)
        pct = np.array([percentile_of(e[:, i], gq[1, i]) for i in range(ast.size)])
        rows.append(ComparisonRow(f"{g} (all {len(vs)})", "group", len(vs), gq[0], gq[1], gq[2],
                                  pct))
    return ComparisonTable(ast, kind, rows)
