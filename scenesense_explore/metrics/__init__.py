"""Metrics: coverage, coverage after time and path-length budgets, pauses, stops, clearance,
collisions, prediction quality and bootstrap confidence intervals, shared by every method."""

from scenesense_explore.metrics.budget import (
    BUDGET_PATHS_M,
    BUDGET_PATHS_M_PER_100M2,
    BUDGET_TIMES_S,
    BUDGET_TIMES_S_PER_100M2,
    COMPLETION_LEVEL,
    budget_figures,
    budget_keys,
    coverage_after,
    coverage_auc,
)
from scenesense_explore.metrics.clearance import body_clearance
from scenesense_explore.metrics.coverage import CoverageTracker, observable_mask
from scenesense_explore.metrics.episode import (
    COVERAGE_LEVELS,
    EpisodeRecorder,
    stop_and_go,
    stop_durations,
)
from scenesense_explore.metrics.stats import (
    bootstrap_mean_ci,
    paired_difference_ci,
    paired_ratio_ci,
)

__all__ = [
    "BUDGET_PATHS_M",
    "BUDGET_PATHS_M_PER_100M2",
    "BUDGET_TIMES_S",
    "BUDGET_TIMES_S_PER_100M2",
    "COMPLETION_LEVEL",
    "COVERAGE_LEVELS",
    "CoverageTracker",
    "EpisodeRecorder",
    "body_clearance",
    "bootstrap_mean_ci",
    "budget_figures",
    "budget_keys",
    "coverage_after",
    "coverage_auc",
    "observable_mask",
    "paired_difference_ci",
    "paired_ratio_ci",
    "stop_and_go",
    "stop_durations",
]
