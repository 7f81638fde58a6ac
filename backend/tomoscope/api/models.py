"""Response models of the web service's own resources (units in the field names, as in the
package): health, databases and their tables, profiles, comparison profiles, jobs, uploads, and
the error body.

What the service computes (the tomography answer, the AO system of an answer, the analyses,
the studies, the what-if) is answered with the models of :mod:`tomoscope.service.results`, for
the command line and the API alike; requests are :mod:`tomoscope.service.models`.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from tomoscope.service.results import Kind, SystemModel, TipTopBudgetOut


class HealthOut(BaseModel):
    status: Literal["ok"]
    version: str
    engine_version: str
    plotly_version: str
    plotly_url: str = Field(description="Where the dashboard loads plotly.js from (versioned).")
    warm: bool = Field(
        description="The engine's kernels are compiled: engine work (what-if jobs, tomography, "
        "studies) starts at once. False for the first seconds after a start, while they "
        "compile in the background.")
    warm_up_s: float | None = Field(
        default=None, description="Seconds the compilation took (null until warm).")
    plotly_bundle: str = Field(
        default="full", description="'partial' (the dashboard's trace types only) or 'full'.")


class DatabaseSummary(BaseModel):
    id: str
    name: str
    n_profiles: int
    n_layers: int
    asterisms_arcmin: list[float]
    system: SystemModel
    engine_version: str
    is_default: bool
    source: Literal["default", "job", "upload"]
    has_errors: bool
    stale: bool
    large: bool = False
    """At least the server's large-database threshold of profiles: the dashboard draws it
    from ``GET /databases/{db}/table?points=auto`` (aggregates and a subset of the points)."""


class Table(BaseModel):
    """Columnar arrays of every profile, same order in every array; errors keyed by Θ (arcmin)."""

    database: str
    n_profiles: int
    ids: list[str]
    time: list[str]
    night: list[str]
    r0_m: list[float | None]
    seeing_arcsec: list[float | None]
    theta0_arcsec: list[float | None]
    heff_m: list[float | None]
    gl_fraction: list[float | None]
    tau0_ms: list[float | None] | None
    asterisms_arcmin: list[float]
    total_nm: dict[str, list[float | None]]
    tomography_nm: dict[str, list[float | None]]
    noise_nm: dict[str, list[float | None]]


class HistogramOut(BaseModel):
    """Histogram of every profile's error at one asterism (equal bins over [min, max])."""

    asterism_arcmin: float
    units: Literal["nm", "J", "H", "K"]
    n: int
    edges: list[float]
    counts: list[int]
    median: float | None
    quartiles: list[float | None]
    representative: list[str | None]
    """Per bin, the id of the profile whose error is nearest the bin's centre."""


class PointPercentiles(BaseModel):
    """Each sent row's mid-rank percentile among every profile of the database."""

    total_nm: dict[str, list[float | None]]
    r0_m: list[float | None]
    theta0_arcsec: list[float | None]
    heff_m: list[float | None]
    gl_fraction: list[float | None]


class Points(Table):
    """Some rows of the table (``rows``: their positions in it), with their percentiles among
    every profile; ``histograms`` (of every profile) when the rows are a decimated subset."""

    n_points: int
    decimated: bool
    rows: list[int]
    percentiles: PointPercentiles
    histograms: list[HistogramOut] | None = None


class Histograms(BaseModel):
    database: str
    n_profiles: int
    kind: Kind
    histograms: list[HistogramOut]


# Not "Parameters": that is one of TypeScript's own types, which openapi-generator's TypeScript
# clients rename.
class ProfileParameters(BaseModel):
    """Integrated parameters at 500 nm, zenith (docs/design.md#units)."""

    r0_m: float | None
    seeing_arcsec: float | None
    theta0_arcsec: float | None
    heff_m: float | None
    gl_fraction: float | None
    tau0_ms: float | None = None




class ErrorAt(BaseModel):
    """Errors at one asterism diameter; ``percentile`` in the database's distribution (0-100)."""

    asterism_arcmin: float
    total_nm: float | None
    tomography_nm: float | None
    noise_nm: float | None
    percentile: float | None = None


class ProfileSummary(BaseModel):
    id: str
    time: str
    night: str
    parameters: ProfileParameters
    total_nm: dict[str, float | None]


class ProfilePage(BaseModel):
    total: int
    offset: int
    limit: int
    items: list[ProfileSummary]


class ProfileDetail(BaseModel):
    id: str
    time: str
    night: str
    heights_m: list[float]
    cn2dh: list[float]
    wind_speed_m_s: list[float | None] | None = None
    parameters: ProfileParameters
    errors: list[ErrorAt]
    system: SystemModel | None = Field(
        default=None, description="The AO system of the errors (the database's); with the "
        "asterism diameters of `errors`, what `tomoscope tomo` answers this file for.")


class ComparisonOut(BaseModel):
    name: str
    kind: str
    heights_m: list[float]
    cn2dh: list[float]
    parameters: ProfileParameters
    errors: list[ErrorAt]
    info: dict[str, Any] = Field(default_factory=dict)


class MedianProfile(BaseModel):
    """Median of the profiles normalised by their Σ J, rescaled to the median Σ J."""

    database: str
    n_profiles: int
    heights_m: list[float]
    cn2dh: list[float]
    parameters: ProfileParameters
    errors: list[ErrorAt]


JobStatus = Literal["queued", "running", "done", "failed", "cancelled"]


class JobOut(BaseModel):
    id: str
    status: JobStatus
    progress: float = Field(ge=0, le=1)
    database: str
    system: SystemModel
    asterisms_arcmin: list[float]
    result_database: str | None = None
    error: str | None = None
    cached: bool = False
    created: float
    started: float | None = None
    finished: float | None = None


class UploadOut(BaseModel):
    id: str
    n_profiles: int
    n_layers: int
    has_errors: bool
    asterisms_arcmin: list[float]
    report: dict[str, Any] = Field(default_factory=dict)


class ErrorDetail(BaseModel):
    loc: list[str | int]
    msg: str
    type: str
    row: int | None = None
    column: str | int | None = None


class ErrorBody(BaseModel):
    """Body of every 4xx/5xx answer: FastAPI's shape (``detail`` a message or a list of items)."""

    detail: str | list[ErrorDetail]


class TipTopStatusOut(BaseModel):
    """Whether TipTop can run here, its version, and what to install when it cannot."""

    available: bool
    version: str | None
    message: str | None


class TipTopJobOut(BaseModel):
    """One TipTop run for a profile: its state and, when done, TipTop's budget."""

    id: str
    status: JobStatus
    progress: float = Field(ge=0, le=1)
    database: str
    profile: str
    asterism_arcmin: float
    science_wavelength_m: float
    result: TipTopBudgetOut | None = None
    error: str | None = None
    created: float
    started: float | None = None
    finished: float | None = None
