"""The prediction-aware frontier explorer: the frontier explorer reading a predicted layer.

Where the layer predicts the unknown space, that prediction replaces the collision policy:
voxels predicted occupied with a vote of at least ``hard_vote`` are obstacles for fcl like
observed ones, the rest is passable at a price, a soft cost per metre of ``soft_weight``
times the predicted occupancy that OMPL's optimising planner (BIT*) minimises with the path
length, integrated along each motion. Observed occupied space is always a hard obstacle; a
path through predicted-free space is checked again as the map observes it, so a wrong
prediction costs a replan, never a collision. Unknown space no prediction covers follows the
base ``policy``. The frontier gain counts the unknown volume predicted free (each voxel
weighted by the share of samples that call it free), and views stop at predicted walls as
at observed ones.

With ``beyond_m``, a frontier's viewpoint may lie past it, in unknown space predicted free
(every voxel of the body band predicted, none with a vote above ``beyond_vote``): the robot
then drives through the frontier into the room it predicts instead of stopping at its edge,
and looks on, away from the frontier, when it gets there. On validation houses this made even
the oracle slower (``experiments/results/beyond_validation/``), so it is off by default.

With no layer (``prior=None``) or an empty one it plans exactly as the frontier explorer
with the same OMPL planner and budget: the baseline that isolates the prediction's effect.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scenesense_explore.mapping import OCCUPIED, UNKNOWN, OccupancyMap, PredictedLayer
from scenesense_explore.planners.explorer import ExplorerConfig, FrontierExplorer
from scenesense_explore.planners.interface import Plan
from scenesense_explore.planners.ompl_planner import OmplConfig, SoftCost

SOFT_PLANNER = OmplConfig(planner="BITstar", iterations=1000)


@dataclass(frozen=True)
class PredictiveConfig(ExplorerConfig):
    """``ExplorerConfig`` plus how predictions are used. ``soft_weight``: extra metres of path
    per metre driven through space predicted occupied with probability 1 (0: predictions
    only change obstacles and gains). ``hard_vote``: predicted probability from which an
    unknown voxel is an obstacle."""

    soft_weight: float = 2.0
    hard_vote: float = 0.75
    predicted_gain: bool = True
    beyond_m: tuple[float, ...] = ()  # distances past a frontier's centre tried for viewpoints
    beyond_vote: float = 0.25  # a viewpoint past a frontier: no band voxel voted above this
    ompl: OmplConfig = field(default_factory=lambda: SOFT_PLANNER)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.soft_weight < 0:
            raise ValueError("soft_weight must be >= 0")
        if not 0.0 < self.hard_vote <= 1.0:
            raise ValueError("hard_vote must be in (0, 1]")
        if self.soft_weight > 0 and self.ompl.planner == "RRTConnect":
            raise ValueError("soft costs need an optimising OMPL planner (BITstar, RRTstar)")
        object.__setattr__(self, "beyond_m", tuple(float(d) for d in self.beyond_m))
        if any(d <= 0 for d in self.beyond_m):
            raise ValueError("beyond_m distances must be > 0 metres")
        if not 0.0 <= self.beyond_vote < self.hard_vote:
            raise ValueError("beyond_vote must be in [0, hard_vote)")


class PredictiveExplorer(FrontierExplorer):
    """Frontier explorer that plans with a ``PredictedLayer`` passed as ``prior``."""

    config: PredictiveConfig
    config_class = PredictiveConfig

    def __init__(self, config: PredictiveConfig | None = None) -> None:
        super().__init__(config or PredictiveConfig())
        self.prior: PredictedLayer | None = None
        self._soft: SoftCost | None = None
        self._pred: np.ndarray | None = None

    def plan(self, occ_map: OccupancyMap, pose: np.ndarray, prior: Any = None) -> Plan:
        if prior is not None and not isinstance(prior, PredictedLayer):
            raise TypeError(f"prior must be a PredictedLayer, got {type(prior).__name__}")
        self.prior = prior
        return super().plan(occ_map, pose, prior)

    def cache_key(self, occ_map: OccupancyMap) -> tuple:
        prior = self.prior
        return (*super().cache_key(occ_map), id(prior), getattr(prior, "version", None))

    def predicted_band(self) -> np.ndarray | None:
        """Predicted probability of the band grid's unknown voxels (NaN: none), or None
        without predictions."""
        if self.prior is None or len(self.prior) == 0:
            return None
        grid = self.grid
        pred = self.prior.window(grid.key_lo, grid.states.shape)
        return np.where(grid.states == UNKNOWN, pred, np.nan)

    def obstacle_mask(self) -> np.ndarray:
        base = super().obstacle_mask()
        self._pred = pred = self.predicted_band()
        self._soft = None
        if pred is None:
            return base
        body = pred[:, :, : self.band.shape[2]]
        predicted = np.isfinite(body)
        hard = predicted & (body >= self.config.hard_vote)
        obstacles = (base & ~predicted) | hard | (self.band == OCCUPIED)
        if self.config.soft_weight > 0:
            soft = np.where(predicted & ~hard, body, 0.0).max(axis=2)
            soft[obstacles.any(axis=2)] = 0.0
            if soft.any():
                origin = self.grid.key_lo[:2] * self.grid.voxel_size
                self._soft = SoftCost(self.config.soft_weight * soft, origin, self.grid.voxel_size)
        return obstacles

    def soft_cost(self) -> SoftCost | None:
        return self._soft

    def gain_inputs(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        pred = self._pred
        if pred is None or not self.config.predicted_gain:
            return None, None
        unknown = self.grid.states == UNKNOWN
        free_share = np.where(np.isfinite(pred), 1.0 - np.nan_to_num(pred), 1.0)
        gain = np.where(unknown, free_share, 0.0).sum(axis=2)
        body = pred[:, :, : self.band.shape[2]]
        walls = (np.nan_to_num(body, nan=0.0) >= 0.5).any(axis=2)
        return gain, (self.grid.states == OCCUPIED).any(axis=2) | walls

    def beyond_inputs(self) -> tuple[np.ndarray | None, tuple[float, ...]]:
        pred = self._pred
        if pred is None or not self.config.beyond_m:
            return None, ()
        body = pred[:, :, : self.band.shape[2]]
        unknown = (self.band == UNKNOWN).all(axis=2)
        confident = np.isfinite(body).all(axis=2) & (
            np.nan_to_num(body).max(axis=2) <= self.config.beyond_vote
        )
        return unknown & confident, self.config.beyond_m
