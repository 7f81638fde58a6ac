"""The answers the service computes, typed: the one definition of their JSON.

The tomography answer (``tomoscope tomo`` and ``POST /tomography``) and the AO system every
answer states; the analyses (docs/analyses.md), the studies and the what-if. Each analysis'
``to_dict()`` is validated against its model here (unknown fields are refused, so a change of an
analysis shows up in the tests, not in a client). ``None`` stands for NaN. The web service's own
resources (databases, tables, profiles, jobs, uploads) are :mod:`tomoscope.api.models`; requests
are :mod:`tomoscope.service.models`.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

F = float | None
Kind = Literal["total", "tomography", "noise"]
"""Which error of a table an answer is about: the total, or its tomographic or noise part."""


class SystemModel(BaseModel):
    """The full AO system of an answer or an error table (docs/design.md#reference-system)."""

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
    noise_loop_delay_frames: float | None = None


class TomographyResult(BaseModel):
    """The answer of ``tomoscope tomo`` and ``POST /tomography`` for one request."""

    tomo_nm: float = Field(description="the total error: the same number as total_nm, under the "
                           "name of the command's published answer")
    total_nm: float = Field(description="total: √(tomography² + noise²), nm at the science λ")
    tomography_nm: float = Field(description="the tomographic part, nm at the science λ")
    noise_nm: float = Field(description="the propagated WFS noise part, nm at the science λ")
    rel_error_estimate: float = Field(description="estimated relative quadrature error")
    r0_m: float = Field(description="500 nm, zenith")
    seeing_arcsec: float
    theta0_arcsec: float
    heff_m: float
    gl_fraction: float
    asterism_diameter_arcmin: float
    system: SystemModel
    engine_version: str
    warnings: list[str] = Field(
        default_factory=list,
        description="what the model did that the request may not expect (layers above the LGS)")


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Analysis(_Out):
    database: str


class Histogram(_Out):
    edges: list[F]
    counts: list[int]
    density: list[F]
    lognormal_density: list[F]


class LognormalFit(_Out):
    mu: F
    sigma: F
    median_nm: F
    mean_nm: F
    ks_statistic: F
    ks_pvalue: F
    n: int


class DistributionSummary(_Out):
    asterism_arcmin: F
    n: int
    mean_nm: F
    std_nm: F
    min_nm: F
    max_nm: F
    quartiles_nm: list[F]
    quartile_ci_nm: list[list[F]]
    ci_level: float
    n_boot: int
    lognormal: LognormalFit
    histogram: Histogram


class DistributionResult(_Analysis):
    analysis: Literal["distribution"]
    kind: Kind
    distributions: list[DistributionSummary]


class ComparisonRow(_Out):
    name: str
    kind: str
    n_profiles: int
    q1_nm: list[F]
    median_nm: list[F]
    q3_nm: list[F]
    percentile: list[F]


class ComparisonTableResult(_Analysis):
    analysis: Literal["comparison-table"]
    asterisms_arcmin: list[float]
    kind_of_error: str
    rows: list[ComparisonRow]


class Density2D(_Out):
    x_name: str
    x_edges: list[F]
    y_edges_nm: list[F]
    density: list[list[F]]
    levels: dict[str, F]
    enclosed: dict[str, F]
    x_median: F
    y_median_nm: F
    x_bin_median_nm: list[F]
    log_x: bool


class Correlation(_Out):
    parameter: str
    pearson_r: F
    pearson_p: F
    spearman_rho: F
    spearman_p: F
    n: int


class DensityResult(_Analysis):
    analysis: Literal["density"]
    asterism_arcmin: float
    density: Density2D
    correlations: list[Correlation]


class Movers(_Out):
    index: list[int]
    id: list[str] | None
    percentile_a: list[F]
    percentile_b: list[F]
    shift: list[F]


class PercentileShiftResult(_Analysis):
    analysis: Literal["percentiles"]
    asterism_a_arcmin: float
    asterism_b_arcmin: float
    spearman_rho: F
    movers: Movers
    percentile_a: list[F] | None = None
    percentile_b: list[F] | None = None


class PairsResult(_Analysis):
    analysis: Literal["pairs"]
    r0_rtol: float
    theta0_rtol: float
    i: list[int]
    j: list[int]
    ids_i: list[str] | None
    ids_j: list[str] | None
    error_i_nm: list[F]
    error_j_nm: list[F]
    delta_nm: list[F]
    r0_i_m: list[F]
    r0_j_m: list[F]
    theta0_i_arcsec: list[F]
    theta0_j_arcsec: list[F]
    n_similar: int


class Selection(_Out):
    asterisms_arcmin: list[float]
    targets: dict[str, float]
    weights: dict[str, float]
    index: list[int]
    ids: list[str] | None
    distance: list[F]
    percentiles: dict[str, list[F]] = Field(description="per quantity, each profile's percentile")
    values: dict[str, list[F]]


class SelectResult(_Analysis):
    analysis: Literal["select"]
    selections: list[Selection]


# -- studies (scaling, averaging, compression) ----------------------------------------------
class ScalingFitOut(_Out):
    """σ²(Θ) = α Θ^β + σ0² fitted to one profile's errors (nm², Θ in arcmin)."""

    alpha: float | None = Field(description="α in nm² arcmin^-β")
    beta: float | None
    sigma0_nm2: float | None = Field(description="σ0², the Θ = 0 variance, in nm²")
    model_nm: list[float | None] = Field(description="√(α Θ^β + σ0²) at every diameter, nm")
    residual: list[float | None] = Field(description="(σ²_data − σ²_model) / σ²_data")
    max_abs_residual: float | None
    flagged: bool = Field(description="the model does not fit (max |residual| > threshold)")


class ScalingItem(_Out):
    id: str
    name: str
    kind: str = Field(description="'profile' or the comparison kind ('eso35', 'category', ...)")
    total_nm: list[float | None]
    fit: ScalingFitOut


class ScalingResult(_Out):
    database: str
    asterisms_arcmin: list[float]
    threshold: float = Field(description="largest |fractional residual| of a good fit")
    items: list[ScalingItem]


class AveragedStats(_Out):
    """Integrated parameters and error of the cumulative averages, one value per N."""

    total_nm: list[float | None]
    r0_m: list[float | None]
    theta0_arcsec: list[float | None]
    gl_fraction: list[float | None]


class AveragingResult(_Out):
    database: str
    asterism_arcmin: float
    n: list[int]
    ids: list[str] = Field(description="profiles averaged, nearest to the joint median first")
    distance: list[float | None] = Field(description="percentile-rank distance to (50, 50, 50)")
    mean: AveragedStats
    median: AveragedStats
    member_error_nm: list[float | None] = Field(description="each averaged profile's own error")
    member_median_error_nm: list[float | None] = Field(
        description="running median of the members' own errors")
    reference_total_cn2dh: float = Field(description="Σ J the median profiles are scaled to")


class CompressedProfile(_Out):
    id: str
    error_nm: list[float | None] = Field(description="the profile's error compressed to each N")
    full_nm: float | None = Field(description="its error uncompressed")


class CompressionResult(_Out):
    database: str
    asterism_arcmin: float
    method: str
    n_layers: list[int]
    percentiles_nm: dict[str, list[float | None]] = Field(
        description="10/50/90 % error over the sample, per N, keyed '10', '50', '90'")
    ratio_percentiles: dict[str, list[float | None]] = Field(
        description="percentiles of error(N) / error(uncompressed), per N")
    full_nm: list[float | None] = Field(description="10/50/90 % of the uncompressed errors")
    sample_size: int
    n_database: int
    seed: int
    elapsed_s: float
    profile: CompressedProfile | None = Field(
        default=None, description="the profile asked for with ``profile``, compressed the same way")


class LayerGroupCost(_Out):
    label: str
    lo_m: float
    hi_m: F = Field(description="None: no upper end (the highest group)")
    cn2_share: F
    without_nm: list[F] = Field(description="Total error with the group removed, per asterism")
    alone_nm: list[F] = Field(description="Total error of the group alone, per asterism")
    cost_nm2: list[F] = Field(description="σ²(full) − σ²(without the group), nm², per asterism")


class ExplainResult(_Analysis):
    """``GET /databases/{db}/profiles/{id}/explain``: what each altitude range costs a profile."""

    id: str
    asterisms_arcmin: list[F]
    full_nm: list[F]
    groups: list[LayerGroupCost]


class PaperFitItem(_Out):
    id: str
    name: str
    kind: str = Field(description="'profile' or the comparison kind ('eso35', 'category', ...)")
    total_nm: list[F]
    alpha: F
    beta: F
    sigma0_nm2: F
    misfit: F
    fails: bool
    model_nm: list[F]


class PaperScalingFitResult(_Analysis):
    """``GET /databases/{db}/scaling-fit``: σ² = α Θ^β + σ0² fitted in nm² over a range."""

    asterisms_arcmin: list[F]
    fit_range_arcmin: list[float]
    tolerance: float
    items: list[PaperFitItem]


class SelectedOut(_Out):
    id: str
    total_nm: float = Field(description="The profile's own error: computed, not estimated")
    percentile: float = Field(description="Its percentile rank (0-100), estimated from the sample")
    percentile_se: float = Field(description="Standard error of that estimate (percentage points)")


class WhatIfSampleOut(_Analysis):
    """The what-if's answer while a slider moves: a stratified sample's errors, labelled as a
    sample; on a database no larger than the sample asked, every profile's (nothing estimated)."""

    system: SystemModel
    asterism_arcmin: float
    sample: bool = Field(description="True when these are a sample's errors and the median and "
                         "percentile are estimates; false when every profile of the database was "
                         "evaluated (standard errors 0)")
    n_sample: int
    n_database: int
    stratified_by: str = Field(description="What the strata are cut along")
    ids: list[str]
    total_nm: list[float]
    r0_m: list[float]
    median_nm: float
    median_se_nm: float = Field(description="Standard error of the median estimate, nm")
    selected: SelectedOut | None
    elapsed_s: float


class TrackOut(_Analysis):
    """The percentile track: one profile's error and percentile rank over the whole database."""

    profile: str
    system: SystemModel
    diameters_arcmin: list[float]
    total_nm: list[float] = Field(description="The profile's error at each diameter")
    percentile: list[float] = Field(description="Its percentile rank over the whole database")
    database_p10_nm: list[float]
    database_median_nm: list[float]
    database_p90_nm: list[float]
    n_database: int
    elapsed_s: float


class TipTopBudgetOut(BaseModel):
    """TipTop's budget for one science direction (on axis), errors in nm rms, with tomoscope's
    own figures for the same profile and system (:func:`tomoscope.service.tiptop.run_ini`,
    :func:`~tomoscope.service.tiptop.profile_budget`)."""

    model_config = ConfigDict(extra="forbid")

    science_wavelength_m: float
    fitting_nm: float
    aliasing_nm: float
    spatio_temporal_nm: float
    servo_lag_nm: float
    tomography_nm: float
    noise_nm: float
    total_nm: float
    strehl_marechal: float = Field(description="exp(−(2π total/λ)²): the Strehl of the whole "
                                   "budget at the science wavelength")
    strehl_psf: float | None = Field(description="Peak of TipTop's PSF over the "
                                     "diffraction-limited one")
    fwhm_mas: float | None
    ee_fraction: float | None = Field(description="Energy of TipTop's PSF within "
                                      "ee_radius_mas of its centre")
    ee_radius_mas: float
    psf_pixel_mas: float | None = None
    psf_size: int | None = None
    psd_step_m1: float | None = None
    tiptop_version: str | None = None
    seconds: float = 0.0
    tomoscope: dict[str, Any] = Field(default_factory=dict, description="tomoscope's own "
                                      "figures for the same profile and system")
