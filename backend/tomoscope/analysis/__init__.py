"""The analyses of docs/analyses.md on in-memory arrays: pure functions returning small,
JSON-serialisable results (every result has ``to_dict()``)."""

from tomoscope.analysis.comparison import (
    CategoryThresholds,
    ClusterResult,
    ComparisonCandidate,
    ComparisonTable,
    category_masks,
    category_means,
    comparison_candidates,
    comparison_table,
    eso35_candidates,
    shape_clusters,
)
from tomoscope.analysis.distribution import (
    DistributionSummary,
    LognormalFit,
    bootstrap_percentile_ci,
    error_distribution,
    histogram,
    lognormal_fit,
    quartiles,
    summarize,
)

__all__ = [
    "CategoryThresholds",
    "ClusterResult",
    "ComparisonCandidate",
    "ComparisonTable",
    "DistributionSummary",
    "LognormalFit",
    "bootstrap_percentile_ci",
    "category_masks",
    "category_means",
    "comparison_candidates",
    "comparison_table",
    "error_distribution",
    "eso35_candidates",
    "histogram",
    "lognormal_fit",
    "quartiles",
    "shape_clusters",
    "summarize",
]
