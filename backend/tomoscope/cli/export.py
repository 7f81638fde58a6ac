"""``tomoscope export table|profiles [--db PATH]``: an error database as CSV on stdout.

Contract (docs/design.md#requests, docs/database.md#export):

- ``table``: one row per profile, columns ``id``, ``time``, ``night``, ``r0_m``,
  ``theta0_arcsec``, ``heff_m``, ``gl_fraction``, then ``tomo_nm_<Θ>`` (total error in nm at the
  science wavelength) for each asterism diameter Θ in arcmin as built (``tomo_nm_1``,
  ``tomo_nm_0.5``), then the three parts under the names of the JSON answers: ``total_nm_<Θ>``
  (the same total), ``tomography_nm_<Θ>`` and ``noise_nm_<Θ>`` for each Θ;
- ``profiles``: ``id`` then one column per altitude bin named by its altitude in metres, values J
  in m^(1/3); this file is itself a valid PROFILES input of ``tomoscope build``.

Without ``--db`` the shipped default database is used.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, TextIO

import numpy as np
import pandas as pd

from tomoscope.cli.files import add_database_option, load_database_option
from tomoscope.database.model import ErrorDatabase

TABLE_PARAMETERS = ("r0_m", "theta0_arcsec", "heff_m", "gl_fraction")
ERROR_COLUMNS = ("total_nm", "tomography_nm", "noise_nm")
"""The three errors, named as in the JSON answers; ``tomo_nm`` is the total's published name."""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "export", help="write an error database's table or profiles as CSV on stdout",
        description="Write the error table or the profiles of an error database as CSV on stdout.")
    sub = p.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    for name, helptext in (
        ("table", "one row per profile: id, time, night, parameters, tomo_nm_<asterism> (the "
                  "total), then total_nm_, tomography_nm_ and noise_nm_<asterism>"),
        ("profiles", "id then J (m^(1/3)) per altitude bin, columns named by altitude in m"),
    ):
        q = sub.add_parser(name, help=helptext, description=helptext)
        add_database_option(q)
        q.set_defaults(func=run)


def asterism_label(theta_arcmin: float) -> str:
    """Θ as written in column names: ``1``, ``2``, ``4``, ``0.5`` (shortest exact decimal)."""
    v = float(theta_arcmin)
    return str(int(v)) if v.is_integer() else repr(v)


def altitude_label(height_m: float) -> str:
    """An altitude in metres as a column name: ``0``, ``250``, ``24750``, ``125.5``."""
    v = float(height_m)
    return str(int(v)) if v.is_integer() else repr(v)


def table_frame(db: ErrorDatabase) -> pd.DataFrame:
    """The ``export table`` columns as a DataFrame."""
    meta = db.profiles.meta
    out = pd.DataFrame({c: meta[c].astype(str) for c in ("id", "time", "night")})
    for c in TABLE_PARAMETERS:
        out[c] = db.parameters[c].to_numpy(dtype=float)
    labels = [asterism_label(a) for a in db.asterisms_arcmin]
    # tomo_nm_<Θ> first: the published column of the total, where scripts find it
    for i, a in enumerate(labels):
        out[f"tomo_nm_{a}"] = db.errors.total_nm[:, i]
    for kind in ERROR_COLUMNS:
        values = getattr(db.errors, kind)
        for i, a in enumerate(labels):
            out[f"{kind}_{a}"] = values[:, i]
    return out


def profiles_frame(db: ErrorDatabase) -> pd.DataFrame:
    """The ``export profiles`` columns as a DataFrame."""
    labels = [altitude_label(h) for h in db.profiles.heights_m]
    out = pd.DataFrame(np.asarray(db.profiles.cn2dh), columns=labels)
    out.insert(0, "id", db.profiles.ids)
    return out


def write_csv(frame: pd.DataFrame, stream: TextIO) -> None:
    # repr-exact floats (pandas default) so a CSV round trip loses nothing
    frame.to_csv(stream, index=False, lineterminator="\n")


def run(args: argparse.Namespace) -> int:
    db = load_database_option(args.db, "export")
    frame = table_frame(db) if args.what == "table" else profiles_frame(db)
    try:
        write_csv(frame, sys.stdout)
        sys.stdout.flush()
    except BrokenPipeError:  # `tomoscope export table | head` is fine
        return 0
    return 0
