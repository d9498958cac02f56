"""Mapping: the running 3D occupancy map (occupied / free / unknown) and its local crops."""

from scenesense_explore.mapping.occupancy import (
    FREE,
    OCCUPIED,
    PAPER_CROP_SHAPE,
    UNKNOWN,
    IntegrationStats,
    MapConfig,
    OccupancyMap,
    column_states,
)

__all__ = [
    "FREE",
    "OCCUPIED",
    "PAPER_CROP_SHAPE",
    "UNKNOWN",
    "IntegrationStats",
    "MapConfig",
    "OccupancyMap",
    "column_states",
]
