"""The in-memory error database: profiles, their integrated parameters and tomographic errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.fourier.system import SystemConfig

SCHEMA_VERSION = 1


@dataclass
class ErrorTable:
    """Tomographic errors of many profiles at several asterism diameters (nm at λ).

    ``total_nm``, ``tomography_nm`` and ``noise_nm`` have shape (n_profiles, n_asterisms);
    ``total² = tomography² + noise²`` (the noise piston-filtered, docs/design.md#the-formula).
    ``rel_error_estimate`` (same shape, optional) is the engine's estimate of its own relative
    quadrature error on ``total_nm``.
    """

    asterisms_arcmin: NDArray[np.float64]
    total_nm: NDArray[np.float64]
    tomography_nm: NDArray[np.float64]
    noise_nm: NDArray[np.float64]
    rel_error_estimate: NDArray[np.float64] | None = None

    def column(self, asterism_arcmin: float, kind: str = "total") -> NDArray[np.float64]:
        """Errors at one asterism diameter; ``kind`` is total, tomography or noise."""
        return self.of_kind(kind)[:, asterism_index(self.asterisms_arcmin, asterism_arcmin)]

    def of_kind(self, kind: str) -> NDArray[np.float64]:
        """The errors (P, A) of one kind: ``total`` (with noise), ``tomography`` or ``noise``."""
        if kind == "total":
            return self.total_nm
        if kind == "tomography":
            return self.tomography_nm
        if kind == "noise":
            return self.noise_nm
        raise ValueError(f"kind: {kind!r} is not total, tomography or noise")


@dataclass
class ComparisonProfile:
    """A reference profile placed on every distribution (ESO 35-layer, category mean, cluster)."""

    name: str
    kind: str  # "eso35", "category", "cluster-mean", "cluster-medoid"
    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    errors: ErrorTable  # one row
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class ErrorDatabase:
    """Profiles + parameters + error table + the system and versions they were computed with."""

    profiles: ProfileSet
    parameters: pd.DataFrame  # ProfileSet.parameters() columns, one row per profile
    errors: ErrorTable
    system: SystemConfig
    engine_version: str
    schema_version: int = SCHEMA_VERSION
    comparisons: list[ComparisonProfile] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.profiles)

    @property
    def asterisms_arcmin(self) -> NDArray[np.float64]:
        return self.errors.asterisms_arcmin

    def index_of(self, profile_id: str) -> int:
        """Row of a profile id; ``KeyError`` naming the id when it is not in the database."""
        try:
            return self.profiles.row_of(profile_id)
        except KeyError:
            raise KeyError(f"unknown profile id {profile_id!r}") from None


def asterism_index(asterisms_arcmin: NDArray[np.float64], value: float) -> int:
    """Index of an asterism diameter in a table; ``KeyError`` listing the built ones otherwise."""
    hits = np.flatnonzero(np.isclose(asterisms_arcmin, value, rtol=0, atol=1e-9))
    if hits.size == 0:
        built = ", ".join(f"{a:g}" for a in asterisms_arcmin)
        raise KeyError(f"asterism {value:g} arcmin not in this database (built: {built})")
    return int(hits[0])
