"""Collision checking of the robot's cylinder against map voxels with python-fcl.

Obstacle voxels in the robot's height band are merged into disjoint boxes (exactly the same
union) and registered in an fcl dynamic AABB tree; each query moves one fcl cylinder.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import fcl
import numpy as np

from scenesense_explore.houses.groundtruth import greedy_boxes
from scenesense_explore.mapping import OCCUPIED, UNKNOWN, OccupancyMap

POLICIES = ("conservative", "optimistic")


@dataclass
class BandGrid:
    """Map states in the robot's height band over the map's allocated block."""

    states: np.ndarray  # (nx, ny, nz) int8
    key_lo: np.ndarray  # (3,) key of states[0, 0, 0]
    voxel_size: float

    @property
    def bounds_xy(self) -> np.ndarray:
        """(2, 2) world bounds (min and max x, y)."""
        lo = self.key_lo[:2] * self.voxel_size
        return np.stack([lo, lo + np.array(self.states.shape[:2]) * self.voxel_size])

    def column_index(self, xy: np.ndarray) -> np.ndarray:
        return (
            np.floor(np.asarray(xy)[..., :2] / self.voxel_size).astype(np.int64) - self.key_lo[:2]
        )

    def column_center(self, ij: np.ndarray) -> np.ndarray:
        return (np.asarray(ij) + self.key_lo[:2] + 0.5) * self.voxel_size


def band_grid(occ_map: OccupancyMap, z_min: float, z_max: float, margin: int = 2) -> BandGrid:
    """States of the voxels overlapping heights z_min..z_max over the allocated block."""
    lo, hi = occ_map.bounds_keys
    v = occ_map.voxel_size
    k0 = int(np.floor(z_min / v))
    k1 = int(np.ceil(z_max / v))
    first = np.array([lo[0] - margin, lo[1] - margin, k0])
    shape = (int(hi[0] - lo[0]) + 2 * margin, int(hi[1] - lo[1]) + 2 * margin, k1 - k0)
    return BandGrid(occ_map.crop_keys(first, shape), first, v)


def known_columns(band: np.ndarray, swept: np.ndarray | None = None) -> np.ndarray:
    """(nx, ny) columns with at least one observed voxel in the band, or where the robot's
    body has been (``swept``): a camera cannot see the floor right around its own base, so
    planners reason about columns of the band, as 2.5-D exploration planners do."""
    known = (band != UNKNOWN).any(axis=2)
    return known | swept if swept is not None else known


def obstacle_voxels(band: np.ndarray, policy: str, swept: np.ndarray | None = None) -> np.ndarray:
    """Band voxels the robot must not touch: every occupied voxel (in 3-D, so the robot fits
    under a table only if it is low enough) and, when ``conservative``, the full height of
    every column with no observation at all. ``optimistic`` treats unknown space as free."""
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    obstacles = band == OCCUPIED
    if policy == "conservative":
        obstacles = obstacles | ~known_columns(band, swept)[:, :, None]
    return obstacles


def segment_clear(
    is_free: Callable[[float, float], bool], a: np.ndarray, b: np.ndarray, step: float = 0.05
) -> bool:
    """``is_free`` at every position along a straight segment, sampled every ``step`` metres
    (both ends included)."""
    a, b = np.asarray(a[:2], float), np.asarray(b[:2], float)
    n = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
    return all(is_free(*((1 - t) * a + t * b)) for t in np.linspace(0.0, 1.0, n + 1))


class FclCollisionChecker:
    """Is a vertical cylinder of ``radius`` spanning heights z0..z1 clear of the obstacle
    voxels? Built from a (nx, ny, nz) obstacle grid whose voxel (0, 0, 0) has key ``key_lo``."""

    def __init__(
        self,
        obstacles: np.ndarray,
        key_lo: np.ndarray,
        voxel_size: float,
        radius: float,
        z_range: tuple[float, float],
    ) -> None:
        self.radius = radius
        self.z_center = (z_range[0] + z_range[1]) / 2
        self.boxes = greedy_boxes(np.ascontiguousarray(obstacles))
        objects = []
        v = voxel_size
        for i0, j0, k0, i1, j1, k1 in self.boxes:
            lo = (np.array([i0, j0, k0]) + key_lo) * v
            size = np.array([i1 - i0, j1 - j0, k1 - k0]) * v
            objects.append(fcl.CollisionObject(fcl.Box(*size), fcl.Transform(lo + size / 2)))
        self._objects = objects  # keep the geometry alive for the manager
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        if objects:
            self._manager.registerObjects(objects)
        self._manager.setup()
        # A micrometre off each end: voxels that only touch the cylinder's end faces (the
        # layer just above the robot's head) do not count as contact.
        height = z_range[1] - z_range[0] - 2e-6
        self._robot = fcl.CollisionObject(fcl.Cylinder(radius, height), fcl.Transform())
        self._request = fcl.CollisionRequest(num_max_contacts=1)
        self._position = np.zeros(3)

    def is_free(self, x: float, y: float) -> bool:
        """True when the cylinder centred at (x, y) touches no obstacle voxel."""
        if not self._objects:
            return True
        self._position[:] = (x, y, self.z_center)
        self._robot.setTranslation(self._position)
        data = fcl.CollisionData(request=self._request)
        self._manager.collide(self._robot, data, fcl.defaultCollisionCallback)
        return not data.result.is_collision

    def segment_free(self, a: np.ndarray, b: np.ndarray, step: float = 0.05) -> bool:
        return segment_clear(self.is_free, a, b, step)

    def path_free(self, path: np.ndarray, step: float = 0.05) -> bool:
        return all(self.segment_free(a, b, step) for a, b in itertools.pairwise(path))
