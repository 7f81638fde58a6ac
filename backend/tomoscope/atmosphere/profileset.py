"""A set of profiles on one altitude grid with per-profile metadata: what a database is made of."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from tomoscope.atmosphere import profile as prof

META_COLUMNS = ("id", "time", "night", "source")
"""Metadata every profile set carries: string id (unique), ISO-8601 UTC time (may be empty),
night label (e.g. ``2018-04-27``, may be empty) and a source label (file name or generator)."""


@dataclass
class ProfileSet:
    """Many Cn²(h) profiles sharing ``heights_m``.

    Attributes
    ----------
    heights_m : (n_layers,) altitudes in metres, strictly increasing.
    cn2dh : (n_profiles, n_layers) integrated strengths J in m^(1/3).
    meta : DataFrame with the columns of :data:`META_COLUMNS`, one row per profile, same order.
    wind_speed_m_s : optional (n_profiles, n_layers) wind speeds (NaN where unknown).
    """

    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    meta: pd.DataFrame
    wind_speed_m_s: NDArray[np.float64] | None = field(default=None)
    _id_index: tuple[pd.DataFrame, NDArray[np.str_], dict[str, int]] | None = field(
        default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.heights_m = np.asarray(self.heights_m, dtype=float)
        self.cn2dh = np.atleast_2d(np.asarray(self.cn2dh, dtype=float))
        prof.validate_layers(self.heights_m, self.cn2dh)
        missing = [c for c in META_COLUMNS if c not in self.meta.columns]
        if missing:
            raise ValueError(f"meta: missing columns {missing}")
        if len(self.meta) != self.cn2dh.shape[0]:
            raise ValueError("meta: needs one row per profile")
        self.meta = self.meta.reset_index(drop=True)
        self.meta["id"] = self.meta["id"].astype(str)
        if self.meta["id"].duplicated().any():
            dup = self.meta["id"][self.meta["id"].duplicated()].iloc[0]
            raise ValueError(f"id: duplicate profile id {dup!r}")
        if self.wind_speed_m_s is not None:
            self.wind_speed_m_s = np.asarray(self.wind_speed_m_s, dtype=float)
            if self.wind_speed_m_s.shape != self.cn2dh.shape:
                raise ValueError("wind_speed_m_s: must have the shape of cn2dh")

    def __len__(self) -> int:
        return int(self.cn2dh.shape[0])

    def _ids(self) -> tuple[pd.DataFrame, NDArray[np.str_], dict[str, int]]:
        # The ids as an array and as a row lookup, made once per metadata table (a new table
        # assigned to ``meta`` makes them again) rather than converted on every access.
        cached = self._id_index
        if cached is None or cached[0] is not self.meta:
            ids = self.meta["id"].to_numpy(dtype=str)
            ids.flags.writeable = False
            cached = (self.meta, ids, {v: i for i, v in enumerate(ids.tolist())})
            self._id_index = cached
        return cached

    @property
    def ids(self) -> NDArray[np.str_]:
        """Profile ids in order (read-only)."""
        return self._ids()[1]

    def row_of(self, profile_id: str) -> int:
        """Row of a profile id (ids are unique); ``KeyError`` when it is not in the set."""
        return self._ids()[2][str(profile_id)]

    def subset(self, index: NDArray[np.intp] | slice) -> ProfileSet:
        idx = np.arange(len(self))[index]
        return ProfileSet(
            self.heights_m,
            self.cn2dh[idx],
            self.meta.iloc[idx].reset_index(drop=True),
            None if self.wind_speed_m_s is None else self.wind_speed_m_s[idx],
        )

    def parameters(self) -> pd.DataFrame:
        """Integrated parameters per profile (500 nm, zenith).

        Columns: ``r0_m``, ``seeing_arcsec``, ``theta0_arcsec``, ``heff_m``, ``gl_fraction``
        (share below 1 km) and ``tau0_ms`` (NaN without winds).
        """
        j, h = self.cn2dh, self.heights_m
        r0 = prof.r0_from_cn2dh(j)
        out = pd.DataFrame(
            {
                "r0_m": r0,
                "seeing_arcsec": prof.seeing_arcsec(r0),
                "theta0_arcsec": prof.theta0_arcsec(j, h),
                "heff_m": prof.mean_height_m(j, h),
                "gl_fraction": prof.ground_fraction(j, h),
            }
        )
        if self.wind_speed_m_s is not None and np.isfinite(self.wind_speed_m_s).all():
            out["tau0_ms"] = prof.tau0_s(j, self.wind_speed_m_s) * 1e3
        else:
            out["tau0_ms"] = np.nan
        return out
