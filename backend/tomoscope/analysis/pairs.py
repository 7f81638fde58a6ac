"""Pairs of profiles with nearly equal r0 and θ0 but very different tomographic error
(Farley et al. 2019, §4.3, Fig. 9): the integrated parameters do not determine the error.

Tolerances are relative: profiles i and j are *similar* when
|ln r0_i − ln r0_j| ≤ ln(1 + r0_rtol) and likewise for θ0. In the coordinates
(ln r0 / ln(1 + r0_rtol), ln θ0 / ln(1 + θ0_rtol)) that is a Chebyshev distance ≤ 1, which a
KD-tree finds without forming the P² pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from tomoscope.serialize import to_json

MAX_CANDIDATE_PAIRS = 20_000_000
"""Refuse tolerances so loose that the similar pairs would not fit comfortably in memory."""


@dataclass
class Pairs:
    """Similar-parameter pairs ranked by error difference, largest first.

    ``i``, ``j`` (n,) are row indices with ``errors[i] ≥ errors[j]``; ``delta_nm`` the difference;
    ``n_similar`` the number of similar pairs found before ranking.
    """

    r0_rtol: float
    theta0_rtol: float
    i: NDArray[np.int64]
    j: NDArray[np.int64]
    ids_i: list[str] | None
    ids_j: list[str] | None
    error_i_nm: NDArray[np.float64]
    error_j_nm: NDArray[np.float64]
    delta_nm: NDArray[np.float64]
    r0_i_m: NDArray[np.float64]
    r0_j_m: NDArray[np.float64]
    theta0_i_arcsec: NDArray[np.float64]
    theta0_j_arcsec: NDArray[np.float64]
    n_similar: int

    def to_dict(self) -> dict[str, Any]:
        return to_json(self.__dict__)


def _largest_first(d: NDArray[np.float64], head: int) -> NDArray[np.int64]:
    """The first ``head`` (or more, with ties) indices of ``np.argsort(-d, kind="stable")``, in
    that order, without sorting all of ``d``."""
    if head >= d.size:
        return np.argsort(-d, kind="stable")
    cut = -np.partition(-d, head - 1)[head - 1]  # the head-th largest difference
    idx = np.flatnonzero(d >= cut)
    return idx[np.lexsort((idx, -d[idx]))]


def similar_pairs(
    r0_m: ArrayLike,
    theta0_arcsec: ArrayLike,
    errors_nm: ArrayLike,
    r0_rtol: float = 0.02,
    theta0_rtol: float = 0.02,
    n_pairs: int = 20,
    distinct: bool = True,
    ids: Sequence[str] | None = None,
) -> Pairs:
    """Pairs with r0 and θ0 within relative tolerances and the largest error difference.

    Parameters
    ----------
    r0_m, theta0_arcsec, errors_nm : (P,) per-profile values (errors in nm at one asterism).
    r0_rtol, theta0_rtol : relative tolerances (default 2 %).
    n_pairs : how many pairs to return.
    distinct : each profile appears in at most one returned pair (greedy, largest difference
        first), so the answer is not n variations on one outlier.
    ids : optional profile ids.
    """
    r0 = np.asarray(r0_m, dtype=float).ravel()
    th = np.asarray(theta0_arcsec, dtype=float).ravel()
    e = np.asarray(errors_nm, dtype=float).ravel()
    p = e.size
    for name, v in (("r0_m", r0), ("theta0_arcsec", th)):
        if v.size != p:
            raise ValueError(f"{name}: has {v.size} values for {p} errors")
        if not np.all(np.isfinite(v) & (v > 0)):
            raise ValueError(f"{name}: must be finite and > 0")
    if not np.all(np.isfinite(e)):
        raise ValueError("errors_nm: contains NaN or infinite values")
    for name, tol in (("r0_rtol", r0_rtol), ("theta0_rtol", theta0_rtol)):
        if not tol > 0:
            raise ValueError(f"{name}: must be > 0, got {tol}")
    if ids is not None and len(ids) != p:
        raise ValueError(f"ids: has {len(ids)} entries for {p} profiles")
    pts = np.stack([np.log(r0) / np.log1p(r0_rtol), np.log(th) / np.log1p(theta0_rtol)], axis=1)
    tree = cKDTree(pts)
    # estimate the pair count before materialising it
    n_est = int(tree.count_neighbors(tree, 1.0, p=np.inf)) - p
    if n_est // 2 > MAX_CANDIDATE_PAIRS:
        raise ValueError(f"r0_rtol: tolerances too loose ({n_est // 2} similar pairs); tighten "
                         "r0_rtol or theta0_rtol")
    cand = tree.query_pairs(1.0, p=np.inf, output_type="ndarray").astype(np.int64, copy=False)
    if cand.size == 0:
        cand = np.empty((0, 2), dtype=np.int64)
    d = np.abs(e[cand[:, 0]] - e[cand[:, 1]])
    # the greedy choice goes through the pairs largest difference first (ties by candidate
    # order) and stops after n_pairs: only the head of that order is sorted, a larger one if
    # the greedy choice runs past it (10^5 profiles give millions of similar pairs)
    head = min(d.size, max(1024, 64 * n_pairs))
    while True:
        order = _largest_first(d, head)
        chosen: list[int] = []
        used = np.zeros(p, dtype=bool)
        for q in order:
            a, b = cand[q]
            if distinct and (used[a] or used[b]):
                continue
            chosen.append(int(q))
            used[a] = used[b] = True
            if len(chosen) >= n_pairs:
                break
        if len(chosen) >= n_pairs or order.size == d.size:
            break
        head = min(d.size, 8 * head)
    sel = cand[np.asarray(chosen, dtype=np.int64)] if chosen else np.empty((0, 2), np.int64)
    hi_first = e[sel[:, 0]] >= e[sel[:, 1]]
    i = np.where(hi_first, sel[:, 0], sel[:, 1])
    j = np.where(hi_first, sel[:, 1], sel[:, 0])
    return Pairs(
        float(r0_rtol), float(theta0_rtol), i, j,
        None if ids is None else [str(ids[k]) for k in i],
        None if ids is None else [str(ids[k]) for k in j],
        e[i], e[j], e[i] - e[j], r0[i], r0[j], th[i], th[j], int(cand.shape[0]),
    )
