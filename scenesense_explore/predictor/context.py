"""The vote in its neighbourhood as a probability: a small MLP fitted on validation frames.

A vote of K samples is a noisy estimate, and the same vote means different things next to an
observed wall and deep in unseen space. :class:`ContextCalibration` reads, for each unobserved
voxel, the vote, its means over neighbourhoods of growing size (in its layer up to 3.3 m
across, and in the layers above and below), the vote of its whole column, the distances to the
nearest observed (occupied, free) voxel, the observed occupancy around it and in its column,
its height and its distance to the window's edge (``CONTEXT_FEATURES``), and maps them to the
share of such voxels truly occupied with a 2-layer MLP fitted on validation (logistic loss).
Only the vote and the mask of observed voxels go in (an observed voxel's vote is its state,
since the samples are inpainted), so it stands wherever a vote table does; observed voxels keep
their 0 or 1. Its weights are a few thousand numbers kept as JSON in the checkpoint's config;
nothing is unpickled.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from scenesense_explore.mapping import UNKNOWN
from scenesense_explore.predictor.config import VOXEL_SIZE_M
from scenesense_explore.predictor.scores import BAND_LAYERS, distance_to_mask

CONTEXT_FEATURES = (
    "vote",
    "vote_mean_3x3x3",
    "vote_mean_5x5_layer",
    "column_band_vote",
    "distance_observed_m",
    "distance_observed_occupied_m",
    "distance_observed_free_m",
    "height",
    "distance_to_edge_m",
    "vote_mean_9x9_layer",
    "observed_occupied_5x5x5",
    "observed_free_5x5x5",
    "vote_mean_17x17_layer",
    "observed_occupied_9x9_layer",
    "column_band_observed_occupied",
    "vote_max_3x3x3",
    "column_vote_max",
    "column_vote_mean",
    "vote_mean_5x5_below",
    "vote_mean_5x5_above",
    "column_observed_free",
    "vote_mean_33x33_layer",
)
DISTANCE_CLIP_M = 2.0  # distances beyond this read as this far
# the MLP's width and fitting voxels, chosen on 24 validation houses (cross-fitted): 64 units
# and 8 M voxels read better than 32 and 1.5 M (experiments/results/predictor_v5/capacity*)
HIDDEN = 64  # units of each of the MLP's two hidden layers
FIT_VOXELS = 8_000_000  # unobserved voxels sampled for the fit
FIT_EPOCHS = 4
FIT_BATCH = 8192
FIT_LR = 3e-3
FEATURE_CHUNK = 64  # windows whose features are made at once while fitting (memory)
MLP_ROWS = 8192  # voxels through the MLP at once (its activations stay in cache)


def as_windows(vote: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A vote and its observed mask as (N, 40, 40, 23) float32 / bool batches, a single
    (40, 40, 23) window becoming a batch of one; mismatched shapes are refused."""
    vote, observed = np.asarray(vote, np.float32), np.asarray(observed, bool)
    if vote.shape != observed.shape or vote.ndim not in (3, 4):
        raise ValueError(
            f"vote and observed must be matching windows, got {vote.shape}, {observed.shape}"
        )
    return (vote, observed) if vote.ndim == 4 else (vote[None], observed[None])


def context_planes(vote: np.ndarray, observed: np.ndarray, voxel_size: float) -> np.ndarray:
    """(len(CONTEXT_FEATURES), N, 40, 40, 23) float32: every feature of every voxel of (N, 40,
    40, 23) votes and observed masks, one contiguous plane per feature."""
    vote = np.asarray(vote, np.float32)
    observed = np.asarray(observed, bool)
    _, nx, ny, nz = vote.shape
    occupied = observed & (vote >= 0.5)
    free = observed & ~occupied
    out = np.empty((len(CONTEXT_FEATURES), *vote.shape), np.float32)

    def vote_mean(size: tuple[int, int, int]) -> np.ndarray:
        return ndimage.uniform_filter(vote, size=(1, *size), mode="nearest")

    def share(mask: np.ndarray, size: tuple[int, int, int]) -> np.ndarray:
        return ndimage.uniform_filter(mask.astype(np.float32), size=(1, *size), mode="constant")

    out[0] = vote
    out[1] = vote_mean((3, 3, 3))
    out[2] = vote_mean((5, 5, 1))
    out[3] = vote[..., BAND_LAYERS].mean(axis=3, keepdims=True)
    for j, mask in ((5, occupied), (6, free)):
        np.minimum(distance_to_mask(mask, voxel_size), DISTANCE_CLIP_M, out=out[j])
    np.minimum(out[5], out[6], out=out[4])  # observed is occupied or free
    out[7] = np.arange(nz, dtype=np.float32) / max(nz - 1, 1)
    ix, iy = np.arange(nx), np.arange(ny)
    edge = np.minimum.outer(np.minimum(ix, nx - 1 - ix), np.minimum(iy, ny - 1 - iy))
    out[8] = (edge * voxel_size)[:, :, None]
    out[9] = vote_mean((9, 9, 1))
    out[10] = share(occupied, (5, 5, 5))
    out[11] = share(free, (5, 5, 5))
    out[12] = vote_mean((17, 17, 1))
    out[13] = share(occupied, (9, 9, 1))
    out[14] = occupied[..., BAND_LAYERS].mean(axis=3, keepdims=True)
    out[15] = ndimage.maximum_filter(vote, size=(1, 3, 3, 3), mode="nearest")
    out[16] = vote.max(axis=3, keepdims=True)  # the whole column, floor to ceiling
    out[17] = vote.mean(axis=3, keepdims=True)
    out[18, ..., 1:], out[18, ..., 0] = out[2, ..., :-1], out[2, ..., 0]  # the floor: its own
    out[19, ..., :-1], out[19, ..., -1] = out[2, ..., 1:], out[2, ..., -1]  # the top: its own
    out[20] = free.mean(axis=3, keepdims=True)
    out[21] = vote_mean((33, 33, 1))
    return out


def context_features(vote: np.ndarray, observed: np.ndarray, voxel_size: float) -> np.ndarray:
    """(M, len(CONTEXT_FEATURES)) float32 features of the M unobserved voxels (in C order) of
    (N, 40, 40, 23) votes and observed masks: what the calibration reads."""
    planes = context_planes(vote, observed, voxel_size)
    unobserved = np.flatnonzero(~np.asarray(observed, bool))  # faster than a boolean mask
    return np.ascontiguousarray(planes.reshape(len(planes), -1)[:, unobserved].T)


@dataclass(frozen=True)
class ContextCalibration:
    """Occupancy probability of an unobserved voxel from its ``CONTEXT_FEATURES``: features
    standardised by ``mean`` / ``std``, then Linear-SiLU-Linear-SiLU-Linear-sigmoid with the
    (out, in) ``weights`` and ``biases`` of each layer."""

    features: tuple[str, ...]
    mean: tuple[float, ...]
    std: tuple[float, ...]
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        for name in ("weights", "biases"):  # float32 arrays, whatever was handed in
            arrays = tuple(np.asarray(a, np.float32) for a in getattr(self, name))
            object.__setattr__(self, name, arrays)
        if tuple(self.features) != CONTEXT_FEATURES:
            raise ValueError(
                f"context calibration made for features {list(self.features)}, this code "
                f"computes {list(CONTEXT_FEATURES)}: fit it again (`calibrate --kind context`)"
            )
        n = len(CONTEXT_FEATURES)
        if len(self.mean) != n or len(self.std) != n or min(self.std) <= 0:
            raise ValueError(f"context calibration needs {n} means and positive stds")
        if len(self.weights) != 3 or len(self.biases) != 3:
            raise ValueError("context calibration needs 3 layers")
        fan_in = n
        for w, b in zip(self.weights, self.biases, strict=True):
            if w.ndim != 2 or w.shape[1] != fan_in or b.shape != (w.shape[0],):
                raise ValueError(f"context calibration layer of shape {w.shape} does not chain")
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ValueError("context calibration weights must be finite")
            fan_in = w.shape[0]
        if fan_in != 1:
            raise ValueError("context calibration must end in one output")

    def probability(self, features: np.ndarray) -> np.ndarray:
        """(M,) probabilities of (M, len(CONTEXT_FEATURES)) features, in torch (its SiLU is
        several times faster than numpy's on this CPU) and in blocks of ``MLP_ROWS`` rows,
        whose activations stay in cache."""
        import torch

        features = np.ascontiguousarray(features, np.float32)
        out = np.empty(len(features), np.float32)
        mean = torch.tensor(self.mean, dtype=torch.float32)
        std = torch.tensor(self.std, dtype=torch.float32)
        layers = [
            (torch.from_numpy(w).T, torch.from_numpy(b))
            for w, b in zip(self.weights, self.biases, strict=True)
        ]
        with torch.inference_mode():
            rows = torch.from_numpy(features)
            for start in range(0, len(features), MLP_ROWS):
                h = (rows[start : start + MLP_ROWS] - mean) / std
                for i, (w, b) in enumerate(layers):
                    h = torch.addmm(b, h, w)
                    if i < len(layers) - 1:
                        h = torch.nn.functional.silu(h)
                out[start : start + MLP_ROWS] = torch.sigmoid(h[:, 0]).numpy()
        return out

    def apply(self, vote: np.ndarray, observed: np.ndarray) -> np.ndarray:
        """The probability of a prediction's voxels, as ``VoteCalibration.apply``: the
        unobserved ones from their context, the ``observed`` ones keeping their 0 or 1;
        ``vote`` and ``observed`` are (40, 40, 23) windows or batches of them."""
        shape = np.shape(vote)
        batch_vote, batch_observed = as_windows(vote, observed)
        out = batch_vote.copy()
        unknown = ~batch_observed
        if unknown.any():
            features = context_features(batch_vote, batch_observed, VOXEL_SIZE_M)
            # window by window, so that a window reads the same alone as in a batch (a
            # matrix product's rounding depends on the rows it is given)
            per_window = np.cumsum(unknown.reshape(len(unknown), -1).sum(axis=1))[:-1]
            parts = np.split(features, per_window)
            out[unknown] = np.concatenate([self.probability(part) for part in parts])
        return out.reshape(shape)

    @classmethod
    def fit(
        cls,
        vote: np.ndarray,
        gt: np.ndarray,
        local_map: np.ndarray,
        seed: int = 0,
        voxels: int = FIT_VOXELS,
        hidden: int = HIDDEN,
    ) -> ContextCalibration:
        """Fit on (N, 40, 40, 23) votes, truths and maps (their unobserved voxels, at most
        ``voxels`` of them drawn at random), seeded, with ``hidden`` units in each hidden
        layer; torch's global random state is left as it was."""
        import torch

        unknown = np.asarray(local_map) == UNKNOWN
        if not unknown.any():
            raise ValueError("no unobserved voxels to fit a context calibration on")
        vote = np.asarray(vote, np.float32)
        features = np.concatenate(  # in chunks: all frames' features at once take gigabytes
            [
                context_features(
                    vote[i : i + FEATURE_CHUNK], ~unknown[i : i + FEATURE_CHUNK], VOXEL_SIZE_M
                )
                for i in range(0, len(vote), FEATURE_CHUNK)
            ]
        )
        truth = np.asarray(gt, bool)[unknown]
        rng = np.random.default_rng(seed)
        pick = rng.choice(len(truth), min(voxels, len(truth)), replace=False)
        x, y = features[pick], truth[pick].astype(np.float32)
        mean, std = x.mean(0), x.std(0) + 1e-6
        with torch.random.fork_rng():
            torch.manual_seed(seed)
            net = torch.nn.Sequential(
                torch.nn.Linear(x.shape[1], hidden),
                torch.nn.SiLU(),
                torch.nn.Linear(hidden, hidden),
                torch.nn.SiLU(),
                torch.nn.Linear(hidden, 1),
            )
            xt, yt = torch.from_numpy((x - mean) / std), torch.from_numpy(y)
            opt = torch.optim.Adam(net.parameters(), lr=FIT_LR)
            order = torch.Generator().manual_seed(seed)
            for _ in range(FIT_EPOCHS):
                for idx in torch.randperm(len(xt), generator=order).split(FIT_BATCH):
                    logits = net(xt[idx]).squeeze(1)
                    loss = torch.nn.functional.binary_cross_entropy_with_logits(logits, yt[idx])
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        return cls(
            CONTEXT_FEATURES,
            tuple(float(m) for m in mean),
            tuple(float(s) for s in std),
            tuple(m.weight.detach().numpy().astype(np.float32) for m in linears),
            tuple(m.bias.detach().numpy().astype(np.float32) for m in linears),
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": "context",
            "features": list(self.features),
            "mean": [float(m) for m in self.mean],
            "std": [float(s) for s in self.std],
            "weights": [w.tolist() for w in self.weights],
            "biases": [b.tolist() for b in self.biases],
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ContextCalibration:
        try:
            return cls(
                tuple(data["features"]),
                tuple(float(m) for m in data["mean"]),
                tuple(float(s) for s in data["std"]),
                tuple(np.asarray(w, np.float32) for w in data["weights"]),
                tuple(np.asarray(b, np.float32) for b in data["biases"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"invalid context calibration: {exc}") from exc

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ContextCalibration):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]
