"""The answers of the analyses (DESIGN.md section 5), typed: the one definition of their JSON.

Each analysis' ``to_dict()`` is validated against its model here (unknown fields are refused, so
a change of an analysis shows up in the tests, not in a client). ``None`` stands for NaN.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

F = float | None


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
    kind: Literal["total", "tomography", "noise"]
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
