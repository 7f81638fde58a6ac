"""The request models: the one definition of what a request may hold (the answers:
:mod:`tomoscope.service.results`).

Validation is strict (docs/api.md): numbers are JSON numbers (no ``true`` for 1, no ``"6"``
for 6; an integer field takes ``6.0`` but not ``6.5``), floats are finite, every field has a
physical range, unknown fields are refused. Cross-field rules (one J per altitude, increasing
altitudes, the subaperture within the telescope) and the work bounds are checked by
:mod:`tomoscope.service.tomography` and :mod:`tomoscope.service.bounds`, which name the field
as these models do.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AliasChoices, BaseModel, BeforeValidator, ConfigDict, Field, StringConstraints

from tomoscope.fourier.system import MAX_ASTERISM_ARCMIN, MAX_GUIDE_STARS, MAX_LOOP_DELAY_FRAMES

# -- physical ranges ---------------------------------------------------------------------------
MAX_HEIGHT_M = 1.0e6
"""Highest layer altitude: far above any turbulence (1000 km); the work bounds refuse what a
high layer would cost before this."""
MAX_CN2DH = 1.0e-8
"""Largest J of one layer in m^(1/3): r0 = 0.3 mm at 500 nm, a seeing of 330″."""
MAX_FRACTION = 1.0e30
R0_RANGE_M = (1.0e-3, 100.0)
DIAMETER_RANGE_M = (0.1, 100.0)
SUBAPERTURE_RANGE_M = (1.0e-3, 100.0)
PITCH_RANGE_M = (1.0e-4, 100.0)
LGS_ALTITUDE_RANGE_M = (1.0e3, 1.0e6)
OUTER_SCALE_RANGE_M = (0.1, 1.0e5)
MAX_NOISE_RAD2 = 1.0e6
WAVELENGTH_RANGE_M = (1.0e-7, 1.0e-4)
MAX_ZENITH_DEG = 70.0

STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)



def _integral(value: object) -> object:
    """A float with no fractional part (``6.0``, what numpy-based clients send for 6) as the
    integer it is; anything else unchanged, for the strict integer check to refuse (6.5, ``"6"``,
    ``true``, a non-finite number)."""
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


WholeNumber = Annotated[int, BeforeValidator(_integral)]
"""An integer field: a JSON integer, or a number with no fractional part."""

Height = Annotated[float, Field(ge=0, le=MAX_HEIGHT_M)]
Strength = Annotated[float, Field(ge=0, le=MAX_CN2DH)]
Fraction = Annotated[float, Field(ge=0, le=MAX_FRACTION)]
Asterism = Annotated[float, Field(ge=0, le=MAX_ASTERISM_ARCMIN)]
Percent = Annotated[float, Field(ge=0, le=100)]
Weight = Annotated[float, Field(ge=0, le=1e6)]
DatabaseId = Annotated[str, StringConstraints(pattern=r"^[A-Za-z0-9_-]{1,64}$")]


class ProfileIn(BaseModel):
    """Layers: ``heights_m`` + ``cn2dh`` (J in m^(1/3)), or ``heights_m`` + ``fractions`` + r0."""

    model_config = STRICT

    heights_m: list[Height] = Field(
        min_length=1, description="layer altitudes above the telescope (m), increasing")
    cn2dh: list[Strength] | None = Field(default=None, description="J per layer, m^(1/3)")
    fractions: list[Fraction] | None = Field(
        default=None, description="relative weights (any positive scale), with r0_m")
    r0_m: Annotated[float, Field(ge=R0_RANGE_M[0], le=R0_RANGE_M[1])] | None = Field(
        default=None, description="r0 at 500 nm, zenith, that the fractions are scaled to")


class SystemIn(BaseModel):
    """Overrides of the reference system (docs/design.md#reference-system): the ``system`` object of
    ``tomoscope tomo``. ``lgs_altitude_m: null`` means natural guide stars."""

    model_config = STRICT

    telescope_diameter_m: Annotated[
        float, Field(ge=DIAMETER_RANGE_M[0], le=DIAMETER_RANGE_M[1])] | None = None
    subaperture_m: Annotated[
        float, Field(ge=SUBAPERTURE_RANGE_M[0], le=SUBAPERTURE_RANGE_M[1])] | None = None
    dm_pitch_m: Annotated[float, Field(ge=PITCH_RANGE_M[0], le=PITCH_RANGE_M[1])] | None = None
    n_lgs: Annotated[WholeNumber, Field(ge=1, le=MAX_GUIDE_STARS)] | None = None
    asterism_diameter_arcmin: Asterism | None = None
    lgs_altitude_m: Annotated[
        float, Field(ge=LGS_ALTITUDE_RANGE_M[0], le=LGS_ALTITUDE_RANGE_M[1])] | None = None
    outer_scale_m: Annotated[
        float, Field(ge=OUTER_SCALE_RANGE_M[0], le=OUTER_SCALE_RANGE_M[1])] | None = None
    noise_rad2: Annotated[float, Field(ge=0, le=MAX_NOISE_RAD2)] | None = None
    noise_wavelength_m: Annotated[
        float, Field(ge=WAVELENGTH_RANGE_M[0], le=WAVELENGTH_RANGE_M[1])] | None = None
    wavelength_m: Annotated[
        float, Field(ge=WAVELENGTH_RANGE_M[0], le=WAVELENGTH_RANGE_M[1])] | None = None
    zenith_deg: Annotated[float, Field(ge=0, le=MAX_ZENITH_DEG)] | None = None
    noise_loop_delay_frames: Annotated[
        float, Field(ge=0, le=MAX_LOOP_DELAY_FRAMES)] | None = Field(
        default=None, description="null (the default): open-loop noise; a loop delay in frames: "
        "TipTop/P3's closed-loop noise, the variance times min(0.8, 0.4 + 0.1333 d)² "
        "(0.444 for TipTop's default of 2)")


class TomographyRequest(BaseModel):
    """One request of ``tomoscope tomo`` and ``POST /tomography``."""

    model_config = STRICT

    profile: ProfileIn
    system: SystemIn | None = None


class JobRequest(BaseModel):
    """Error database of another system over the profiles of an existing database."""

    model_config = STRICT

    database: DatabaseId = "default"
    system: SystemIn | None = None
    asterisms_arcmin: list[Asterism] | None = Field(
        default=None,
        min_length=1,
        validation_alias=AliasChoices("asterisms_arcmin", "asterisms"),
        description="Diameters Θ in arcmin (also accepted as 'asterisms'); default: the "
        "database's.",
    )


class SelectRequest(BaseModel):
    """Percentiles (0-100) wanted for error, r0 and θ0, their weights, how many profiles."""

    model_config = STRICT

    asterisms_arcmin: list[Asterism] | None = Field(
        default=None, min_length=1, max_length=32, description="default: every one built")
    error_pct: Percent = 50.0
    r0_pct: Percent = 50.0
    theta0_pct: Percent = 50.0
    weights: dict[Literal["error", "r0", "theta0"], Weight] | None = Field(
        default=None, description="relative weights of the three distances; at least one > 0")
    n: Annotated[WholeNumber, Field(ge=1, le=200)] = 10
    joint: bool = False


DEFAULT_SAMPLE = 384
MAX_SAMPLE = 2048
MAX_TRACK_DIAMETERS = 24


class WhatIfSampleRequest(BaseModel):
    """``POST /databases/{db}/whatif/sample``: a stratified sample's errors for another system."""

    model_config = STRICT

    system: SystemIn | None = Field(
        default=None, description="Overrides of the database's system")
    asterism_arcmin: Asterism = Field(description="Asterism diameter Θ in arcmin")
    profile: str | None = Field(default=None, max_length=200,
                                description="Profile whose error and percentile are wanted")
    sample: WholeNumber = Field(default=DEFAULT_SAMPLE, ge=16, le=MAX_SAMPLE,
                        description="Profiles in the stratified sample")


class TrackRequest(BaseModel):
    """``POST /databases/{db}/whatif/track``: one profile's percentile against Θ."""

    model_config = STRICT

    profile: str = Field(max_length=200)
    system: SystemIn | None = None
    diameters_arcmin: list[Asterism] | None = Field(
        default=None, min_length=2, max_length=MAX_TRACK_DIAMETERS,
        description="Θ in arcmin (default: 12 from 0.5′ to 6′)")
