"""The House record that every downstream room consumes, and its split rule."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenesense_explore.houses.geometry import Box, TriangleMesh
from scenesense_explore.houses.groundtruth import GroundTruth

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class Room:
    """A named room and its interior floor rectangle (x0, y0, x1, y1) in metres."""

    name: str
    kind: str
    rect: tuple[float, float, float, float]

    @property
    def area(self) -> float:
        return (self.rect[2] - self.rect[0]) * (self.rect[3] - self.rect[1])


@dataclass
class House:
    """Geometry and ground truth of one house; z is up and the floor surface is at z = 0."""

    name: str
    mesh: TriangleMesh
    ground_truth: GroundTruth
    start_pose: np.ndarray  # (x, y, yaw) in metres and radians
    rooms: list[Room]
    boxes: list[Box] | None = None  # exact solid boxes (procedural houses only)
    seed: int | None = None
    source: Path | None = None  # mesh file this house was loaded from

    @property
    def floor_area(self) -> float:
        """Square metres of room floor (procedural) or of floor slab voxels (loaded meshes)."""
        if self.rooms:
            return float(sum(r.area for r in self.rooms))
        gt = self.ground_truth
        return float(gt.occupancy[:, :, gt.floor_layer].sum() * gt.voxel_size**2)


def split_of(seed: int) -> str:
    """Deterministic split of a procedural house seed: 80 % train, 10 % val, 10 % test."""
    if seed < 0:
        raise ValueError(f"house seeds are non-negative, got {seed}")
    r = seed % 10
    return "train" if r < 8 else ("val" if r == 8 else "test")


def seeds_for(split: str, count: int, start: int = 0) -> list[int]:
    """The first ``count`` house seeds at or after ``start`` that belong to ``split``."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    out, seed = [], start
    while len(out) < count:
        if split_of(seed) == split:
            out.append(seed)
        seed += 1
    return out
