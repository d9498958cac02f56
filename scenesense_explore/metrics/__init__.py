"""Metrics: coverage, pauses, collisions and prediction quality, shared by every method."""

from scenesense_explore.metrics.coverage import CoverageTracker, observable_mask

__all__ = ["CoverageTracker", "observable_mask"]
