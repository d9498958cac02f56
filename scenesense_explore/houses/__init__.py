"""Houses: procedural floor plans, real meshes, and their ground-truth occupancy."""

from pathlib import Path

from scenesense_explore.houses.geometry import Box, TriangleMesh, boxes_to_mesh
from scenesense_explore.houses.groundtruth import GroundTruth, voxelize_boxes, voxelize_mesh
from scenesense_explore.houses.house import SPLITS, House, Room, seeds_for, split_of
from scenesense_explore.houses.loading import (
    MESH_FORMATS,
    HouseLoadError,
    export_mesh,
    house_from_mesh,
    load_mesh,
)
from scenesense_explore.houses.procedural import HouseConfig, generate_house


def make_house(spec: int | str | Path | House, **mesh_options) -> House:
    """A house from a seed (int or digit string), a mesh path, or a House (returned as is)."""
    if isinstance(spec, House):
        return spec
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return generate_house(int(spec))
    return house_from_mesh(spec, **mesh_options)


__all__ = [
    "MESH_FORMATS",
    "SPLITS",
    "Box",
    "GroundTruth",
    "House",
    "HouseConfig",
    "HouseLoadError",
    "Room",
    "TriangleMesh",
    "boxes_to_mesh",
    "export_mesh",
    "generate_house",
    "house_from_mesh",
    "load_mesh",
    "make_house",
    "seeds_for",
    "split_of",
    "voxelize_boxes",
    "voxelize_mesh",
]
