"""The vote as a probability: a monotone per-level mapping fitted on validation frames.

The vote of K samples takes the levels 0, 1/K, ..., 1. :class:`VoteCalibration` stores, for
each level, the share of the band's unknown voxels with that vote that were truly occupied
(made non-decreasing by pooling adjacent levels, as isotonic regression does), and maps a
vote to that share, interpolating between levels (so other K read the same table).
:class:`DistanceCalibration` keeps one such table per bin of distance to the nearest observed
voxel, because the same vote means less far from what the robot has seen (on validation, vote
0.75 was 89 % occupied within 0.2 m of an observed voxel and 36 % at 0.5-1 m).
:class:`~scenesense_explore.predictor.context.ContextCalibration` reads the vote's whole
neighbourhood. ``evaluation.calibrate_checkpoint`` fits any of the three (``CALIBRATIONS``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from scenesense_explore.predictor.context import ContextCalibration, as_windows

METADATA_KEY = "vote_calibration"  # where a checkpoint's config.json keeps its table
PRIOR_VOXELS = 200  # a distance bin's level is pulled towards the pooled table by this many voxels
# what ``calibrate_checkpoint`` fits: one vote table, one per distance bin, the context MLP
CALIBRATIONS = ("levels", "distance", "context")


@dataclass(frozen=True)
class VoteCalibration:
    """Occupancy probability per vote level, fitted on the validation split."""

    votes: tuple[float, ...]  # the levels, increasing from 0 to 1
    probability: tuple[float, ...]  # share truly occupied per level, non-decreasing
    voxels: tuple[int, ...] = ()  # how many voxels each level was fitted on

    def __post_init__(self) -> None:
        v, p = np.asarray(self.votes, float), np.asarray(self.probability, float)
        if len(v) < 2 or len(v) != len(p) or v[0] != 0.0 or v[-1] != 1.0:
            raise ValueError("calibration needs matching levels from 0 to 1")
        if np.any(np.diff(v) <= 0) or np.any(np.diff(p) < 0):
            raise ValueError("calibration levels must increase and probabilities not decrease")
        if not (np.isfinite(p).all() and p.min() >= 0.0 and p.max() <= 1.0):
            raise ValueError("calibrated probabilities must lie in [0, 1]")

    def __call__(self, vote: np.ndarray) -> np.ndarray:
        """Probability of occupancy for votes in [0, 1] (float32, same shape)."""
        return np.interp(vote, self.votes, self.probability).astype(np.float32)

    def apply(self, vote: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """The probability of a prediction's voxels: the unobserved ones mapped, the
        ``observed`` ones (a mask of the vote's shape) keeping their 0 or 1."""
        return np.where(observed, vote, self(vote)).astype(np.float32)

    @classmethod
    def from_levels(
        cls,
        levels: Sequence[Mapping[str, Any]],
        prior: VoteCalibration | None = None,
        prior_voxels: float = 0.0,
    ) -> VoteCalibration:
        """Fit from ``scores.calibration`` rows (vote, voxels, occupied_share); levels no voxel
        got borrow their neighbours' pooled share. With a ``prior`` table, each level's share
        is averaged with the prior's as if it had ``prior_voxels`` more voxels with that share
        (so a sparse level stays near the prior)."""
        votes = [float(r["vote"]) for r in levels]
        counts = np.array([int(r["voxels"]) for r in levels], float)
        shares = np.array([r["occupied_share"] or 0.0 for r in levels], float)
        weights = counts
        if prior is not None and prior_voxels > 0:
            weights = counts + prior_voxels
            shares = (counts * shares + prior_voxels * prior(np.array(votes))) / weights
        if weights.sum() == 0:
            raise ValueError("no voxels to fit a calibration on")
        return cls(
            tuple(votes), tuple(_pool_adjacent(shares, weights)), tuple(int(c) for c in counts)
        )

    def to_dict(self) -> dict[str, list]:
        return {
            "votes": list(self.votes),
            "probability": [round(p, 4) for p in self.probability],
            "voxels": list(self.voxels),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> VoteCalibration:
        try:
            return cls(
                tuple(data["votes"]), tuple(data["probability"]), tuple(data.get("voxels", ()))
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"invalid vote calibration: {exc}") from exc


@dataclass(frozen=True)
class DistanceCalibration:
    """A :class:`VoteCalibration` per bin of distance to the nearest observed voxel of the
    window (``scores.bin_distances`` with ``edges_m``, metres), fitted on validation."""

    edges_m: tuple[float, ...]
    tables: tuple[VoteCalibration, ...]  # one per bin, nearest first

    def __post_init__(self) -> None:
        edges = np.asarray(self.edges_m, float)
        if len(edges) == 0 or edges[0] <= 0 or np.any(np.diff(edges) <= 0):
            raise ValueError("distance edges must be positive and increasing (metres)")
        if len(self.tables) != len(edges) + 1:
            raise ValueError(f"{len(edges)} distance edges need {len(edges) + 1} tables")

    def apply(self, vote: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """:meth:`VoteCalibration.apply` with each unobserved voxel read through its distance
        bin's table; ``vote`` and ``observed`` are (40, 40, 23) windows or batches of them."""
        from scenesense_explore.predictor.config import VOXEL_SIZE_M
        from scenesense_explore.predictor.scores import bin_distances, distance_to_mask

        vote, observed = np.asarray(vote, np.float32), np.asarray(observed, bool)
        _, windows = as_windows(vote, observed)
        bins = bin_distances(distance_to_mask(windows, VOXEL_SIZE_M), self.edges_m)
        bins = bins.reshape(vote.shape)
        out = vote.copy()
        for i, table in enumerate(self.tables):
            sel = (bins == i) & ~observed
            out[sel] = table(vote[sel])
        return out

    @classmethod
    def fit(
        cls,
        vote: np.ndarray,
        gt: np.ndarray,
        local_map: np.ndarray,
        k: int,
        edges_m: tuple[float, ...] | None = None,
        prior_voxels: float = PRIOR_VOXELS,
    ) -> DistanceCalibration:
        """Fit on (N, 40, 40, 23) votes, truths and maps: each bin's table is pulled towards
        the table of all bins together by ``prior_voxels``."""
        from scenesense_explore.predictor.config import VOXEL_SIZE_M
        from scenesense_explore.predictor.scores import DISTANCE_EDGES_M, calibration, distance_bins

        edges_m = DISTANCE_EDGES_M if edges_m is None else tuple(float(e) for e in edges_m)
        pooled = VoteCalibration.from_levels(calibration(vote, gt, local_map, k))
        bins = distance_bins(local_map, VOXEL_SIZE_M, edges_m)
        tables = tuple(
            VoteCalibration.from_levels(
                calibration(vote, gt, local_map, k, where=bins == i), pooled, prior_voxels
            )
            for i in range(len(edges_m) + 1)
        )
        return cls(edges_m, tables)

    def to_dict(self) -> dict[str, list]:
        return {"edges_m": list(self.edges_m), "tables": [t.to_dict() for t in self.tables]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DistanceCalibration:
        try:
            tables = tuple(VoteCalibration.from_dict(t) for t in data["tables"])
            return cls(tuple(float(e) for e in data["edges_m"]), tables)
        except (KeyError, TypeError) as exc:
            raise ValueError(f"invalid distance calibration: {exc}") from exc


Calibration = VoteCalibration | DistanceCalibration | ContextCalibration


def calibration_from_dict(data: Mapping[str, Any]) -> Calibration:
    """The calibration a checkpoint's metadata holds: the context MLP, per distance bin or
    one table."""
    if data.get("kind") == "context":
        return ContextCalibration.from_dict(data)
    if "tables" in data:
        return DistanceCalibration.from_dict(data)
    return VoteCalibration.from_dict(data)


def _pool_adjacent(values: np.ndarray, weights: np.ndarray) -> list[float]:
    """Weighted isotonic (non-decreasing) fit by pooling adjacent violators."""
    blocks: list[list[float]] = []  # [weighted mean, weight, length]
    for v, w in zip(values, weights, strict=True):
        blocks.append([float(v), float(w), 1])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            b = blocks.pop()
            a = blocks[-1]
            total = a[1] + b[1]
            a[0] = (a[0] * a[1] + b[0] * b[1]) / total if total else max(a[0], b[0])
            a[1], a[2] = total, a[2] + b[2]
    out: list[float] = []
    for mean, _, length in blocks:
        out += [mean] * int(length)
    return out
