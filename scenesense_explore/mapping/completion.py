"""Trivial completions of a local crop's unknown voxels: the baselines any learned predictor
must beat, and the ``heuristic`` prediction source the planner can use.

Every rule keeps the observed voxels as they are and fills the unknown ones; the crop's
layer 0 is the floor slab (as in the predictor's windows). Each takes a batch
(N, nx, ny, nz) or a single (nx, ny, nz) crop of map states and returns occupancy (bool).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from scenesense_explore.mapping.occupancy import FREE, OCCUPIED, UNKNOWN

FURNITURE_HEIGHT_LAYERS = 13  # an obstacle observed above 1.2 m (layer 13) is a wall


def unknown_is_empty(crop: np.ndarray) -> np.ndarray:
    """The running map: only what was observed occupied (the paper's baseline)."""
    return np.asarray(crop) == OCCUPIED


def unknown_is_occupied(crop: np.ndarray) -> np.ndarray:
    """The conservative planner's rule: everything not observed free is an obstacle."""
    return np.asarray(crop) != FREE


def floor_continues(crop: np.ndarray) -> np.ndarray:
    """The floor slab goes on under the unknown; the air above it is empty."""
    crop = np.asarray(crop)
    out = crop == OCCUPIED
    out[..., 0] |= crop[..., 0] == UNKNOWN
    return out


def walls_continue(crop: np.ndarray, reach: int = 10, min_run: int = 3) -> np.ndarray:
    """Floor continues; a column with an obstacle observed above furniture height is a wall
    to the top of the crop; a straight run of ``min_run`` wall columns continues for up to
    ``reach`` columns until a column with observed free space at wall height."""
    crop = np.asarray(crop)
    single = crop.ndim == 3
    batch = crop[None] if single else crop
    out = floor_continues(batch)
    unknown = batch == UNKNOWN
    high = batch[..., FURNITURE_HEIGHT_LAYERS:]
    walls = (high == OCCUPIED).any(axis=-1)
    blocked = (high == FREE).any(axis=-1)  # an opening was seen here
    lines = walls | _extend(walls, ~walls & ~blocked, reach, min_run)
    out[..., 1:] |= unknown[..., 1:] & lines[..., None]
    return out[0] if single else out


def heuristic(crop: np.ndarray, reach: int = 10, min_run: int = 3) -> np.ndarray:
    """The planner's heuristic source: floor continues; above any observed obstacle voxel
    the column stays occupied (walls go up); a straight run of ``min_run`` obstacle columns
    continues through mostly unknown columns for up to ``reach`` columns."""
    crop = np.asarray(crop)
    single = crop.ndim == 3
    batch = crop[None] if single else crop
    occupied, unknown = batch == OCCUPIED, batch == UNKNOWN
    out = floor_continues(batch)
    above = np.maximum.accumulate(occupied[..., 1:], axis=-1)  # occupied at or below
    out[..., 1:] |= unknown[..., 1:] & above
    walls = occupied[..., 1:].any(axis=-1)
    open_columns = ~walls & (unknown[..., 1:].mean(axis=-1) >= 0.5)
    out[..., 1:] |= unknown[..., 1:] & _extend(walls, open_columns, reach, min_run)[..., None]
    return out[0] if single else out


TRIVIAL_RULES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "unknown_is_empty": unknown_is_empty,
    "unknown_is_occupied": unknown_is_occupied,
    "floor_continues": floor_continues,
    "walls_continue": walls_continue,
    "heuristic": heuristic,
}


def _extend(walls: np.ndarray, open_columns: np.ndarray, reach: int, min_run: int) -> np.ndarray:
    """Columns in ``open_columns`` that continue a straight run of ``min_run`` wall columns
    along x or y, up to ``reach`` columns on (the last two axes are x and y)."""
    extended = np.zeros_like(walls)
    for axis in (-2, -1):
        for step in (1, -1):
            run = walls.copy()
            for back in range(1, min_run):
                run &= _shifted(walls, axis, step * back)
            front = run
            for _ in range(reach):
                front = _shifted(front, axis, step) & open_columns & ~extended
                if not front.any():
                    break
                extended |= front
    return extended


def _shifted(mask: np.ndarray, axis: int, by: int) -> np.ndarray:
    """``out[i] = mask[i - by]`` along ``axis`` (False where that falls outside)."""
    out = np.zeros_like(mask)
    n = mask.shape[axis]
    if abs(by) >= n:
        return out
    src = [slice(None)] * mask.ndim
    dst = [slice(None)] * mask.ndim
    if by >= 0:
        src[axis], dst[axis] = slice(0, n - by), slice(by, n)
    else:
        src[axis], dst[axis] = slice(-by, n), slice(0, n + by)
    out[tuple(dst)] = mask[tuple(src)]
    return out
