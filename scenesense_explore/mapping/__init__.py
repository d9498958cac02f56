"""Mapping: the running 3D occupancy map (occupied / free / unknown), its local crops, and
the predicted layer of what it has not observed yet."""

from scenesense_explore.mapping.occupancy import (
    FREE,
    OCCUPIED,
    PAPER_CROP_SHAPE,
    UNKNOWN,
    IntegrationStats,
    MapConfig,
    NoiseHandling,
    OccupancyMap,
    column_states,
)
from scenesense_explore.mapping.predicted import Costmap2D, PredictedLayer

__all__ = [
    "FREE",
    "OCCUPIED",
    "PAPER_CROP_SHAPE",
    "UNKNOWN",
    "Costmap2D",
    "IntegrationStats",
    "MapConfig",
    "NoiseHandling",
    "OccupancyMap",
    "PredictedLayer",
    "column_states",
]
