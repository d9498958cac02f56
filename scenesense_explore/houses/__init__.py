"""Houses: procedural floor plans, real meshes, and their ground-truth occupancy."""

from pathlib import Path

from scenesense_explore.houses.floorplan import (
    PLAN_FORMATS,
    FloorPlanConfig,
    house_from_floorplan,
)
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
from scenesense_explore.houses.procedural import (
    GENERATORS,
    HouseConfig,
    generate_house,
    generator_config,
    parse_generator_spec,
)

MESH_OPTIONS = ("up_axis", "unit_scale", "allow_non_manifold")
PLAN_OPTIONS = ("pixel_size_m", "wall_height_m", "occupied_below", "ceiling")
GENERATOR_OPTIONS = ("generator",)
HOUSE_OPTIONS = MESH_OPTIONS + PLAN_OPTIONS + GENERATOR_OPTIONS


def is_generator_spec(spec: object) -> bool:
    """Whether a house spec names a generator and a seed (``office:7``) rather than a file."""
    return (
        isinstance(spec, str)
        and ":" in spec
        and Path(spec).suffix.lower() not in PLAN_FORMATS + MESH_FORMATS
    )


def make_house(spec: int | str | Path | House, **options) -> House:
    """A house from a seed (int or digit string), a generator and seed (``office:7``), a
    mesh path, a floor plan (.png, .npy, HouseExpo .json) or a House (returned as is).
    ``options`` are ``HOUSE_OPTIONS``: those of meshes apply to meshes, those of floor plans
    to floor plans, ``generator`` (a ``GENERATORS`` name) to seeds."""
    unknown = set(options) - set(HOUSE_OPTIONS)
    if unknown:
        raise ValueError(f"unknown house options {sorted(unknown)}; known: {HOUSE_OPTIONS}")
    if isinstance(spec, House):
        return spec
    generator = options.get("generator")
    if generator is not None:
        generator_config(generator)  # a clear error for an unknown name
    if is_generator_spec(spec):
        name, seed = parse_generator_spec(spec)
        if generator not in (None, name):
            raise ValueError(f"house {spec!r} names generator {name!r}, options {generator!r}")
        return generate_house(seed, GENERATORS[name])
    if isinstance(spec, int) or (isinstance(spec, str) and spec.isdigit()):
        return generate_house(int(spec), generator_config(generator or "default"))
    suffix = Path(spec).suffix.lower()
    if suffix not in PLAN_FORMATS + MESH_FORMATS:
        raise HouseLoadError(
            spec,
            f"unknown format {suffix!r}: meshes are {MESH_FORMATS}, floor plans {PLAN_FORMATS}",
        )
    if suffix in PLAN_FORMATS:
        plan = {k: v for k, v in options.items() if k in PLAN_OPTIONS}
        return house_from_floorplan(spec, FloorPlanConfig(**plan))
    return house_from_mesh(spec, **{k: v for k, v in options.items() if k in MESH_OPTIONS})


__all__ = [
    "GENERATORS",
    "GENERATOR_OPTIONS",
    "HOUSE_OPTIONS",
    "MESH_FORMATS",
    "MESH_OPTIONS",
    "PLAN_FORMATS",
    "PLAN_OPTIONS",
    "SPLITS",
    "Box",
    "FloorPlanConfig",
    "GroundTruth",
    "House",
    "HouseConfig",
    "HouseLoadError",
    "Room",
    "TriangleMesh",
    "boxes_to_mesh",
    "export_mesh",
    "generate_house",
    "generator_config",
    "house_from_floorplan",
    "house_from_mesh",
    "is_generator_spec",
    "load_mesh",
    "make_house",
    "parse_generator_spec",
    "seeds_for",
    "split_of",
    "voxelize_boxes",
    "voxelize_mesh",
]
