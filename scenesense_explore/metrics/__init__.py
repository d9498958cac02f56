"""Metrics: coverage, pauses, collisions and prediction quality, shared by every method."""

from scenesense_explore.metrics.coverage import CoverageTracker, observable_mask
from scenesense_explore.metrics.episode import COVERAGE_LEVELS, EpisodeRecorder, stop_and_go

__all__ = [
    "COVERAGE_LEVELS",
    "CoverageTracker",
    "EpisodeRecorder",
    "observable_mask",
    "stop_and_go",
]
