"""The vote as a probability: a monotone per-level mapping fitted on validation frames.

The vote of K samples takes the levels 0, 1/K, ..., 1. :class:`VoteCalibration` stores, for
each level, the share of the band's unknown voxels with that vote that were truly occupied
(made non-decreasing by pooling adjacent levels, as isotonic regression does), and maps a
vote to that share, interpolating between levels (so other K read the same table).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

METADATA_KEY = "vote_calibration"  # where a checkpoint's config.json keeps its table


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

    @classmethod
    def from_levels(cls, levels: Sequence[Mapping[str, Any]]) -> VoteCalibration:
        """Fit from ``scores.calibration`` rows (vote, voxels, occupied_share); levels no voxel
        got borrow their neighbours' pooled share."""
        votes = [float(r["vote"]) for r in levels]
        counts = np.array([int(r["voxels"]) for r in levels], float)
        shares = np.array([r["occupied_share"] or 0.0 for r in levels], float)
        if counts.sum() == 0:
            raise ValueError("no voxels to fit a calibration on")
        return cls(
            tuple(votes), tuple(_pool_adjacent(shares, counts)), tuple(int(c) for c in counts)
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


def calibrate_checkpoint(
    checkpoint: str | Path,
    data_dir: str | Path,
    *,
    k: int = 4,
    steps: int | None = None,
    seed: int = 0,
    progress: bool = True,
) -> VoteCalibration:
    """Fit the vote calibration of ``checkpoint`` on the frames of ``data_dir`` (a validation
    split) at ``k`` samples and ``steps``, and store it in the checkpoint's metadata."""
    from scenesense_explore.predictor.checkpoint import update_metadata
    from scenesense_explore.predictor.evaluation import load_eval_data, predict_votes
    from scenesense_explore.predictor.predict import Predictor
    from scenesense_explore.predictor.scores import calibration

    predictor = Predictor.load(checkpoint)
    data = load_eval_data(data_dir)
    votes = predict_votes(predictor, data, k=k, steps=steps, seed=seed, progress=progress)
    fitted = VoteCalibration.from_levels(calibration(votes, data.gt, data.local_map, k))
    record = {**fitted.to_dict(), "data": str(data_dir), "k": k, "steps": steps, "seed": seed}
    update_metadata(checkpoint, **{METADATA_KEY: record})
    return fitted
