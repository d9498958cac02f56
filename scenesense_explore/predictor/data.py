"""Sharded ``.npz`` training data and the flip / 90-degree rotation augmentation.

Each shard holds ``local_map`` (N, 40, 40, 23) int8, ``gt`` (N, 40, 40, 23) bool and optionally
``points`` (N, P, 6) float32 (crop-frame xyz in metres, rgb in [0, 1]). Shards are read with
``allow_pickle=False``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenesense_explore.predictor.config import CROP_EXTENT_M, GRID_SHAPE
from scenesense_explore.predictor.encoder import subsample_points

_CELLS = int(np.prod(GRID_SHAPE))


def write_shard(
    path: str | Path,
    local_map: np.ndarray,
    gt: np.ndarray,
    points: np.ndarray | None = None,
    **extra: np.ndarray,
) -> Path:
    """Write one compressed shard in the layout :func:`load_shards` reads; ``extra`` arrays
    (for example the poses) are stored beside it and ignored by the loaders."""
    path = Path(path)
    arrays = {"local_map": np.asarray(local_map, np.int8), "gt": np.asarray(gt, bool)}
    if points is not None:
        arrays["points"] = np.asarray(points, np.float32)
    check_shard_arrays(arrays, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays, **extra)
    return path


def shard_paths(data_dir: str | Path) -> list[Path]:
    """The ``*.npz`` shards of a directory, sorted (or just the shard named);
    FileNotFoundError saying how to make them if there are none."""
    data_dir = Path(data_dir)
    if data_dir.is_file():
        return [data_dir]
    paths = sorted(data_dir.glob("*.npz")) if data_dir.is_dir() else []
    if not paths:
        missing = "" if data_dir.is_dir() else " (no such folder)"
        raise FileNotFoundError(
            f"no .npz shards in {data_dir}{missing}; record some with "
            f"`scenesense-explore datagen --split train --out {data_dir}`"
        )
    return paths


def read_shard(path: Path) -> dict[str, np.ndarray]:
    """The arrays of one shard (never unpickled), checked; ValueError names a bad shard."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {key: z[key] for key in z.files if key in ("local_map", "gt", "points")}
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable datagen shard ({exc})") from exc
    check_shard_arrays(arrays, path)
    return arrays


def check_shard_arrays(arrays: dict[str, np.ndarray], path: Path) -> None:
    """Raise ValueError naming ``path`` for a shard with missing keys or wrong shapes/dtypes."""
    for key in ("local_map", "gt"):
        if key not in arrays:
            raise ValueError(f"{path}: missing array {key!r} (has {sorted(arrays)})")
        a = arrays[key]
        if a.ndim != 4 or a.shape[1:] != GRID_SHAPE:
            raise ValueError(f"{path}: {key} must be (N, *{GRID_SHAPE}), got {a.shape}")
    n = len(arrays["gt"])
    if len(arrays["local_map"]) != n:
        raise ValueError(f"{path}: local_map and gt hold different numbers of samples")
    if arrays["local_map"].dtype != np.int8:
        raise ValueError(f"{path}: local_map must be int8, got {arrays['local_map'].dtype}")
    if arrays["gt"].dtype != bool:
        raise ValueError(f"{path}: gt must be bool, got {arrays['gt'].dtype}")
    if "points" in arrays:
        p = arrays["points"]
        if p.ndim != 3 or len(p) != n or p.shape[2] != 6:
            raise ValueError(f"{path}: points must be (N, P, 6), got {p.shape}")
        if not np.issubdtype(p.dtype, np.floating) or not np.isfinite(p).all():
            raise ValueError(f"{path}: points must be finite floats")


def _pack(grids: np.ndarray) -> np.ndarray:
    return np.packbits(np.asarray(grids, bool).reshape(len(grids), _CELLS), axis=1)


def _unpack(bits: np.ndarray) -> np.ndarray:
    return np.unpackbits(bits, axis=1, count=_CELLS).astype(bool).reshape(len(bits), *GRID_SHAPE)


@dataclass
class OccupancyData:
    """Ground-truth grids bit-packed in memory (4.6 kB a sample), optionally the running maps
    they were recorded with (two more bit planes) and point clouds."""

    gt_bits: np.ndarray  # (N, 4600) uint8
    points: list[np.ndarray] | None  # per shard, float16 (n_shard, P, 6)
    point_rows: np.ndarray | None  # (N, 2): shard index, row within it
    known_bits: np.ndarray | None = None  # (N, 4600) uint8: observed voxels
    occupied_bits: np.ndarray | None = None  # (N, 4600) uint8: observed occupied voxels

    def __len__(self) -> int:
        return len(self.gt_bits)

    def gt(self, idx: np.ndarray) -> np.ndarray:
        """bool (len(idx), 40, 40, 23) ground truth."""
        return _unpack(self.gt_bits[idx])

    def local_maps(self, idx: np.ndarray) -> np.ndarray:
        """int8 (len(idx), 40, 40, 23) running maps: -1 unknown, 0 free, 1 occupied."""
        if self.known_bits is None or self.occupied_bits is None:
            raise ValueError("this data set was loaded without its running maps")
        known, occupied = _unpack(self.known_bits[idx]), _unpack(self.occupied_bits[idx])
        return np.where(known, occupied, -1).astype(np.int8)

    def clouds(self, idx: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
        """float32 (len(idx), n, 6) clouds, each a fresh random subset of its sample's points."""
        if self.points is None or self.point_rows is None:
            raise ValueError("this data set has no point clouds")
        rows = []
        for shard, row in self.point_rows[idx]:
            rows.append(subsample_points(self.points[shard][row], n, rng).astype(np.float32))
        return np.stack(rows)


def load_shards(
    data_dir: str | Path, with_points: bool = False, with_maps: bool = False
) -> OccupancyData:
    """Read every shard's ground truth (and points, running maps if asked); ValueError names a
    bad shard."""
    bits, clouds, rows, known, occupied = [], [], [], [], []
    for i, path in enumerate(shard_paths(data_dir)):
        arrays = read_shard(path)
        gt = arrays["gt"]
        bits.append(_pack(gt))
        if with_maps:
            known.append(_pack(arrays["local_map"] >= 0))
            occupied.append(_pack(arrays["local_map"] == 1))
        if with_points:
            if "points" not in arrays:
                raise ValueError(f"{path}: a conditional model needs 'points' in every shard")
            clouds.append(arrays["points"].astype(np.float16))
            rows.append(np.stack([np.full(len(gt), i), np.arange(len(gt))], axis=1))
    gt_bits = np.concatenate(bits)
    if len(gt_bits) == 0:
        raise ValueError(f"the shards in {data_dir} hold no samples")
    maps = (np.concatenate(known), np.concatenate(occupied)) if with_maps else (None, None)
    if not with_points:
        return OccupancyData(gt_bits, None, None, *maps)
    return OccupancyData(gt_bits, clouds, np.concatenate(rows), *maps)


def augment(
    grids: np.ndarray, points: np.ndarray | None, rotation: int, flip: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Rotate (..., 40, 40, 23) [x, y, z] grids by ``rotation`` x 90 degrees in x-y, then flip x.

    Crop-frame points (..., 6) get the same motion: a quarter turn maps (x, y) to (L - y, x) as
    ``np.rot90`` does to voxel indices, and the flip maps x to L - x.
    """
    axes = (grids.ndim - 3, grids.ndim - 2)
    grids = np.rot90(grids, rotation % 4, axes=axes)
    if flip:
        grids = np.flip(grids, axis=axes[0])
    if points is None:
        return np.ascontiguousarray(grids), None
    length = CROP_EXTENT_M[0]
    points = points.copy()
    for _ in range(rotation % 4):
        x = points[..., 0].copy()
        points[..., 0] = length - points[..., 1]
        points[..., 1] = x
    if flip:
        points[..., 0] = length - points[..., 0]
    return np.ascontiguousarray(grids), points


def augment_batch(
    grids: np.ndarray, points: np.ndarray | None, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray | None]:
    """Apply an independent random element of the 8 flips/rotations to each sample of a batch."""
    out_grids = np.empty_like(grids)
    out_points = None if points is None else np.empty_like(points)
    for i in range(len(grids)):
        rotation, flip = int(rng.integers(4)), bool(rng.integers(2))
        g, p = augment(grids[i], None if points is None else points[i], rotation, flip)
        out_grids[i] = g
        if out_points is not None:
            out_points[i] = p
    return out_grids, out_points
