"""Reference profiles shipped with tomoscope: the ESO 35-layer median and seeing quartiles.

Numbers from Sarazin et al. 2013, ESO-258292 (see ``data/eso35.json`` for where each was read).
"""

from __future__ import annotations

import json
from functools import lru_cache

import numpy as np

from tomoscope.atmosphere.profile import Profile, cn2dh_from_fractions
from tomoscope.paths import data_dir

ESO35_NAMES = ("eso35-median", "eso35-q1", "eso35-q2", "eso35-q3", "eso35-q4")
_KEYS = {
    "eso35-median": "median",
    "eso35-q1": "Q1",
    "eso35-q2": "Q2",
    "eso35-q3": "Q3",
    "eso35-q4": "Q4",
}


@lru_cache(maxsize=1)
def _eso35() -> dict:
    with open(data_dir() / "eso35.json", encoding="utf-8") as fh:
        return json.load(fh)


def reference_profile(name: str) -> Profile:
    """ESO 35-layer profile by name: one of ``eso35-median``, ``eso35-q1`` … ``eso35-q4``.

    Layer strengths are the published fractions scaled to the published r0 (500 nm, zenith);
    wind speeds are attached.
    """
    key = _KEYS.get(name.lower())
    if key is None:
        raise KeyError(f"unknown reference profile {name!r}; known: {', '.join(ESO35_NAMES)}")
    src = _eso35()
    entry = src["profiles"][key]
    heights = np.asarray(src["heights_m"], dtype=float)
    cn2dh = cn2dh_from_fractions(np.asarray(entry["fractions_percent"]), entry["r0_m"])
    return Profile(heights, cn2dh, np.asarray(entry["wind_speed_m_s"], dtype=float))


def reference_outer_scale_m() -> float:
    """Outer scale that goes with the ESO 35-layer profiles (25 m)."""
    return float(_eso35()["outer_scale_m"])
