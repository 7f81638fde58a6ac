"""The application's state: everything a route may use, made once by ``create_app`` and typed.

Routes reach it through the dependencies of :mod:`tomoscope.api.deps` (``StateDep``,
``SettingsDep``, ...); nothing else is kept on ``app.state``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fastapi import FastAPI

from tomoscope.api.engine_pool import EnginePool
from tomoscope.api.http import Precompressed
from tomoscope.api.jobs import JobManager
from tomoscope.api.registry import DatabaseRegistry
from tomoscope.api.settings import Settings
from tomoscope.api.tiptop_jobs import TipTopJobs
from tomoscope.api.uploads import UploadStore
from tomoscope.api.warmup import EngineWarmUp
from tomoscope.cache import MemoryCache
from tomoscope.service.admission import MemoryGate
from tomoscope.service.limits import Limits


@dataclass(frozen=True)
class DashboardAssets:
    """The plotly.js the dashboard is served (see :mod:`tomoscope.api.static`)."""

    plotly_path: Path
    plotly_version: str
    plotly_bundle: str
    """``"partial"`` (the dashboard's trace types only) or ``"full"``."""
    plotly_url: str
    """Its versioned URL, cached for a year."""
    plotly_gzip: Precompressed


@dataclass(frozen=True)
class AppState:
    """What the web service holds between requests."""

    settings: Settings
    limits: Limits
    cache: MemoryCache
    """The one cache of the process (answers, gzip forms)."""
    gate: MemoryGate
    """The server's memory gate: every door that runs work reserves through it, and the
    databases the registry loads make room in it (least recently used out first)."""
    registry: DatabaseRegistry
    jobs: JobManager
    uploads: UploadStore
    tiptop_jobs: TipTopJobs
    engine_pool: EnginePool
    warm_up: EngineWarmUp
    assets: DashboardAssets


def state_of(app: FastAPI) -> AppState:
    """The :class:`AppState` of an app made by ``create_app``."""
    state: AppState = app.state.tomoscope
    return state
