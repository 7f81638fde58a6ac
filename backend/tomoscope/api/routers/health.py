"""Health and version."""

from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import Field

from tomoscope import __version__
from tomoscope.api.models import Health
from tomoscope.fourier import ENGINE_VERSION

router = APIRouter(tags=["health"])


class HealthOut(Health):
    warm: bool = Field(
        description="The engine's kernels are compiled: engine work (what-if jobs, tomography, "
        "studies) starts at once. False for the first seconds after a start, while they "
        "compile in the background.")
    warm_up_s: float | None = Field(
        default=None, description="Seconds the compilation took (null until warm).")
    plotly_bundle: str = Field(
        default="full", description="'partial' (the dashboard's trace types only) or 'full'.")


@router.get("/health", operation_id="health")
def health(request: Request) -> HealthOut:
    """Liveness, whether the engine is warm, the versions of the package and engine, and the
    plotly.js the dashboard uses."""
    jobs = request.app.state.jobs
    return HealthOut(
        status="ok",
        version=__version__,
        engine_version=ENGINE_VERSION,
        plotly_version=request.app.state.plotly_version,
        plotly_url=request.app.state.plotly_url,
        plotly_bundle=request.app.state.plotly_bundle,
        warm=jobs.warm.is_set(),
        warm_up_s=None if jobs.warm_up_s is None else round(jobs.warm_up_s, 3),
    )
