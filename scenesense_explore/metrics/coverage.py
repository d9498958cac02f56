"""Exploration coverage against ground truth: the share of observable space seen so far."""

from __future__ import annotations

import numba
import numpy as np
from scipy import ndimage

from scenesense_explore.houses.groundtruth import GroundTruth


def observable_mask(gt: GroundTruth, max_height: float = 2.3) -> tuple[np.ndarray, np.ndarray]:
    """(observable voxels, floor cells) of a house.

    Observable voxels are the air inside the house (free voxels above its floor slab, up to
    ``max_height`` metres) and the solid voxels that face that air (6-neighbours): what a
    camera moving through the house can see. Floor cells (2-D) are floor-slab voxels with air
    directly above them, the floor area that exploration papers report in m².
    """
    occ = gt.occupancy
    k_floor = gt.floor_layer
    k_top = min(occ.shape[2], int(np.ceil((max_height - gt.origin[2]) / gt.voxel_size - 1e-6)))
    has_floor = occ[:, :, k_floor]
    air = np.zeros_like(occ)
    air[:, :, k_floor + 1 : k_top] = ~occ[:, :, k_floor + 1 : k_top] & has_floor[:, :, None]
    near_air = ndimage.binary_dilation(air, ndimage.generate_binary_structure(3, 1))
    surface = occ & near_air
    surface[:, :, k_top:] = False
    floor_cells = has_floor & air[:, :, k_floor + 1]
    return air | surface, floor_cells


@numba.njit(cache=True)
def _mark_observed(keys, key_lo, observable, observed, floor_cells, k_floor):  # pragma: no cover
    """Mark the observable voxels among ``keys`` not yet observed; returns how many, and how
    many of them are floor cells."""
    seen = floor = 0
    sx, sy, sz = observable.shape
    for n in range(keys.shape[0]):
        i, j, k = keys[n, 0] - key_lo[0], keys[n, 1] - key_lo[1], keys[n, 2] - key_lo[2]
        if not (0 <= i < sx and 0 <= j < sy and 0 <= k < sz):
            continue
        if observable[i, j, k] and not observed[i, j, k]:
            observed[i, j, k] = True
            seen += 1
            floor += k == k_floor and floor_cells[i, j]
    return seen, floor


class CoverageTracker:
    """Counts observed observable voxels as a map reports newly observed voxel keys."""

    def __init__(self, gt: GroundTruth, max_height: float = 2.3) -> None:
        self.observable, self.floor_cells = observable_mask(gt, max_height)
        self.voxel_size = gt.voxel_size
        self.key_lo = np.round(gt.origin / gt.voxel_size).astype(np.int64)
        self.total = int(self.observable.sum())
        self._k_floor = gt.floor_layer
        self.reset()

    def reset(self) -> None:
        """Forget everything observed (a new episode in the same house)."""
        self.observed = np.zeros_like(self.observable)
        self.count = 0
        self.floor_count = 0

    def update(self, new_keys: np.ndarray) -> int:
        """Record newly observed voxel keys (N, 3); returns how many were observable."""
        keys = np.ascontiguousarray(new_keys, dtype=np.int64).reshape(-1, 3)
        seen, floor = _mark_observed(
            keys, self.key_lo, self.observable, self.observed, self.floor_cells, self._k_floor
        )
        self.count += seen
        self.floor_count += floor
        return seen

    @property
    def fraction(self) -> float:
        """Observed share of the observable voxels, 0..1."""
        return self.count / max(1, self.total)

    @property
    def floor_area_m2(self) -> float:
        """Observed floor area in square metres."""
        return self.floor_count * self.voxel_size**2
