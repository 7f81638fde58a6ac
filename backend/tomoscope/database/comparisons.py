"""The comparison profiles of a build: the candidate sets evaluated with the database's engine,
system and asterisms (docs/database.md#comparison-profiles)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.atmosphere.profileset import ProfileSet
from tomoscope.atmosphere.reference import ESO35_NAMES, reference_profile
from tomoscope.database import comparison_sets as sets
from tomoscope.database.comparison_sets import ComparisonCandidate
from tomoscope.database.executors import RESULT_KINDS as _RESULT_KINDS
from tomoscope.database.executors import evaluate_chunk
from tomoscope.database.model import ComparisonProfile, ErrorTable
from tomoscope.fourier.system import SystemConfig

LogCallback = Callable[[str], None]


# ---------------------------------------------------------------------------------------------
# comparison profiles
# ---------------------------------------------------------------------------------------------
@dataclass
class _Candidate:
    name: str
    kind: str
    heights_m: NDArray[np.float64]
    cn2dh: NDArray[np.float64]
    info: dict[str, Any]


def eso35_profiles() -> list[_Candidate]:
    """The ESO 35-layer median and seeing quartiles Q1-Q4 (Sarazin et al. 2013, ESO-258292)."""
    out = []
    for name in ESO35_NAMES:
        p = reference_profile(name)
        out.append(_Candidate(name, "eso35", np.asarray(p.heights_m, dtype=float),
                              np.asarray(p.cn2dh, dtype=float), {"source": "ESO-258292"}))
    return out


def database_comparison_sets(profiles: ProfileSet, parameters: Any,
                             log: LogCallback | None = None) -> list[ComparisonCandidate]:
    """Category means and shape clusters (:mod:`tomoscope.database.comparison_sets`).

    A set the data cannot support (an empty category in a small database) is skipped with a
    message.
    """
    say = log or (lambda _msg: None)
    out: list[ComparisonCandidate] = []
    j, h = profiles.cn2dh, profiles.heights_m
    try:
        out.extend(sets.category_means(j, h, parameters))
    except ValueError as exc:
        say(f"category means skipped: {exc}")
    try:
        res = sets.shape_clusters(j, h, min(18, len(profiles)), ids=profiles.ids.tolist())
    except ValueError as exc:
        say(f"shape clusters skipped: {exc}")
    else:
        out.extend(res.candidates)
    return out


def comparison_profiles(
    profiles: ProfileSet,
    parameters: Any,
    system: SystemConfig,
    asterisms_arcmin: NDArray[np.float64],
    *,
    rtol: float | None = None,
    log: LogCallback | None = None,
) -> list[ComparisonProfile]:
    """Evaluate every comparison profile with the same engine, system and asterisms.

    The ESO 35-layer profiles and the database's own sets, through :func:`evaluate_comparisons`:
    the database's sets share its altitude grid and go through the engine in one call; the ESO
    35-layer profiles, on their own grid, in another.
    """
    cands: list[Any] = [*eso35_profiles(), *database_comparison_sets(profiles, parameters, log)]
    return evaluate_comparisons(cands, system, asterisms_arcmin, rtol)


def evaluate_comparisons(candidates: Sequence[Any], system: SystemConfig,
                         asterisms_arcmin: NDArray[np.float64], rtol: float | None = None
                         ) -> list[ComparisonProfile]:
    """``candidates`` (anything with ``name``, ``kind``, ``heights_m``, ``cn2dh``, ``info``: the
    candidate sets, or the comparison profiles of another database) evaluated for ``system``.

    Candidates sharing an altitude grid go through the engine in one call.
    """
    groups: dict[bytes, list[int]] = {}
    for i, c in enumerate(candidates):
        key = np.ascontiguousarray(c.heights_m, dtype=np.float64).tobytes()
        groups.setdefault(key, []).append(i)
    evaluated: dict[int, ErrorTable] = {}
    for idx in groups.values():
        h = np.asarray(candidates[idx[0]].heights_m, dtype=np.float64)
        j = np.stack([np.asarray(candidates[i].cn2dh, dtype=np.float64).reshape(-1)
                      for i in idx])
        r = evaluate_chunk(h, j, system.to_dict(), asterisms_arcmin, rtol)
        for row, i in enumerate(idx):
            evaluated[i] = ErrorTable(asterisms_arcmin.copy(),
                                      *(r[k][row:row + 1] for k in _RESULT_KINDS))
    return [ComparisonProfile(name=str(c.name), kind=str(c.kind),
                              heights_m=np.asarray(c.heights_m, dtype=np.float64),
                              cn2dh=np.asarray(c.cn2dh, dtype=np.float64).reshape(-1),
                              errors=evaluated[i], info=dict(c.info or {}))
            for i, c in enumerate(candidates)]
