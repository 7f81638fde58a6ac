"""The distinct χ-table samples a quadrature node needs: the slot vectors of an asterism.

Every entry of the guide stars' covariance at a node f is a sample χ(f·v) for a vector v that
is a star's direction, or the difference (or, for a centrosymmetric asterism, the sum) of two;
:func:`slots` finds the distinct ones once per asterism, and :func:`table_reach` how far along
u they take the table.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.fourier.system import SystemConfig


def is_centrosymmetric(system: SystemConfig) -> bool:
    return system.n_lgs % 2 == 0


def slots(
    system: SystemConfig, asterism_arcmin: float, general: bool = False
) -> dict[str, NDArray[Any]]:
    """Direction vectors v_s with u = f·v_s of the distinct table samples a node needs.

    Slots refer to a vector or to its opposite (χ(−u) = χ(u)*): a negative slot number −(s + 1)
    means the conjugate of slot s. For the hexagon the 12 entries of the real 6 × 6 system need
    only 9 distinct samples (α_k + α_k' and α_k − α_k' are often ± another star's direction).
    """
    alpha = system.guide_star_directions(asterism_arcmin)
    K = alpha.shape[0]
    scale = max(float(np.abs(alpha).max()), 1e-300)
    vecs: list[NDArray[np.float64]] = []

    def slot(v: NDArray[np.float64]) -> int:
        for s, w in enumerate(vecs):
            if np.allclose(v, w, rtol=0, atol=1e-12 * scale):
                return s
            if np.allclose(v, -w, rtol=0, atol=1e-12 * scale):
                return -(s + 1)
        vecs.append(v)
        return len(vecs) - 1

    if is_centrosymmetric(system) and not general:
        m = K // 2
        sx = np.array([slot(alpha[k]) for k in range(m)], dtype=np.int64)
        sb = np.zeros((m, m), dtype=np.int64)
        sc = np.zeros((m, m), dtype=np.int64)
        for k in range(m):
            for kk in range(k, m):
                if kk > k:
                    sb[k, kk] = slot(alpha[k] - alpha[kk])
                sc[k, kk] = slot(alpha[k] + alpha[kk])
        return {"vecs": np.array(vecs), "x": sx, "b": sb, "c": sc}
    sx = np.array([slot(alpha[k]) for k in range(K)], dtype=np.int64)
    sd = np.zeros((K, K), dtype=np.int64)
    for k in range(K):
        for kk in range(k + 1, K):
            sd[k, kk] = slot(alpha[k] - alpha[kk])
    return {"vecs": np.array(vecs), "x": sx, "d": sd}


def table_reach(system: SystemConfig, asterism_max_arcmin: float, general: bool) -> float:
    """max(|vx| + |vy|) over the slot vectors v of the widest asterism (rad): u = f·v reaches at
    most fc times it on the controlled square |fx|, |fy| ≤ fc. For three stars it is 0.84 of
    √2 Θ, the bound the table was made to before (their differences are 0.87 Θ long, and none
    lies on a diagonal of the square), for the hexagon 0.97."""
    return asterism_max_arcmin * reach_per_arcmin(system.n_lgs, general)


@lru_cache(maxsize=64)
def reach_per_arcmin(n_lgs: int, general: bool) -> float:
    # the slot vectors scale with Θ and depend only on the number of stars; the largest
    # |vx| + |vy| over every candidate equals that over the distinct ones found by slots() (the
    # same floats, for each of 1-24 stars), made at once rather than pair by pair
    vecs = candidate_vectors(n_lgs, 1.0, general)
    return float(np.abs(vecs).sum(axis=1).max()) if len(vecs) else 0.0


def candidate_vectors(n_lgs: int, asterism_arcmin: float, general: bool) -> NDArray[np.float64]:
    """Every vector :func:`slots` looks at, repeats and opposites included: the stars'
    directions (of the first half, for a centrosymmetric asterism) and their pair differences
    (and sums)."""
    system = SystemConfig(n_lgs=n_lgs)
    alpha = system.guide_star_directions(asterism_arcmin)
    k = alpha.shape[0]
    if is_centrosymmetric(system) and not general:
        m = k // 2
        i, j = np.triu_indices(m, 1)
        ii, jj = np.triu_indices(m, 0)
        return np.concatenate([alpha[:m], alpha[i] - alpha[j], alpha[ii] + alpha[jj]])
    i, j = np.triu_indices(k, 1)
    return np.concatenate([alpha, alpha[i] - alpha[j]])
