"""Request and response models of the REST API (units in the field names, as in the package)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import AliasChoices, BaseModel, ConfigDict, Field

from tomoscope.fourier.system import MAX_ASTERISM_ARCMIN, MAX_GUIDE_STARS


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    engine_version: str
    plotly_version: str
    plotly_url: str = Field(description="Where the dashboard loads plotly.js from (versioned).")


class SystemModel(BaseModel):
    """The full AO system an error table was computed for (DESIGN.md section 2)."""

    telescope_diameter_m: float
    subaperture_m: float
    dm_pitch_m: float
    n_lgs: int
    asterism_diameter_arcmin: float
    lgs_altitude_m: float | None
    outer_scale_m: float
    noise_rad2: float
    noise_wavelength_m: float
    wavelength_m: float
    zenith_deg: float


class SystemOverrides(BaseModel):
    """Overrides of the reference system: the ``system`` object of ``tomoscope tomo``.

    Ranges are checked again by the system model, whose messages name the field.
    """

    model_config = ConfigDict(extra="forbid")

    telescope_diameter_m: float | None = Field(default=None, gt=0, le=100)
    subaperture_m: float | None = Field(default=None, gt=0)
    dm_pitch_m: float | None = Field(default=None, gt=0)
    n_lgs: int | None = Field(default=None, ge=1, le=MAX_GUIDE_STARS)
    asterism_diameter_arcmin: float | None = Field(default=None, ge=0, le=MAX_ASTERISM_ARCMIN)
    lgs_altitude_m: float | None = Field(default=None, gt=0)
    outer_scale_m: float | None = Field(default=None, gt=0)
    noise_rad2: float | None = Field(default=None, ge=0)
    noise_wavelength_m: float | None = Field(default=None, gt=0)
    wavelength_m: float | None = Field(default=None, gt=0)
    zenith_deg: float | None = Field(default=None, ge=0, le=70)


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


class Parameters(BaseModel):
    """Integrated parameters at 500 nm, zenith (DESIGN.md section 1)."""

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
    parameters: Parameters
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
    parameters: Parameters
    errors: list[ErrorAt]


class ComparisonOut(BaseModel):
    name: str
    kind: str
    heights_m: list[float]
    cn2dh: list[float]
    parameters: Parameters
    errors: list[ErrorAt]
    info: dict[str, Any] = Field(default_factory=dict)


class MedianProfile(BaseModel):
    """Median of the profiles normalised by their Σ J, rescaled to the median Σ J."""

    database: str
    n_profiles: int
    heights_m: list[float]
    cn2dh: list[float]
    parameters: Parameters
    errors: list[ErrorAt]


class TomographyResult(BaseModel):
    """The answer of ``tomoscope tomo`` for one request (extra fields are passed through)."""

    model_config = ConfigDict(extra="allow")

    tomo_nm: float
    tomography_nm: float
    noise_nm: float
    r0_m: float
    theta0_arcsec: float


class JobRequest(BaseModel):
    """Error database of another system over the profiles of an existing database."""

    model_config = ConfigDict(extra="forbid")

    database: str = Field(default="default", max_length=64)
    system: SystemOverrides | None = None
    asterisms_arcmin: list[float] | None = Field(
        default=None,
        min_length=1,
        validation_alias=AliasChoices("asterisms_arcmin", "asterisms"),
        description="Diameters Θ in arcmin (also accepted as 'asterisms'); default: the "
        "database's.",
    )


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
