"""Houses from 2-D floor plans, the format of the exploration literature's datasets (KTH,
HouseExpo): an occupancy image (PNG or .npy, dark = wall) or a HouseExpo JSON of the free
space's outline, extruded into walls on a floor slab under a ceiling.

Every wall pixel becomes solid from the floor to ``wall_height_m``; runs of wall pixels are
merged into boxes, so the ground truth is exact (``voxelize_boxes``) and the mesh stays small.
The plan is closed by a one-pixel wall along its border. ``write_floorplan`` goes the other
way: a house's boxes rasterised into such an image, so generated worlds load as plans too.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenesense_explore.houses.geometry import Box, boxes_to_mesh
from scenesense_explore.houses.groundtruth import TOUCH_EPS, voxelize_boxes
from scenesense_explore.houses.house import House
from scenesense_explore.houses.loading import HouseLoadError, start_in_largest_area

PLAN_FORMATS = (".png", ".npy", ".json")
WALL_COLOR, FLOOR_COLOR, CEILING_COLOR = (0.75, 0.74, 0.7), (0.55, 0.45, 0.35), (0.9, 0.9, 0.9)


@dataclass(frozen=True)
class FloorPlanConfig:
    """Metres, grey levels: ``pixel_size_m`` per plan pixel; pixels darker than
    ``occupied_below`` (0-255) are walls (a boolean .npy: True is a wall); HouseExpo JSON
    outlines are rasterised at ``pixel_size_m``."""

    pixel_size_m: float = 0.05
    wall_height_m: float = 2.5
    occupied_below: int = 128
    ceiling: bool = True
    voxel_size: float = 0.1

    def __post_init__(self) -> None:
        if not (np.isfinite(self.pixel_size_m) and self.pixel_size_m > 0):
            raise ValueError(f"pixel_size_m must be > 0 metres, got {self.pixel_size_m}")
        if not (np.isfinite(self.wall_height_m) and self.wall_height_m > 1.0):
            raise ValueError(f"wall_height_m must exceed the robot's 1 m, got {self.wall_height_m}")
        if not 0 < self.occupied_below <= 256:
            raise ValueError(f"occupied_below must be in 1..256, got {self.occupied_below}")


def read_plan(path: str | Path, config: FloorPlanConfig | None = None) -> np.ndarray:
    """(nx, ny) bool wall grid; index [i, j] is x = i, y = j pixels (image rows run down,
    so the image's top row is the largest y)."""
    cfg = config or FloorPlanConfig()
    path = Path(path)
    if not path.exists():
        raise HouseLoadError(path, "file not found")
    suffix = path.suffix.lower()
    if suffix not in PLAN_FORMATS:
        raise HouseLoadError(path, f"unknown floor-plan format {suffix!r}; use {PLAN_FORMATS}")
    try:
        if suffix == ".json":
            return _houseexpo_walls(json.loads(path.read_text()), cfg.pixel_size_m)
        if suffix == ".npy":
            image = np.load(path, allow_pickle=False)
        else:
            from PIL import Image

            with Image.open(path) as im:
                image = np.asarray(im.convert("L"))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise HouseLoadError(path, f"cannot read the floor plan: {exc}") from exc
    if image.ndim != 2 or min(image.shape) < 3:
        raise HouseLoadError(path, f"a floor plan is a 2-D image, got shape {image.shape}")
    walls = image.astype(bool) if image.dtype == bool else image < cfg.occupied_below
    return np.ascontiguousarray(walls[::-1].T)


def _houseexpo_walls(data: dict, pixel_size_m: float) -> np.ndarray:
    """Rasterise a HouseExpo JSON (``verts``: the outline of the free space, metres):
    outside the outline is wall."""
    from matplotlib.path import Path as Polygon

    verts = np.asarray(data["verts"], float)
    if verts.ndim != 2 or verts.shape[1] != 2 or len(verts) < 3:
        raise ValueError("'verts' must be a list of at least 3 [x, y] points")
    lo = verts.min(axis=0) - 2 * pixel_size_m
    n = np.ceil((verts.max(axis=0) + 2 * pixel_size_m - lo) / pixel_size_m).astype(int)
    gx, gy = np.meshgrid(np.arange(n[0]), np.arange(n[1]), indexing="ij")
    centers = lo + (np.stack([gx.ravel(), gy.ravel()], axis=1) + 0.5) * pixel_size_m
    inside = Polygon(verts).contains_points(centers).reshape(n)
    return ~inside


def wall_boxes(walls: np.ndarray, pixel_size_m: float, height_m: float) -> list[Box]:
    """Merge wall pixels into boxes: runs along x in each column of y, then equal runs in
    consecutive y into one rectangle."""
    open_runs: dict[tuple[int, int], int] = {}  # (x0, x1) -> first y
    rects = []
    ny = walls.shape[1]
    for j in range(ny + 1):
        runs = set(_runs(walls[:, j])) if j < ny else set()
        for run in list(open_runs):
            if run not in runs:
                rects.append((*run, open_runs.pop(run), j))
        for run in runs:
            open_runs.setdefault(run, j)
    s = pixel_size_m
    return [
        Box((x0 * s, y0 * s, 0.0), (x1 * s, y1 * s, height_m), WALL_COLOR, "wall")
        for x0, x1, y0, y1 in rects
    ]


def _runs(line: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    padded = np.concatenate([[False], line, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def house_from_floorplan(
    path: str | Path,
    config: FloorPlanConfig | None = None,
    robot_radius: float = 0.25,
    robot_height: float = 1.0,
) -> House:
    """A closed house from a floor plan: walls extruded from the floor (z = 0) to the wall
    height, a floor slab one voxel thick, a ceiling unless ``config.ceiling`` is off; the
    start pose is the most open spot of the largest area a robot of ``robot_radius`` can
    reach (as for meshes)."""
    cfg = config or FloorPlanConfig()
    path = Path(path)
    walls = read_plan(path, cfg).copy()
    walls[[0, -1], :] = walls[:, [0, -1]] = True  # close the plan along its border
    if walls.all():
        raise HouseLoadError(path, "has no free space (every pixel is a wall)")
    size = np.array(walls.shape) * cfg.pixel_size_m
    boxes = wall_boxes(walls, cfg.pixel_size_m, cfg.wall_height_m)
    boxes.append(Box((0.0, 0.0, -cfg.voxel_size), (*size, 0.0), FLOOR_COLOR, "floor"))
    if cfg.ceiling:
        top = (*size, cfg.wall_height_m + cfg.voxel_size)
        boxes.append(Box((0.0, 0.0, cfg.wall_height_m), top, CEILING_COLOR, "ceiling"))
    gt = voxelize_boxes(boxes, cfg.voxel_size)
    start = start_in_largest_area(gt, robot_radius, robot_height, path)
    return House(path.stem, boxes_to_mesh(boxes), gt, start, rooms=[], boxes=boxes, source=path)


def write_floorplan(
    house: House,
    path: str | Path,
    pixel_size_m: float = 0.05,
    height_m: float = 1.0,
    walls_only: bool = False,
) -> Path:
    """Write a house with boxes (procedural or from a plan) as a floor-plan PNG that
    ``house_from_floorplan`` reads back at ``pixel_size_m``: a pixel is dark (0) where a
    solid standing below ``height_m`` (default: the robot's height, so what blocks the
    robot) overlaps it by more than 0.1 mm, white (255) elsewhere; ``walls_only`` leaves
    furniture out, as the literature's plans do. Pixel (0, 0)'s corner is the house's point
    (floor(x0 / v) * v, floor(y0 / v) * v) for its voxel size v, so reloaded plans keep the
    voxel lattice."""
    if house.boxes is None:
        raise ValueError(f"{house.name} has no boxes to draw (a loaded mesh); use its ground truth")
    if not (np.isfinite(pixel_size_m) and pixel_size_m > 0):
        raise ValueError(f"pixel_size_m must be > 0 metres, got {pixel_size_m}")
    solids = [
        b
        for b in house.boxes
        if b.kind not in ("floor", "ceiling")
        and b.lo[2] < height_m - TOUCH_EPS
        and b.hi[2] > TOUCH_EPS
        and (b.kind == "wall" or not walls_only)
    ]
    floor = [b for b in house.boxes if b.kind == "floor"] or house.boxes
    v = house.ground_truth.voxel_size
    lo = np.floor(np.min([b.lo[:2] for b in floor], axis=0) / v) * v
    hi = np.max([b.hi[:2] for b in floor], axis=0)
    shape = np.ceil((hi - lo) / pixel_size_m - 1e-9).astype(int)
    walls = np.zeros(shape, dtype=bool)
    for b in solids:
        i0 = np.floor((np.asarray(b.lo[:2]) - lo + TOUCH_EPS) / pixel_size_m).astype(int)
        i1 = np.floor((np.asarray(b.hi[:2]) - lo - TOUCH_EPS) / pixel_size_m).astype(int) + 1
        walls[max(i0[0], 0) : i1[0], max(i0[1], 0) : i1[1]] = True
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.where(walls.T[::-1], 0, 255).astype(np.uint8)).save(path)
    return path
