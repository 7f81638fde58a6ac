"""Shared fixtures: a small error database built through the real build code and engine.

``small_db_path`` is a database file of :data:`SMALL_DB_PROFILES` synthetic Paranal profiles
(three nights) with errors at Θ = 1, 2 and 4 arcmin under the reference system, plus the
comparison profiles, written by :func:`tomoscope.database.store.save_database`; ``small_db`` is
that file loaded back by :func:`tomoscope.database.store.load_database`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tomoscope.atmosphere.profileset import ProfileSet

# In-process API tests talk to the app through Starlette's TestClient, whose requests carry
# ``Host: testserver``: that name is served here besides the default loopback names (tests of
# the allow-list itself give ``allowed_hosts`` explicitly).
os.environ.setdefault("TOMOSCOPE_ALLOWED_HOSTS",
                      json.dumps(["localhost", "127.0.0.1", "::1", "testserver"]))

SMALL_DB_PROFILES = 96
SMALL_DB_NIGHTS = 3
SMALL_DB_ASTERISMS = (1.0, 2.0, 4.0)
SMALL_DB_SEED = 7


def small_profiles(n_profiles: int = SMALL_DB_PROFILES, n_nights: int = SMALL_DB_NIGHTS,
                   seed: int = SMALL_DB_SEED) -> ProfileSet:
    """Synthetic Paranal profiles from the generator, or physically built ones without it.

    The fallback (used only when :mod:`tomoscope.atmosphere.generator` is absent) has the
    structure of real profiles on the 100 × 250 m grid: 60-80 % of Σ J in the ground bin, a
    weak background decaying with altitude, and three Gaussian layers (FWHM ~1 km) with
    log-normal strengths; Σ J log-normal about the Paranal median 3.3e-13 m^(1/3).
    """
    try:
        from tomoscope.atmosphere.generator import generate_paranal
    except ImportError:
        pass
    else:
        return generate_paranal(n_nights=n_nights, n_profiles=n_profiles, seed=seed)
    rng = np.random.default_rng(seed)
    h = np.arange(100) * 250.0
    total = 3.3e-13 * rng.lognormal(0.0, 0.5, n_profiles)
    gl = rng.uniform(0.6, 0.8, n_profiles)
    background = np.exp(-h / 8000.0)[None, :] * np.ones((n_profiles, 1))
    background[:, 0] = 0.0
    layers = np.zeros((n_profiles, 100))
    for centre in (3500.0, 7000.0, 13000.0):
        c = centre + rng.normal(0.0, 500.0, n_profiles)
        w = rng.lognormal(0.0, 1.0, n_profiles)
        layers += w[:, None] * np.exp(-0.5 * ((h[None, :] - c[:, None]) / 425.0) ** 2)
    free = 0.3 * background / background.sum(1, keepdims=True) \
        + 0.7 * layers / layers.sum(1, keepdims=True)
    j = free * ((1.0 - gl) * total)[:, None]
    j[:, 0] += gl * total
    night = np.repeat(np.arange(n_nights), -(-n_profiles // n_nights))[:n_profiles]
    meta = pd.DataFrame({
        "id": [f"T{n + 1:02d}-{i + 1:04d}" for i, n in enumerate(night)],
        "time": "",
        "night": [f"2018-04-{n + 10:02d}" for n in night],
        "source": "test-fallback",
    })
    return ProfileSet(h, j, meta)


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
