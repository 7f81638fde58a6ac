"""Health and version."""

from __future__ import annotations

from fastapi import APIRouter, Request

from tomoscope import __version__
from tomoscope.api.models import Health
from tomoscope.fourier import ENGINE_VERSION

router = APIRouter(tags=["health"])


@router.get("/health", operation_id="health")
def health(request: Request) -> Health:
    """Liveness, the versions of the package and engine, and the plotly.js the dashboard uses."""
    return Health(
        status="ok",
        version=__version__,
        engine_version=ENGINE_VERSION,
        plotly_version=request.app.state.plotly_version,
        plotly_url=request.app.state.plotly_url,
    )
