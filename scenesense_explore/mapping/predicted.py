"""The predicted layer: occupancy probability of the space the robot has not observed yet.

It lives beside the running map, on the same voxel lattice, and never mixes with it: a voxel
the map has observed is never in the layer, and leaves it the moment the map observes it
(``forget_keys``, with each scan's newly observed keys). Predictions of the same voxel made
at different times are fused into a running mean that weights the newest more, so the layer
does not flicker from one prediction to the next. Plain numpy, so planners read it without
torch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenesense_explore.mapping.occupancy import UNKNOWN, OccupancyMap


@dataclass(frozen=True)
class Costmap2D:
    """A top-down grid of predicted occupancy for planners outside OMPL: ``cost[i, j]`` is the
    highest predicted probability in column (i, j) within a height band (NaN where nothing is
    predicted); column (i, j) spans ``origin + [i, i + 1) * resolution`` in x and y (metres)."""

    cost: np.ndarray  # (nx, ny) float32
    origin: np.ndarray  # (2,) metres
    resolution: float  # metres per cell

    def at(self, xy: np.ndarray) -> np.ndarray:
        """Cost at world points (N, 2); NaN outside the grid or where nothing is predicted."""
        idx = np.floor((np.asarray(xy, float).reshape(-1, 2) - self.origin) / self.resolution)
        idx = idx.astype(np.int64)
        inside = np.all((idx >= 0) & (idx < self.cost.shape), axis=1)
        out = np.full(len(idx), np.nan, np.float32)
        out[inside] = self.cost[idx[inside, 0], idx[inside, 1]]
        return out

    def window(self, first_cell: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """Cost of the ``shape`` cells from world cell ``first_cell`` (floor(xy /
        resolution)) on, NaN outside the grid or where nothing is predicted."""
        out = np.full(shape, np.nan, np.float32)
        lo = np.asarray(first_cell) - np.round(self.origin / self.resolution).astype(np.int64)
        src = [
            slice(max(a, 0), min(a + n, m))
            for a, n, m in zip(lo, shape, self.cost.shape, strict=True)
        ]
        if all(s.stop > s.start for s in src):
            dst = tuple(slice(s.start - a, s.stop - a) for s, a in zip(src, lo, strict=True))
            out[dst] = self.cost[tuple(src)]
        return out


class PredictedLayer:
    """Fused predicted occupancy on the map's lattice (keys = floor(p / voxel_size)).

    ``probability`` is NaN where nothing is predicted; ``agreement`` is how unanimous the
    samples behind it were (1: all agreed, 0: an even split). ``newest_weight`` is the least
    weight a new prediction gets in the running mean (with n earlier predictions of a voxel the
    new one gets max(1 / (n + 1), newest_weight)).
    """

    def __init__(self, voxel_size: float = 0.1, newest_weight: float = 0.5) -> None:
        if voxel_size <= 0:
            raise ValueError("voxel_size must be > 0 metres")
        if not 0.0 < newest_weight <= 1.0:
            raise ValueError("newest_weight must be in (0, 1]")
        self.voxel_size = float(voxel_size)
        self.newest_weight = float(newest_weight)
        self.lo = np.zeros(3, dtype=np.int64)  # key of probability[0, 0, 0]
        self.probability = np.full((0, 0, 0), np.nan, dtype=np.float32)
        self.agreement = np.zeros((0, 0, 0), dtype=np.float32)
        self.count = np.zeros((0, 0, 0), dtype=np.uint16)
        self.version = 0  # bumped on every change: a cache key for planners

    def __len__(self) -> int:
        """Voxels holding a prediction."""
        return int(np.isfinite(self.probability).sum())

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.probability.shape)

    def _ensure(self, kmin: np.ndarray, kmax: np.ndarray) -> None:
        """Grow the block so that keys kmin..kmax (inclusive) are allocated."""
        hi = self.lo + np.array(self.shape)
        if self.probability.size and np.all(kmin >= self.lo) and np.all(kmax < hi):
            return
        margin = 16
        new_lo = np.minimum(self.lo, kmin - margin) if self.probability.size else kmin - margin
        new_hi = np.maximum(hi, kmax + 1 + margin) if self.probability.size else kmax + 1 + margin
        shape = tuple(int(n) for n in new_hi - new_lo)
        grown = (
            np.full(shape, np.nan, np.float32),
            np.zeros(shape, np.float32),
            np.zeros(shape, np.uint16),
        )
        if self.probability.size:
            o = self.lo - new_lo
            window = tuple(slice(a, a + n) for a, n in zip(o, self.shape, strict=True))
            for new, old in zip(grown, (self.probability, self.agreement, self.count), strict=True):
                new[window] = old
        self.probability, self.agreement, self.count = grown
        self.lo = new_lo

    def _window(self, first_key: np.ndarray, shape: tuple[int, ...]) -> tuple[slice, ...]:
        o = np.asarray(first_key, np.int64) - self.lo
        return _slices(o, o + np.array(shape))

    def fuse(
        self,
        vote: np.ndarray,
        first_key: np.ndarray,
        occ_map: OccupancyMap,
        agreement: np.ndarray | None = None,
    ) -> int:
        """Fuse one window's predicted probability ``vote`` (nx, ny, nz in [0, 1]) whose first
        voxel has key ``first_key``; voxels the map has observed by now are skipped. Returns
        the number of voxels fused."""
        vote = np.asarray(vote, dtype=np.float32)
        if vote.ndim != 3:
            raise ValueError(f"vote must be a 3-D window, got shape {vote.shape}")
        if not np.isfinite(vote).all() or vote.min() < 0 or vote.max() > 1:
            raise ValueError("vote must hold probabilities in [0, 1]")
        if agreement is None:
            agreement = np.abs(2 * vote - 1)
        elif np.shape(agreement) != vote.shape:
            raise ValueError(f"agreement must have the vote's shape {vote.shape}")
        first_key = np.asarray(first_key, np.int64).reshape(3)
        unknown = occ_map.crop_keys(first_key, vote.shape) == UNKNOWN
        self._ensure(first_key, first_key + np.array(vote.shape) - 1)
        w = self._window(first_key, vote.shape)
        prob, agree, count = self.probability[w], self.agreement[w], self.count[w]
        share = np.maximum(1.0 / (count.astype(np.float32) + 1), self.newest_weight)
        old = np.nan_to_num(prob, nan=0.0)
        prob[unknown] = (old + share * (vote - old))[unknown]
        agree[unknown] = (agree + share * (agreement - agree))[unknown]
        count[unknown] = np.minimum(count[unknown].astype(np.int64) + 1, 65535)
        self.version += 1
        return int(unknown.sum())

    def forget_keys(self, keys: np.ndarray) -> int:
        """Drop the voxels with these keys (N, 3): those a scan has just observed
        (``IntegrationStats.new_keys``), so that each step touches only what changed; returns
        how many left."""
        keys = np.asarray(keys, np.int64).reshape(-1, 3)
        if not self.probability.size or not len(keys):
            return 0
        idx = keys - self.lo
        idx = idx[np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1)]
        i, j, k = idx.T
        held = np.isfinite(self.probability[i, j, k])
        i, j, k = i[held], j[held], k[held]
        if len(i):
            self.probability[i, j, k] = np.nan
            self.agreement[i, j, k] = 0.0
            self.count[i, j, k] = 0
            self.version += 1
        return len(i)

    def forget_observed(self, occ_map: OccupancyMap) -> int:
        """Drop every voxel that the map has observed (a whole-layer check; a running episode
        calls ``forget_keys`` with each scan's new keys instead); returns how many left."""
        if not self.probability.size:
            return 0
        observed = occ_map.crop_keys(self.lo, self.shape) != UNKNOWN
        gone = observed & np.isfinite(self.probability)
        n = int(gone.sum())
        if n:
            self.probability[gone] = np.nan
            self.agreement[gone] = 0.0
            self.count[gone] = 0
            self.version += 1
        return n

    def probability_of_keys(self, keys: np.ndarray) -> np.ndarray:
        """Predicted probability at voxel keys (N, 3); NaN where nothing is predicted."""
        keys = np.asarray(keys, np.int64).reshape(-1, 3)
        idx = keys - self.lo
        inside = np.all((idx >= 0) & (idx < np.array(self.shape)), axis=1)
        out = np.full(len(keys), np.nan, np.float32)
        sel = idx[inside]
        out[inside] = self.probability[sel[:, 0], sel[:, 1], sel[:, 2]]
        return out

    def window(
        self, first_key: np.ndarray, shape: tuple[int, int, int], agreement: bool = False
    ) -> np.ndarray:
        """Predicted probability of keys first_key .. first_key + shape (NaN: none), or with
        ``agreement`` how unanimous the samples behind it were (NaN: none)."""
        out = np.full(shape, np.nan, np.float32)
        if not self.probability.size:
            return out
        values = self.agreement if agreement else self.probability
        first_key = np.asarray(first_key, np.int64).reshape(3)
        lo = np.maximum(first_key, self.lo)
        hi = np.minimum(first_key + np.array(shape), self.lo + np.array(self.shape))
        if np.any(hi <= lo):
            return out
        source = _slices(lo - self.lo, hi - self.lo)
        held = np.isfinite(self.probability[source])
        out[_slices(lo - first_key, hi - first_key)] = np.where(held, values[source], np.nan)
        return out

    def costmap(self, z_min: float, z_max: float) -> Costmap2D:
        """The layer as a 2-D costmap: per column, the highest predicted probability between
        heights ``z_min`` and ``z_max`` (metres; the robot's body band)."""
        v = self.voxel_size
        k0 = int(np.floor(z_min / v)) - int(self.lo[2])
        k1 = int(np.ceil(z_max / v)) - int(self.lo[2])
        band = self.probability[:, :, max(k0, 0) : max(k1, 0)]
        top = np.nan_to_num(band, nan=-1.0).max(axis=2, initial=-1.0)
        cost = np.where(top >= 0, top, np.nan).astype(np.float32)
        return Costmap2D(cost, self.lo[:2] * v, v)


def _slices(lo: np.ndarray, hi: np.ndarray) -> tuple[slice, ...]:
    return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi, strict=True))
