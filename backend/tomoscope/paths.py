"""Where the shipped data lives (reference profiles, the default error database)."""

from __future__ import annotations

import os
from pathlib import Path


def data_dir() -> Path:
    """Directory of the shipped data: ``$TOMOSCOPE_DATA_DIR`` if set, else the package's data."""
    env = os.environ.get("TOMOSCOPE_DATA_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent / "data"
