"""Constructed profile sets with known structure for the analysis tests."""

from __future__ import annotations

import numpy as np
import pytest

HEIGHTS_M = np.arange(100) * 250.0


def shaped_profiles(n_per_shape: int = 40, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Three well-separated profile shapes with small multiplicative scatter and random
    integrated strength; returns (cn2dh (3n, 100), true shape label (3n,))."""
    rng = np.random.default_rng(seed)
    h = HEIGHTS_M
    shapes = []
    base = 1e-3 * np.exp(-h / 3000.0)
    for peaks in ([0.0], [0.0, 10_000.0], [5_000.0, 15_000.0]):
        s = base.copy()
        for p in peaks:
            s += np.exp(-0.5 * ((h - p) / 400.0) ** 2)
        shapes.append(s / s.sum())
    rows, labels = [], []
    for k, s in enumerate(shapes):
        scatter = np.exp(0.1 * rng.standard_normal((n_per_shape, h.size)))
        total = 10 ** rng.uniform(-13, -12.3, n_per_shape)
        rows.append(s * scatter * total[:, None])
        labels.append(np.full(n_per_shape, k))
    return np.concatenate(rows), np.concatenate(labels)


@pytest.fixture
def shaped() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    j, labels = shaped_profiles()
    return HEIGHTS_M, j, labels


@pytest.fixture(scope="session")
def built_db_path(tmp_path_factory: pytest.TempPathFactory):
    """A small error database made by the real generator and build (24 profiles, 1' and 4')."""
    from tomoscope.atmosphere.generator import generate_paranal
    from tomoscope.database.build import build_database
    from tomoscope.database.store import save_database

    profiles = generate_paranal(n_nights=2, n_profiles=24, seed=5)
    db = build_database(profiles, asterisms_arcmin=(1.0, 4.0))
    return save_database(db, tmp_path_factory.mktemp("anadb") / "small.npz")
