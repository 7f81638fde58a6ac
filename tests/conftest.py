"""Shared fixtures: a small error database built through the real build code and engine.

``small_db_path`` is a database file of :data:`SMALL_DB_PROFILES` synthetic Paranal profiles
(three nights) with errors at Θ = 1, 2 and 4 arcmin under the reference system, plus the
comparison profiles, written by :func:`tomoscope.database.store.save_database`; ``small_db`` is
that file loaded back by :func:`tomoscope.database.store.load_database`.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import io
import json
import os
import warnings
from pathlib import Path

import pytest

from tomoscope.atmosphere.profileset import ProfileSet

# In-process API tests talk to the app through Starlette's TestClient, whose requests carry
# ``Host: testserver``: that name is served here besides the default loopback names (tests of
# the allow-list itself give ``allowed_hosts`` explicitly).
os.environ.setdefault("TOMOSCOPE_ALLOWED_HOSTS",
                      json.dumps(["localhost", "127.0.0.1", "::1", "testserver"]))



def running_in_ci() -> bool:
    """``CI=true`` (as CI services set it): there every optional reference must be present."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def _import_error(module: str) -> str | None:
    """Why ``module`` cannot be imported (quietly: the references print at import), or None."""
    try:
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            importlib.import_module(module)
    except ImportError as exc:
        return str(exc)
    return None


@functools.cache
def p3_import_error() -> str | None:
    """Why astro-p3 (TipTop's P3) cannot be imported, or None."""
    os.environ.setdefault("P3_DISABLE_GPU", "TRUE")  # P3 picks CuPy at import time otherwise
    os.environ.setdefault("MPLBACKEND", "Agg")
    return _import_error("p3.aoSystem.fourierModel")


@functools.cache
def tiptop_import_error() -> str | None:
    """Why astro-tiptop (the ``tiptop`` extra) cannot be imported, or None."""
    error = p3_import_error()
    if error is not None:
        return error
    return _import_error("tiptop.baseSimulation")


def pytest_runtest_setup(item: pytest.Item) -> None:
    """Tests marked ``p3`` compare with astro-p3, tests marked ``tiptop`` run astro-tiptop:
    without it they fail under ``CI=true`` (a skipped comparison must not pass as a green run)
    and are skipped elsewhere."""
    for marker, why, package, label in (("p3", p3_import_error, "astro-p3", "P3"),
                                        ("tiptop", tiptop_import_error, "astro-tiptop",
                                         "TipTop")):
        if item.get_closest_marker(marker) is None:
            continue
        error = why()
        if error is None:
            continue
        if running_in_ci():
            pytest.fail(f"{package} cannot be imported ({error}): under CI=true the "
                        f"comparisons with {label} must run (pip install -e '.[test]')",
                        pytrace=False)
        pytest.skip(f"{package} cannot be imported: {error}")


SMALL_DB_PROFILES = 96
SMALL_DB_NIGHTS = 3
SMALL_DB_ASTERISMS = (1.0, 2.0, 4.0)
SMALL_DB_SEED = 7


def small_profiles(n_profiles: int = SMALL_DB_PROFILES, n_nights: int = SMALL_DB_NIGHTS,
                   seed: int = SMALL_DB_SEED) -> ProfileSet:
    """Synthetic Paranal profiles from :mod:`tomoscope.atmosphere.generator`."""
    from tomoscope.atmosphere.generator import generate_paranal

    return generate_paranal(n_nights=n_nights, n_profiles=n_profiles, seed=seed)


@pytest.fixture(scope="session")
def make_small_profiles():
    """:func:`small_profiles` itself, for tests that need other sizes of the same kind of data."""
    return small_profiles


@pytest.fixture(scope="session")
def small_db_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Path of a small error database file built through ``build_database`` + ``save_database``."""
    from tomoscope.database.build import build_database
    from tomoscope.database.store import save_database

    profiles = small_profiles()
    db = build_database(profiles, None, SMALL_DB_ASTERISMS, chunk_size=32,
                        inputs={"profiles": "tests/conftest.py:small_profiles",
                                "seed": SMALL_DB_SEED})
    path = tmp_path_factory.mktemp("small_db") / "small.npz"
    save_database(db, path)
    return path


@pytest.fixture(scope="session")
def small_db(small_db_path: Path):  # -> ErrorDatabase
    """The small database loaded from its file (so it is what every reader of files sees)."""
    from tomoscope.database.store import load_database

    return load_database(small_db_path)
