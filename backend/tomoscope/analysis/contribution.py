"""Which altitudes cost a profile its tomographic error.

**Layer groups.** The error of one profile is evaluated with each altitude group removed and with
that group alone. The *cost* of a group is σ²(full) − σ²(without the group), in nm²: the error
variance that group's turbulence adds, given the rest (the reconstructor's prior follows the
profile, so it is the error the system would have if that turbulence were not there). Costs do
not add up to σ²(full) in general: tomography couples the layers (two layers each reconstructed
perfectly alone are not reconstructed perfectly together).

Limits exact without noise (docs/design.md#exact-limits): a single layer has no tomographic
error, so a group holding all the turbulence but one layer leaves zero error when removed, and a
profile with nothing left has zero error (it is not evaluated).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tomoscope.analysis._engine import Evaluator
from tomoscope.serialize import to_json

DEFAULT_GROUPS_M: tuple[tuple[float, float], ...] = (
    (0.0, 1000.0), (1000.0, 4000.0), (4000.0, 8000.0), (8000.0, 14000.0), (14000.0, np.inf),
)
"""Altitude groups [lo, hi) in m: the ground layer (< 1 km, the ground fraction's limit), then
the free atmosphere in four bands after the generator's layer windows (docs/generator.md)."""


def _label(lo: float, hi: float) -> str:
    if not np.isfinite(hi):
        return f"≥ {lo / 1000:g} km"
    return f"{lo / 1000:g}–{hi / 1000:g} km"


@dataclass
class LayerGroupCosts:
    """Errors of one profile with each altitude group removed and alone (nm, per asterism)."""

    asterisms_arcmin: NDArray[np.float64]
    groups_m: list[tuple[float, float]]
    labels: list[str]
    cn2_share: NDArray[np.float64]
    full_nm: NDArray[np.float64]
    without_nm: NDArray[np.float64]
    alone_nm: NDArray[np.float64]

    @property
    def cost_nm2(self) -> NDArray[np.float64]:
        """σ²(full) − σ²(without group), (G, A) in nm²."""
        return np.asarray(self.full_nm[None, :] ** 2 - self.without_nm**2)

    def to_dict(self) -> dict[str, Any]:
        return to_json({
            "asterisms_arcmin": self.asterisms_arcmin,
            "full_nm": self.full_nm,
            "groups": [
                {"label": self.labels[g], "lo_m": self.groups_m[g][0],
                 "hi_m": self.groups_m[g][1] if np.isfinite(self.groups_m[g][1]) else None,
                 "cn2_share": self.cn2_share[g], "without_nm": self.without_nm[g],
                 "alone_nm": self.alone_nm[g], "cost_nm2": self.cost_nm2[g]}
                for g in range(len(self.labels))
            ],
        })


def layer_group_costs(
    heights_m: ArrayLike,
    cn2dh: ArrayLike,
    asterisms_arcmin: ArrayLike,
    evaluate: Evaluator,
    groups_m: tuple[tuple[float, float], ...] = DEFAULT_GROUPS_M,
) -> LayerGroupCosts:
    """The full profile, each group removed and each group alone, in one engine call.

    Variants with no turbulence left have zero error and are not evaluated; groups holding no
    turbulence are left out of the answer.
    """
    h = np.asarray(heights_m, dtype=float).ravel()
    j = np.asarray(cn2dh, dtype=float).ravel()
    t = np.asarray(asterisms_arcmin, dtype=float).ravel()
    if h.size != j.size:
        raise ValueError(f"cn2dh: {j.size} values for {h.size} heights")
    if not np.all(np.isfinite(j)) or np.any(j < 0) or not np.any(j > 0):
        raise ValueError("cn2dh: must be finite, >= 0 and not all zero")
    total = float(j.sum())
    kept: list[tuple[float, float]] = []
    masks = []
    for lo, hi in groups_m:
        m = (h >= lo) & (h < hi)
        if np.any(j[m] > 0):
            kept.append((float(lo), float(hi)))
            masks.append(m)
    variants = [j]
    for m in masks:
        variants.append(np.where(m, 0.0, j))
        variants.append(np.where(m, j, 0.0))
    stack = np.stack(variants)
    live = stack.sum(axis=1) > 0
    out = np.zeros((stack.shape[0], t.size))
    if np.any(live):
        out[live] = np.asarray(evaluate(h, stack[live], t), dtype=float).reshape(-1, t.size)
    g = len(masks)
    return LayerGroupCosts(
        asterisms_arcmin=t,
        groups_m=kept,
        labels=[_label(lo, hi) for lo, hi in kept],
        cn2_share=np.array([float(j[m].sum()) / total for m in masks]),
        full_nm=out[0],
        without_nm=out[1::2][:g],
        alone_nm=out[2::2][:g],
    )
