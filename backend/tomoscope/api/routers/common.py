"""Conversions from the in-memory database to response models, shared by the routers."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tomoscope.api.deps import unprocessable
from tomoscope.api.models import ErrorAt, ProfileParameters
from tomoscope.api.registry import DatabaseEntry
from tomoscope.atmosphere import profile as prof
from tomoscope.database.model import ErrorTable

PARAMETER_COLUMNS = ("r0_m", "seeing_arcsec", "theta0_arcsec", "heff_m", "gl_fraction", "tau0_ms")


def num(x: Any) -> float | None:
    """A float for JSON, ``None`` for NaN/inf (JSON has neither)."""
    v = float(x)
    return v if math.isfinite(v) else None


def profile_row(entry: DatabaseEntry, profile: str, loc: list[Any]) -> int:
    """The row of profile ``profile`` in the entry's database; 422 at ``loc`` if unknown."""
    try:
        return int(entry.db.index_of(profile))
    except KeyError:
        raise unprocessable(loc, f"unknown profile id {profile!r} in database {entry.id!r}"
                            ) from None


def row_parameters(entry: DatabaseEntry, i: int) -> ProfileParameters:
    p = entry.parameters
    return ProfileParameters(**{c: num(p[c].iat[i]) for c in PARAMETER_COLUMNS if c in p.columns})


def profile_parameters(heights_m: NDArray[np.float64],
                       cn2dh: NDArray[np.float64]) -> ProfileParameters:
    """Integrated parameters of one profile (500 nm, zenith), for profiles outside the table."""
    r0 = prof.r0_from_cn2dh(cn2dh)
    return ProfileParameters(
        r0_m=num(r0),
        seeing_arcsec=num(prof.seeing_arcsec(r0)),
        theta0_arcsec=num(prof.theta0_arcsec(cn2dh, heights_m)),
        heff_m=num(prof.mean_height_m(cn2dh, heights_m)),
        gl_fraction=num(prof.ground_fraction(cn2dh, heights_m)),
    )


def errors_at(entry: DatabaseEntry, table: ErrorTable, row: int) -> list[ErrorAt]:
    """Errors of one row of ``table`` at every asterism, with percentiles in ``entry``'s table.

    ``table`` may be another table (comparison profiles) on the same asterisms as ``entry``.
    """
    out = []
    own = entry.db.errors.asterisms_arcmin
    for j, a in enumerate(table.asterisms_arcmin):
        total = float(table.total_nm[row, j])
        pct = None
        hits = np.flatnonzero(np.isclose(own, a, rtol=0, atol=1e-9))
        if hits.size and math.isfinite(total):
            pct = num(entry.percentile(int(hits[0]), total))
        out.append(ErrorAt(
            asterism_arcmin=float(a),
            total_nm=num(total),
            tomography_nm=num(table.tomography_nm[row, j]),
            noise_nm=num(table.noise_nm[row, j]),
            percentile=pct,
        ))
    return out
