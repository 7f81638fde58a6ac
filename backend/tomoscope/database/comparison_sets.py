"""Comparison profile sets of a database (docs/database.md): what a build evaluates beside the
profiles and stores with them.

- the ESO 35-layer median and seeing-quartile profiles (Sarazin et al. 2013, ESO-258292);
- category means of the database in the style of Sarazin et al. (2017): *good* (weak
  integrated turbulence), *high* (dominated by turbulence above the ground layer), *low*
  (dominated by the ground layer) and *all*; the thresholds are not published, so they are
  parameters here (:class:`CategoryThresholds`);
- shape clusters in the style of Farley et al. (2018, MNRAS 481, 4030): hierarchical (Ward)
  clustering of profiles normalised by their integrated Cn², each cluster represented by its
  average profile and by its medoid, a real member.

:mod:`tomoscope.analysis.comparison` places them on the distributions (Table 2 of Farley et al.
2019).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.cluster import hierarchy

from tomoscope.atmosphere import profile as prof
from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
from tomoscope.serialize import to_json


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

    With TipTop's Paranal statistics (median ground fraction 0.625, docs/generator.md) the defaults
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
    out = np.empty(j.shape)
    for a in range(0, j.shape[0], _ROWS):  # row by row: temporaries of _ROWS profiles
        b = a + _ROWS
        out[a:b] = np.log10(j[a:b] / j[a:b].sum(axis=-1, keepdims=True) + floor)
    return out


_ROWS = 65_536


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
        labels = np.empty(p, dtype=np.intp)
        c2 = (centroids**2).sum(axis=1)[None, :]
        for a in range(0, p, _ROWS):
            xa = x[a:a + _ROWS]
            labels[a:a + _ROWS] = np.argmin((xa**2).sum(axis=1)[:, None]
                                            - 2.0 * xa @ centroids.T + c2, axis=1)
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
