"""PointNet++-style set-abstraction encoder: an RGB-D point cloud to cross-attention tokens."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from scenesense_explore.predictor.config import CROP_EXTENT_M, PointEncoderConfig

_CENTRE = tuple(e / 2 for e in CROP_EXTENT_M)  # crop-frame centre, metres
_SCALE = CROP_EXTENT_M[0] / 2  # x, y map to [-1, 1]; z to about [-0.6, 0.6]


def subsample_points(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rows of a (P, 6) cloud: a random subset, or all rows plus random repeats if P < n."""
    p = len(points)
    if p >= n:
        idx = rng.choice(p, size=n, replace=False)
    else:
        idx = np.concatenate([np.arange(p), rng.integers(0, p, size=n - p)])
    return points[idx]


def _gather(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``values[b, idx[b, ...]]`` for (B, N, C) values and (B, ...) indices."""
    b, c = values.shape[0], values.shape[-1]
    flat = idx.reshape(b, -1, 1).expand(-1, -1, c)
    return values.gather(1, flat).reshape(*idx.shape, c)


def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Indices (B, m) of ``m`` farthest-point-sampled points of (B, N, 3), starting at point 0."""
    b, n, _ = xyz.shape
    idx = torch.zeros(b, m, dtype=torch.long, device=xyz.device)
    nearest = torch.full((b, n), float("inf"), device=xyz.device)
    farthest = torch.zeros(b, dtype=torch.long, device=xyz.device)
    rows = torch.arange(b, device=xyz.device)
    for i in range(m):
        idx[:, i] = farthest
        centre = xyz[rows, farthest].unsqueeze(1)
        nearest = torch.minimum(nearest, ((xyz - centre) ** 2).sum(-1))
        farthest = nearest.argmax(-1)
    return idx


class SetAbstraction(nn.Module):
    """One level: sample centres, group their k nearest points, shared MLP, max-pool."""

    def __init__(
        self,
        in_features: int,
        widths: tuple[int, ...],
        centroids: int,
        neighbours: int,
        sampling: str,
    ) -> None:
        super().__init__()
        self.centroids, self.neighbours, self.sampling = centroids, neighbours, sampling
        layers: list[nn.Module] = []
        prev = in_features + 3  # neighbour offset from its centre, then its features
        for width in widths:
            layers += [nn.Linear(prev, width), nn.LayerNorm(width), nn.GELU()]
            prev = width
        self.mlp = nn.Sequential(*layers)
        self.out_features = prev

    def forward(
        self, xyz: torch.Tensor, feats: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, 3) points and (B, N, C) features -> (B, M, 3) centres and (B, M, C') features."""
        if self.sampling == "fps":
            centre_idx = farthest_point_sample(xyz, self.centroids)
        else:
            noise = torch.rand(xyz.shape[:2], generator=generator, device=xyz.device)
            centre_idx = noise.argsort(dim=1)[:, : self.centroids]
        centres = _gather(xyz, centre_idx)
        knn = torch.cdist(centres, xyz).topk(self.neighbours, dim=-1, largest=False).indices
        grouped = torch.cat([_gather(xyz, knn) - centres.unsqueeze(2), _gather(feats, knn)], dim=-1)
        return centres, self.mlp(grouped).amax(dim=2)


class PointSetEncoder(nn.Module):
    """Crop-frame (B, N, 6) xyz+rgb points -> (B, T, D) tokens, T = the first level's centres.

    Each token is a first-level centre's feature joined with the feature of its nearest centre at
    every deeper level (a one-neighbour feature propagation), so tokens see several scales.
    """

    def __init__(self, config: PointEncoderConfig, out_dim: int) -> None:
        super().__init__()
        self.config = config
        levels = []
        in_features = 6
        for widths, m, k in zip(config.mlps, config.centroids, config.neighbours, strict=True):
            levels.append(SetAbstraction(in_features, widths, m, k, config.sampling))
            in_features = levels[-1].out_features
        self.levels = nn.ModuleList(levels)
        joined = 3 + sum(level.out_features for level in levels)
        self.head = nn.Sequential(
            nn.Linear(joined, out_dim), nn.GELU(), nn.Linear(out_dim, out_dim)
        )
        self.register_buffer("centre", torch.tensor(_CENTRE), persistent=False)

    def forward(
        self, points: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Encode crop-frame points (metres, rgb in [0, 1]); N must be >= the first centroids."""
        xyz = (points[..., :3] - self.centre) / _SCALE
        feats = torch.cat([xyz, points[..., 3:] * 2 - 1], dim=-1)
        outputs = []
        for level in self.levels:
            xyz, feats = level(xyz, feats, generator)
            outputs.append((xyz, feats))
        first_xyz, first_feats = outputs[0]
        parts = [first_xyz, first_feats]
        for deeper_xyz, deeper_feats in outputs[1:]:
            nearest = torch.cdist(first_xyz, deeper_xyz).argmin(dim=-1)
            parts.append(_gather(deeper_feats, nearest))
        return self.head(torch.cat(parts, dim=-1))
