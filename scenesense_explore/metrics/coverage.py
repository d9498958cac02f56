"""Exploration coverage against ground truth: the share of observable space seen so far."""

from __future__ import annotations

import numba
import numpy as np
from scipy import ndimage

from scenesense_explore.houses.groundtruth import GroundTruth


def observable_mask(
    gt: GroundTruth, max_height: float = 2.3, reachable: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(observable voxels, floor cells) of a house.

    Observable voxels are the air inside the house (free voxels above its floor slab, up to
    ``max_height`` metres) and the solid voxels that face that air (6-neighbours): what a
    camera moving through the house can see. With ``reachable`` (2-D cells the robot's
    centre can reach), only the air connected to the air above those cells counts, so
    sealed rooms and space outside the robot's reach are not asked to be seen. Floor cells
    (2-D) are floor-slab voxels under that air: the floor area exploration papers report.
    """
    occ = gt.occupancy
    k_floor = gt.floor_layer
    k_top = min(occ.shape[2], int(np.ceil((max_height - gt.origin[2]) / gt.voxel_size - 1e-6)))
    has_floor = occ[:, :, k_floor]
    air = np.zeros_like(occ)
    air[:, :, k_floor + 1 : k_top] = ~occ[:, :, k_floor + 1 : k_top] & has_floor[:, :, None]
    six = ndimage.generate_binary_structure(3, 1)
    if reachable is not None:
        labels, _ = ndimage.label(air, six)
        touched = np.unique(labels[:, :, k_floor + 1][reachable])
        air = np.isin(labels, touched[touched > 0])
    near_air = ndimage.binary_dilation(air, six)
    surface = occ & near_air
    surface[:, :, k_top:] = False
    floor_cells = has_floor & air[:, :, k_floor + 1]
    return air | surface, floor_cells


def reachable_cells(
    gt: GroundTruth, start_xy: np.ndarray, robot_radius: float, robot_height: float
) -> np.ndarray:
    """(nx, ny) cells a robot of this physical radius can reach from ``start_xy`` (the
    connected navigable area holding the start, or the nearest one)."""
    labels, _ = ndimage.label(gt.navigable(robot_radius, robot_height))
    return _component(gt, labels, start_xy)


def _component(gt: GroundTruth, labels: np.ndarray, start_xy: np.ndarray) -> np.ndarray:
    """The labelled navigable area holding ``start_xy``, or the nearest one."""
    if not labels.any():
        return labels > 0
    i, j = gt.index_of(np.array([start_xy[0], start_xy[1], 0.0]))[:2]
    inside = 0 <= i < labels.shape[0] and 0 <= j < labels.shape[1]
    if not (inside and labels[i, j]):
        cells = np.argwhere(labels)
        i, j = cells[np.argmin(np.hypot(*(cells - [i, j]).T))]
    return labels == labels[i, j]


@numba.njit(cache=True)
def _mark_observed(
    keys, key_lo, observable, observed, floor_cells, k_floor, column_seen, k_band
):  # pragma: no cover
    """Mark the observable voxels among ``keys`` not yet observed; returns how many, how
    many of them are floor-slab voxels, and how many floor cells became explored (a column
    counts once any observable voxel from the slab up to layer ``k_band`` is observed)."""
    seen = floor = area = 0
    sx, sy, sz = observable.shape
    for n in range(keys.shape[0]):
        i, j, k = keys[n, 0] - key_lo[0], keys[n, 1] - key_lo[1], keys[n, 2] - key_lo[2]
        if not (0 <= i < sx and 0 <= j < sy and 0 <= k < sz):
            continue
        if observable[i, j, k] and not observed[i, j, k]:
            observed[i, j, k] = True
            seen += 1
            floor += k == k_floor and floor_cells[i, j]
            if k <= k_band and floor_cells[i, j] and not column_seen[i, j]:
                column_seen[i, j] = True
                area += 1
    return seen, floor, area


class CoverageTracker:
    """Counts observed observable voxels (3-D coverage) and explored floor cells (2-D
    coverage) as a map reports newly observed voxel keys.

    Given the robot's ``robot_radius`` and ``robot_height`` (metres), observable space is
    what is connected to the area the robot can reach from the start of each episode
    (computed once per reachable area); without them, all the air above any floor.
    """

    def __init__(
        self,
        gt: GroundTruth,
        max_height: float = 2.3,
        robot_radius: float | None = None,
        robot_height: float | None = None,
    ) -> None:
        self.gt, self.max_height = gt, max_height
        self.robot = None if robot_radius is None else (robot_radius, robot_height or 1.0)
        self.voxel_size = gt.voxel_size
        self.key_lo = np.round(gt.origin / gt.voxel_size).astype(np.int64)
        self._k_floor = gt.floor_layer
        band_top = (self.robot[1] if self.robot else 1.0) - gt.origin[2]
        self._k_band = int(np.ceil(band_top / gt.voxel_size - 1e-6)) - 1
        self._masks: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        # the robot's navigable areas, labelled once per house (resets only look them up)
        self._areas = None if self.robot is None else ndimage.label(gt.navigable(*self.robot))[0]
        self._use(None)
        self.reset()

    def _use(self, reachable: np.ndarray | None) -> None:
        key = b"all" if reachable is None else np.packbits(reachable).tobytes()
        if key not in self._masks:
            self._masks[key] = observable_mask(self.gt, self.max_height, reachable)
        self.observable, self.floor_cells = self._masks[key]
        self.reachable = reachable
        self.total = int(self.observable.sum())
        self.area_total = int(self.floor_cells.sum())

    def reset(self, start_xy: np.ndarray | None = None) -> None:
        """Forget everything observed (a new episode in the same house), starting at
        ``start_xy`` (which picks the reachable area, when the tracker knows the robot)."""
        if self._areas is not None and start_xy is not None:
            self._use(_component(self.gt, self._areas, start_xy))
        self.observed = np.zeros_like(self.observable)
        self.column_seen = np.zeros_like(self.floor_cells)
        self.count = self.floor_count = self.area_count = 0

    def update(self, new_keys: np.ndarray) -> int:
        """Record newly observed voxel keys (N, 3); returns how many were observable."""
        keys = np.ascontiguousarray(new_keys, dtype=np.int64).reshape(-1, 3)
        seen, floor, area = _mark_observed(
            keys,
            self.key_lo,
            self.observable,
            self.observed,
            self.floor_cells,
            self._k_floor,
            self.column_seen,
            self._k_band,
        )
        self.count += seen
        self.floor_count += floor
        self.area_count += area
        return seen

    @property
    def fraction(self) -> float:
        """Observed share of the observable voxels (3-D coverage), 0..1."""
        return self.count / max(1, self.total)

    @property
    def area_fraction(self) -> float:
        """Explored share of the floor cells (2-D coverage), 0..1."""
        return self.area_count / max(1, self.area_total)

    @property
    def floor_area_m2(self) -> float:
        """Observed floor-slab area in square metres."""
        return self.floor_count * self.voxel_size**2

    @property
    def reachable_floor_m2(self) -> float:
        """The floor area that counts for 2-D coverage, in square metres."""
        return self.area_total * self.voxel_size**2
