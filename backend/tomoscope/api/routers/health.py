"""Health and version."""

from __future__ import annotations

from fastapi import APIRouter

from tomoscope import __version__
from tomoscope.api.deps import StateDep
from tomoscope.api.models import HealthOut
from tomoscope.fourier import ENGINE_VERSION

router = APIRouter(tags=["health"])


@router.get("/health", operation_id="health")
def health(state: StateDep) -> HealthOut:
    """Liveness, whether the engine is warm, the versions of the package and engine, and the
    plotly.js the dashboard uses."""
    return HealthOut(
        status="ok",
        version=__version__,
        engine_version=ENGINE_VERSION,
        plotly_version=state.assets.plotly_version,
        plotly_url=state.assets.plotly_url,
        plotly_bundle=state.assets.plotly_bundle,
        warm=state.warm_up.warm.is_set(),
        warm_up_s=None if state.warm_up.seconds is None else round(state.warm_up.seconds, 3),
    )
