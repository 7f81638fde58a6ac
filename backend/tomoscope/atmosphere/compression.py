"""Equivalent-layer compression of Cn²(h) profiles (Fusco et al. 1999, JOSA A 16, 1277).

The altitude range is cut into slabs; each slab becomes one layer carrying the slab's summed
strength Σ J at the altitude (Σ J h^(5/3) / Σ J)^(3/5). Both sums are preserved slab by slab, so
the profile's Σ J (hence r0) and Σ J h^(5/3) (hence θ0 and h̄) are preserved exactly, and no
turbulence is ever dropped: every input layer lands in exactly one slab. This is the compression
TipTop/P3 applies before its tomographic reconstruction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.atmosphere import profile as prof

METHODS = ("equal-height", "equal-turbulence")


@dataclass
class CompressedProfiles:
    """Profiles compressed to ``n_layers`` equivalent layers, shape (P, n_layers) each.

    Attributes
    ----------
    heights_m : altitude of each equivalent layer in metres; NaN for an empty slab.
    cn2dh : strength J of each equivalent layer in m^(1/3); 0 for an empty slab.
    edges_m : slab edges (n_layers + 1,) for ``equal-height`` (shared by all profiles), or
        ``None`` for ``equal-turbulence`` (edges differ per profile).
    method : how the slabs were chosen.

    Empty slabs (no turbulence in them) are kept as placeholders so every profile has the same
    number of columns; :meth:`layers` returns one profile's non-empty layers.
    """

    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    edges_m: NDArray[np.float64] | None
    method: str

    @property
    def n_layers(self) -> int:
        return int(self.cn2dh.shape[-1])

    @property
    def n_nonempty(self) -> NDArray[np.int64]:
        """Number of slabs carrying turbulence, per profile."""
        return np.asarray((self.cn2dh > 0).sum(axis=-1), dtype=np.int64)

    def layers(self, index: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(heights_m, cn2dh) of profile ``index``'s non-empty equivalent layers, ascending."""
        j = self.cn2dh[index]
        keep = j > 0
        return self.heights_m[index][keep], j[keep]


def equivalent_layers(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    n_layers: int,
    method: str = "equal-height",
    edges_m: ArrayLike | None = None,
) -> CompressedProfiles:
    """Compress profiles on a shared altitude grid to ``n_layers`` equivalent layers.

    Parameters
    ----------
    heights_m : (L,) altitudes in metres, strictly increasing.
    cn2dh : (..., L) strengths J in m^(1/3); any leading shape (one or many profiles).
    n_layers : number of equivalent layers N ≥ 1.
    method : ``"equal-height"``: N slabs of equal thickness from the lowest to the highest input
        altitude (a layer on an inner edge belongs to the slab above it), shared by all profiles;
        ``"equal-turbulence"``: per profile, slabs holding about Σ J / N each: a layer goes to slab
        ⌊N · (J below it + J/2) / Σ J⌋, so a layer is never split and a strong ground layer may
        leave slabs above it empty.
    edges_m : explicit slab edges (N + 1,) in metres, increasing, spanning all input altitudes;
        overrides ``method`` and ``n_layers``.

    Returns
    -------
    CompressedProfiles
        With arrays of shape ``cn2dh.shape[:-1] + (N,)``; within a profile the non-empty layers
        are in increasing altitude.

    Notes
    -----
    Fusco, Conan, Michau, Mugnier & Rousset (1999, JOSA A 16, 1277) define the equivalent layer
    of a slab by matching its Σ J and Σ J h^(5/3): the two moments that r0 and θ0 depend on.
    """
    h = np.asarray(heights_m, dtype=float)
    j = np.asarray(cn2dh, dtype=float)
    prof.validate_layers(h, np.atleast_1d(j))
    lead = j.shape[:-1]
    j2 = j.reshape(-1, h.size)
    moment = j2 * h ** (5.0 / 3.0)
    if edges_m is not None:
        edges = np.asarray(edges_m, dtype=float)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
            raise ValueError("edges_m: must be at least two strictly increasing altitudes")
        if edges[0] > h[0] or edges[-1] < h[-1]:
            raise ValueError(
                f"edges_m: [{edges[0]:g}, {edges[-1]:g}] m does not span the input altitudes "
                f"[{h[0]:g}, {h[-1]:g}] m"
            )
        method = "edges"
        n_layers = edges.size - 1
    else:
        if isinstance(n_layers, bool) or not isinstance(n_layers, (int, np.integer)):
            raise ValueError(f"n_layers: must be an integer, got {n_layers!r}")
        if n_layers < 1:
            raise ValueError(f"n_layers: must be >= 1, got {n_layers}")
        if method not in METHODS:
            raise ValueError(f"method: must be one of {', '.join(METHODS)}, got {method!r}")
        edges = np.linspace(h[0], h[-1], n_layers + 1)
    n = int(n_layers)

    if method in ("equal-height", "edges"):
        # inner edges only: the last slab is closed on the top so the highest layer belongs to it
        slab = np.clip(np.searchsorted(edges[1:-1], h, side="right"), 0, n - 1)
        onehot = np.zeros((h.size, n))
        onehot[np.arange(h.size), slab] = 1.0
        jsum: NDArray[np.float64] = j2 @ onehot
        msum: NDArray[np.float64] = moment @ onehot
        out_edges: NDArray[np.float64] | None = edges
    else:
        total = j2.sum(axis=-1, keepdims=True)
        centre = (np.cumsum(j2, axis=-1) - 0.5 * j2) / total
        slab2 = np.clip(np.floor(n * centre).astype(np.int64), 0, n - 1)
        flat = (np.arange(j2.shape[0])[:, None] * n + slab2).ravel()
        size = j2.shape[0] * n
        jsum = np.bincount(flat, weights=j2.ravel(), minlength=size).astype(float).reshape(-1, n)
        msum = np.bincount(flat, weights=moment.ravel(), minlength=size).astype(float)
        msum = msum.reshape(-1, n)
        out_edges = None
    full = jsum > 0
    alt = np.full_like(jsum, np.nan)
    alt[full] = (msum[full] / jsum[full]) ** (3.0 / 5.0)
    # a slab holding only zero-strength layers is empty: no stray positive zeros are created
    jsum = np.where(full, jsum, 0.0)
    return CompressedProfiles(alt.reshape(*lead, n), jsum.reshape(*lead, n), out_edges, method)
