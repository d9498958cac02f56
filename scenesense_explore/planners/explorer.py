"""The frontier explorer: frontiers -> goal -> OMPL path checked by fcl, once per cycle."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from scenesense_explore.mapping import OccupancyMap
from scenesense_explore.planners.collision import (
    POLICIES,
    BandGrid,
    FclCollisionChecker,
    band_grid,
    obstacle_voxels,
)
from scenesense_explore.planners.frontiers import (
    Frontier,
    cluster_frontiers,
    frontier_mask,
    score_frontiers,
)
from scenesense_explore.planners.ompl_planner import OmplConfig, plan_path

GOAL_RULES = ("utility", "nearest")


@dataclass(frozen=True)
class ExplorerConfig:
    """How the explorer sees space and picks goals. Metres unless noted.

    Goal selection ``utility`` maximises gain * exp(-path cost / ``length_scale``) (gain in m³
    of unknown space visible from the frontier's viewpoint); ``nearest`` takes the frontier
    with the shortest grid path.
    """

    policy: str = "conservative"
    goal_rule: str = "utility"
    robot_radius: float = 0.2
    robot_height: float = 1.0
    safety_margin: float = 0.08
    floor_clearance: float = 0.05  # the band starts this far above the floor surface
    gain_height: float = 2.3  # unknown volume counts up to this height
    sensor_range: float = 4.0
    length_scale: float = 6.0
    min_frontier_cells: int = 5
    goals_to_try: int = 4
    ompl: OmplConfig = field(default_factory=OmplConfig)

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {self.policy!r}")
        if self.goal_rule not in GOAL_RULES:
            raise ValueError(f"goal_rule must be one of {GOAL_RULES}, got {self.goal_rule!r}")

    @property
    def check_radius(self) -> float:
        return self.robot_radius + self.safety_margin


@dataclass
class Plan:
    """The outcome of one planning cycle."""

    status: str  # ok, escape, no_frontiers, no_reachable_frontier, no_path, start_in_collision
    path: np.ndarray | None = None
    frontier: Frontier | None = None
    frontiers: list[Frontier] = field(default_factory=list)
    compute_s: float = 0.0


class FrontierExplorer:
    """Plans from the running map. Keeps the footprint the robot has swept (known free)."""

    def __init__(self, config: ExplorerConfig | None = None) -> None:
        self.config = config or ExplorerConfig()
        self._swept: set[tuple[int, int]] = set()
        self._blacklist: set[tuple[int, int]] = set()  # frontier columns given up on
        self.checker: FclCollisionChecker | None = None
        self.grid: BandGrid | None = None
        self._version: tuple | None = None

    def record_pose(self, pose: np.ndarray, voxel_size: float) -> None:
        """Mark the columns under the robot's base, widened by its safety margin and half a
        voxel, as known free: the camera cannot see them, but the robot stands there."""
        r = self.config.check_radius + voxel_size / 2
        n = int(np.ceil(r / voxel_size))
        cx, cy = np.floor(np.asarray(pose[:2]) / voxel_size).astype(int)
        i, j = np.mgrid[cx - n : cx + n + 1, cy - n : cy + n + 1]
        centers = (np.stack([i, j], axis=-1) + 0.5) * voxel_size
        inside = np.hypot(centers[..., 0] - pose[0], centers[..., 1] - pose[1]) <= r
        self._swept.update(zip(i[inside].tolist(), j[inside].tolist(), strict=True))

    def give_up(self, frontier: Frontier) -> None:
        """Never target these frontier columns again (their viewpoint was reached and they
        stayed open: the camera cannot resolve them from where the robot can stand)."""
        keys = frontier.cells + frontier.key_lo
        self._blacklist.update((int(i), int(j)) for i, j in keys)

    @staticmethod
    def _mask(keys: set[tuple[int, int]], grid: BandGrid) -> np.ndarray:
        mask = np.zeros(grid.states.shape[:2], dtype=bool)
        if keys:
            idx = np.array(list(keys)) - grid.key_lo[:2]
            ok = np.all((idx >= 0) & (idx < mask.shape), axis=1)
            mask[idx[ok, 0], idx[ok, 1]] = True
        return mask

    @property
    def ignored(self) -> np.ndarray:
        """The given-up frontier columns, on the current grid (they change no obstacle)."""
        return self._mask(self._blacklist, self.grid)

    def update_checker(self, occ_map: OccupancyMap) -> FclCollisionChecker:
        """Rebuild the band grid and the fcl obstacles from the current map; reused while
        neither the map nor the swept columns have changed since."""
        version = (id(occ_map), occ_map.scans, len(self._swept))
        if self.checker is not None and version == self._version:
            return self.checker
        cfg = self.config
        top = max(cfg.gain_height, cfg.robot_height)
        self.grid = band_grid(occ_map, cfg.floor_clearance, top)
        v = occ_map.voxel_size
        band_layers = int(np.ceil((cfg.robot_height - cfg.floor_clearance) / v))
        self.band = self.grid.states[:, :, :band_layers]
        self.swept = self._mask(self._swept, self.grid)
        self.obstacles = obstacle_voxels(self.band, cfg.policy, self.swept)
        self.checker = FclCollisionChecker(
            self.obstacles,
            self.grid.key_lo,
            v,
            cfg.check_radius,
            (cfg.floor_clearance, cfg.robot_height),
        )
        self._version = version
        return self.checker

    def path_still_valid(self, occ_map: OccupancyMap, path: np.ndarray) -> bool:
        checker = self.update_checker(occ_map)
        return checker.path_free(path)

    def frontier_still_open(self, frontier: Frontier, occ_map: OccupancyMap) -> bool:
        """True while at least a fifth of the goal frontier's cells are still frontier in the
        map."""
        self.update_checker(occ_map)
        mask = frontier_mask(self.band, self.swept) & ~self.ignored
        idx = frontier.cells + (frontier.key_lo - self.grid.key_lo[:2])
        ok = np.all((idx >= 0) & (idx < mask.shape), axis=1)
        return mask[idx[ok, 0], idx[ok, 1]].sum() >= 0.2 * len(idx)

    def nav_grid(self) -> np.ndarray:
        """Columns where the check cylinder is (approximately) clear: the grid for path costs."""
        clearance = ndimage.distance_transform_edt(~self.obstacles.any(axis=2))
        clearance *= self.grid.voxel_size
        return clearance > self.config.check_radius + self.grid.voxel_size / 2

    def plan(self, occ_map: OccupancyMap, pose: np.ndarray) -> Plan:
        """One planning cycle: frontiers, escape if inside the margin, goal choice, OMPL path,
        path check."""
        cfg = self.config
        t0 = time.perf_counter()
        self.record_pose(pose, occ_map.voxel_size)
        checker = self.update_checker(occ_map)
        frontiers = cluster_frontiers(
            self.grid, self.band, cfg.min_frontier_cells, self.swept, self.ignored
        )
        if not frontiers:
            return self._done(Plan("no_frontiers", frontiers=frontiers), t0)
        if not checker.is_free(pose[0], pose[1]):
            escape = self.escape_point(np.asarray(pose[:2]))
            if escape is None:
                return self._done(Plan("start_in_collision", frontiers=frontiers), t0)
            path = np.stack([np.asarray(pose[:2], float), escape])
            return self._done(Plan("escape", path, frontiers=frontiers), t0)
        scored = score_frontiers(
            frontiers,
            self.grid,
            self.nav_grid(),
            np.asarray(pose[:2]),
            cfg.sensor_range,
            cfg.length_scale,
            checker.is_free,
        )
        if cfg.goal_rule == "nearest":
            scored.sort(key=lambda f: f.cost)
        for frontier in scored[: cfg.goals_to_try]:
            path = plan_path(
                checker.is_free,
                np.asarray(pose[:2]),
                frontier.viewpoint,
                self.grid.bounds_xy,
                cfg.ompl,
            )
            if path is not None and checker.path_free(path):
                return self._done(Plan("ok", path, frontier, frontiers), t0)
        status = "no_path" if scored else "no_reachable_frontier"
        return self._done(Plan(status, frontiers=frontiers), t0)

    def escape_point(self, xy: np.ndarray, max_distance: float = 0.6) -> np.ndarray | None:
        """The nearest collision-free position on rings around ``xy`` (5 cm apart, 24
        headings each), for a robot that has drifted inside its safety margin."""
        for radius in np.arange(0.05, max_distance + 1e-9, 0.05):
            for angle in np.linspace(0, 2 * np.pi, 24, endpoint=False):
                p = xy + radius * np.array([np.cos(angle), np.sin(angle)])
                if self.checker.is_free(p[0], p[1]):
                    return p
        return None

    @staticmethod
    def _done(plan: Plan, t0: float) -> Plan:
        plan.compute_s = time.perf_counter() - t0
        return plan
