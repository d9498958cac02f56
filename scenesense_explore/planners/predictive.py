"""The prediction-aware frontier explorer: the frontier explorer reading a predicted layer.

Where the layer predicts the unknown space, that prediction replaces the collision policy:
voxels predicted occupied with a vote of at least ``hard_vote`` are obstacles for fcl like
observed ones, the rest is passable at a price, a soft cost per metre of ``soft_weight``
times the predicted occupancy that OMPL's optimising planner (BIT*) minimises with the path
length, integrated along each motion. Observed occupied space is always a hard obstacle; a
path through predicted-free space is checked again as the map observes it, so a wrong
prediction costs a replan, never a collision. Unknown space no prediction covers follows the
base ``policy``. The frontier gain counts the unknown volume predicted free (each voxel
weighted by the share of samples that call it free, or with ``agreement_gain`` trusted as far
as the samples agree), and views stop at predicted walls as at observed ones. With
``dead_end_m2``, a frontier whose unobserved side is a pocket the layer predicts closed
(predicted walls and observed space all round, smaller than that area) ranks lower in
proportion to the pocket's area: the MapEx idea of predicted dead ends, on the band's columns.
Both were judged on validation houses and left off (neither shortened exploration:
``experiments/results/gain_validation/``).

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
from scipy import ndimage

from scenesense_explore.mapping import OCCUPIED, UNKNOWN, OccupancyMap, PredictedLayer
from scenesense_explore.planners.explorer import ExplorerConfig, FrontierExplorer
from scenesense_explore.planners.frontiers import Frontier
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
    # a predicted voxel gains 1 - agreement * p instead of 1 - p: a split vote counts as
    # unknown, only an agreed prediction of occupied space as nothing to see
    agreement_gain: bool = False
    # m²: a frontier opening onto a predicted-closed pocket smaller than this has its utility
    # scaled by the pocket's share of it (0: off)
    dead_end_m2: float = 0.0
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
        if self.dead_end_m2 < 0:
            raise ValueError("dead_end_m2 must be >= 0 square metres")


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
        trust = np.isfinite(pred).astype(np.float32)
        if self.config.agreement_gain:
            grid = self.grid
            trust *= np.nan_to_num(self.prior.window(grid.key_lo, pred.shape, agreement=True))
        gain = np.where(unknown, 1.0 - trust * np.nan_to_num(pred), 0.0).sum(axis=2)
        return gain, (self.grid.states == OCCUPIED).any(axis=2) | self.predicted_walls()

    def predicted_walls(self) -> np.ndarray:
        """Columns with a body-band voxel predicted occupied more likely than not."""
        body = self._pred[:, :, : self.band.shape[2]]
        return (np.nan_to_num(body, nan=0.0) >= 0.5).any(axis=2)

    def reweigh(self, frontiers: list[Frontier]) -> list[Frontier]:
        area = self.config.dead_end_m2
        if self._pred is None or area <= 0 or not frontiers:
            return frontiers
        factors = pocket_factors(
            frontiers,
            (self.band == UNKNOWN).all(axis=2) & ~self.predicted_walls(),
            self.grid.voxel_size,
            area,
        )
        for frontier, factor in zip(frontiers, factors, strict=True):
            frontier.utility *= factor
        return sorted(frontiers, key=lambda f: -f.utility)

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


def pocket_factors(
    frontiers: list[Frontier], open_columns: np.ndarray, voxel_size: float, area_m2: float
) -> list[float]:
    """Per frontier, min(1, area of the open columns next to it / ``area_m2``): the open
    columns (unobserved, not predicted walls; (nx, ny) bool) form 8-connected pockets, and a
    frontier opens onto those that touch its cells or their neighbours."""
    labels, _ = ndimage.label(open_columns, structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel()) * voxel_size**2
    sizes[0] = 0.0
    nx, ny = open_columns.shape
    offsets = np.array([(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)])
    factors = []
    for f in frontiers:
        around = (f.cells[:, None, :] + offsets[None]).reshape(-1, 2)
        inside = (around >= 0).all(axis=1) & (around[:, 0] < nx) & (around[:, 1] < ny)
        touched = np.unique(labels[around[inside, 0], around[inside, 1]])
        factors.append(min(1.0, float(sizes[touched].sum()) / area_m2))
    return factors
