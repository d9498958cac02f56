"""The frontier explorer: frontiers -> goal -> OMPL path checked by fcl, once per cycle."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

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
    clusters,
    frontier_mask,
    score_frontiers,
)
from scenesense_explore.planners.interface import Candidate, Plan, escape_point, timed
from scenesense_explore.planners.ompl_planner import OmplConfig, SoftCost, plan_path
from scenesense_explore.planners.tour import MAX_TOUR, tour_first
from scenesense_explore.robots import DEFAULT_ROBOT, RobotSpec

GOAL_RULES = ("utility", "nearest", "tour")
VIEWPOINT_RULES = ("in_sight", "nearest")


@dataclass(frozen=True)
class ExplorerConfig:
    """How the explorer sees space and picks goals. Metres unless noted.

    Goal selection ``utility`` maximises gain * exp(-(path cost + turn cost) / ``length_scale``)
    (gain in m³ of unknown space visible from the frontier's viewpoint; turn cost
    ``turn_cost`` metres per radian from the robot's heading to the viewpoint's bearing);
    ``nearest`` takes the frontier with the shortest grid path; ``tour`` takes the first stop
    of the shortest tour from the robot through the ``tour_size`` frontiers of best utility
    (as FUEL orders its frontiers: finish what is near before leaving it). On validation
    houses the tour was slower for every method (``experiments/results/tour_validation/``),
    so ``utility`` is the default.

    A frontier's viewpoint is the reachable collision-free column nearest its centroid:
    ``in_sight`` takes the nearest that sees the frontier's middle cell past every observed
    obstacle within sensor range, so that it is not behind a wall; frontiers with no such
    viewpoint are targeted only when no other is.
    A frontier still open once its viewpoint is reached and faced is given up; it is tried
    again once a viewpoint ``retry_nearer_m`` nearer to it is reachable (``inf``: never).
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
    turn_cost: float = 0.5  # metres of path per radian of turning (cruise speed / turn rate)
    min_frontier_cells: int = 5
    goals_to_try: int = 4
    look_radius: float = 0.3  # a goal this close is looked at by turning in place
    viewpoint_rule: str = "in_sight"
    retry_nearer_m: float = 0.5  # metres nearer a given-up frontier must be retried from
    tour_size: int = 6  # frontiers the ``tour`` goal rule orders
    ompl: OmplConfig = field(default_factory=OmplConfig)

    def __post_init__(self) -> None:
        if self.policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {self.policy!r}")
        if self.goal_rule not in GOAL_RULES:
            raise ValueError(f"goal_rule must be one of {GOAL_RULES}, got {self.goal_rule!r}")
        if self.viewpoint_rule not in VIEWPOINT_RULES:
            raise ValueError(
                f"viewpoint_rule must be one of {VIEWPOINT_RULES}, got {self.viewpoint_rule!r}"
            )
        if not self.retry_nearer_m > 0:
            raise ValueError(f"retry_nearer_m must be > 0 (inf: never), got {self.retry_nearer_m}")
        if not 2 <= self.tour_size <= MAX_TOUR:
            raise ValueError(f"tour_size must be in [2, {MAX_TOUR}], got {self.tour_size}")

    @property
    def check_radius(self) -> float:
        return self.robot_radius + self.safety_margin


# the turn cost chosen on validation houses for the default robot (cruise 0.7 m/s, 1.5 rad/s)
_TURN_COST_DEFAULT = ExplorerConfig.turn_cost
_TURN_METRES_DEFAULT = DEFAULT_ROBOT.cruise_speed / DEFAULT_ROBOT.max_turn_rate


def explorer_robot_settings(robot: RobotSpec) -> dict[str, Any]:
    """The explorer's settings for a platform: its body (the safety margins' cylinder), and
    a turn cost scaled with the path the robot would drive in the time a radian of turning
    takes, relative to the default robot's (for which it was chosen)."""
    turn_metres = robot.cruise_speed / robot.max_turn_rate
    return {
        "robot_radius": robot.radius,
        "robot_height": robot.height,
        "turn_cost": _TURN_COST_DEFAULT * turn_metres / _TURN_METRES_DEFAULT,
    }


class FrontierExplorer:
    """Plans from the running map. Keeps the footprint the robot has swept (known free)."""

    def __init__(self, config: ExplorerConfig | None = None) -> None:
        self.config = config or ExplorerConfig()
        self._swept: set[tuple[int, int]] = set()
        self._given_up: dict[tuple[int, int], float] = {}  # column -> stand-off (m)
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
        """Stop targeting these frontier columns (their viewpoint was reached and they stayed
        open: the camera cannot resolve them from there) until a viewpoint at least
        ``retry_nearer_m`` nearer to them than this one becomes reachable."""
        for i, j in (frontier.cells + frontier.key_lo).tolist():
            self._given_up[i, j] = min(frontier.standoff, self._given_up.get((i, j), np.inf))

    @staticmethod
    def _mask(keys: Collection[tuple[int, int]], grid: BandGrid) -> np.ndarray:
        mask = np.zeros(grid.states.shape[:2], dtype=bool)
        if keys:
            idx = np.array(list(keys)) - grid.key_lo[:2]
            ok = np.all((idx >= 0) & (idx < mask.shape), axis=1)
            mask[idx[ok, 0], idx[ok, 1]] = True
        return mask

    @property
    def ignored(self) -> np.ndarray:
        """The given-up frontier columns, on the current grid (they change no obstacle)."""
        return self._mask(self._given_up, self.grid)

    def frontiers(self) -> list[Frontier]:
        """This map's frontier clusters: the ones never given up, largest first, then the
        given-up ones that may be tried again (see ``retries``)."""
        mask = frontier_mask(self.band, self.swept)
        ignored = self.ignored
        fresh = clusters(self.grid, mask & ~ignored, self.config.min_frontier_cells)
        return fresh + self.retries(mask & ignored)

    def retries(self, given_up: np.ndarray | None = None) -> list[Frontier]:
        """Clusters of still-open given-up columns (``given_up``: their mask, if known), each
        to be targeted again only from a viewpoint nearer than ``retry_within`` to its
        centroid (none if never retried)."""
        if np.isinf(self.config.retry_nearer_m) or not self._given_up:
            return []
        if given_up is None:
            given_up = frontier_mask(self.band, self.swept) & self.ignored
        retries = clusters(self.grid, given_up, self.config.min_frontier_cells)
        for f in retries:
            keys = (f.cells + f.key_lo).tolist()
            standoff = float(np.median([self._given_up[i, j] for i, j in keys]))
            f.retry_within = standoff - self.config.retry_nearer_m
        return [f for f in retries if f.retry_within > 0]

    def update_checker(self, occ_map: OccupancyMap) -> FclCollisionChecker:
        """Rebuild the band grid and the fcl obstacles from the current map; reused while
        neither the map nor the swept columns have changed since."""
        version = self.cache_key(occ_map)
        if self.checker is not None and version == self._version:
            return self.checker
        cfg = self.config
        top = max(cfg.gain_height, cfg.robot_height)
        self.grid = band_grid(occ_map, cfg.floor_clearance, top)
        v = occ_map.voxel_size
        band_layers = int(np.ceil((cfg.robot_height - cfg.floor_clearance) / v))
        self.band = self.grid.states[:, :, :band_layers]
        self.swept = self._mask(self._swept, self.grid)
        self.obstacles = self.obstacle_mask()
        self.checker = FclCollisionChecker(
            self.obstacles,
            self.grid.key_lo,
            v,
            cfg.check_radius,
            (cfg.floor_clearance, cfg.robot_height),
        )
        self._version = version
        return self.checker

    config_class: type[ExplorerConfig] = ExplorerConfig

    @classmethod
    def from_settings(cls, **settings: Any) -> FrontierExplorer:
        """The explorer from plain settings (``config_class`` fields; ``ompl`` may be a
        mapping of ``OmplConfig`` fields, which override the config's default planner), as
        a method preset or a sweep config gives them."""
        names = {f.name for f in dataclasses.fields(cls.config_class)}
        unknown = set(settings) - names
        if unknown:
            raise ValueError(
                f"unknown {cls.__name__} settings {sorted(unknown)}; valid: {sorted(names)}"
            )
        ompl = settings.get("ompl")
        if isinstance(ompl, Mapping):
            default = vars(cls.config_class().ompl)
            settings = {**settings, "ompl": OmplConfig(**{**default, **ompl})}
        return cls(cls.config_class(**settings))

    def still_valid(self, occ_map: OccupancyMap, pose: np.ndarray, plan: Plan) -> bool:
        """The rest of the plan's path (``plan.path``, from the robot) is collision-free in
        today's map."""
        if plan.path is None or len(plan.path) < 2:
            return True
        return self.update_checker(occ_map).path_free(plan.path)

    def goal_still_open(self, occ_map: OccupancyMap, plan: Plan) -> bool:
        """The plan's frontier is still (mostly) frontier: the stop-and-plan loop drops a
        goal that has closed."""
        return plan.detail is None or self.frontier_still_open(plan.detail, occ_map)

    def arrived(self, plan: Plan, occ_map: OccupancyMap) -> None:
        """The robot reached the goal and faced the frontier: if it is still open, the camera
        cannot resolve it from where the robot can stand, so it is never targeted again."""
        if plan.detail is not None and self.frontier_still_open(plan.detail, occ_map):
            self.give_up(plan.detail)

    def frontier_still_open(self, frontier: Frontier, occ_map: OccupancyMap) -> bool:
        """True while at least a fifth of the frontier's cells are still frontier in the
        map."""
        self.update_checker(occ_map)
        mask = frontier_mask(self.band, self.swept)
        idx = frontier.cells + (frontier.key_lo - self.grid.key_lo[:2])
        ok = np.all((idx >= 0) & (idx < mask.shape), axis=1)
        return mask[idx[ok, 0], idx[ok, 1]].sum() >= 0.2 * len(idx)

    def nav_grid(self, relaxed: bool = False) -> np.ndarray:
        """Columns where the check cylinder is clear (measured between column centres, with
        half a column to spare unless ``relaxed``): the grid for path costs. Relaxed, it
        also passes gaps the collision check allows only just."""
        clearance = ndimage.distance_transform_edt(~self.obstacles.any(axis=2))
        clearance *= self.grid.voxel_size
        spare = 0.0 if relaxed else self.grid.voxel_size / 2
        return clearance > self.config.check_radius + spare

    def cache_key(self, occ_map: OccupancyMap) -> tuple:
        """What the band grid and the fcl obstacles depend on."""
        return (id(occ_map), occ_map.scans, len(self._swept))

    def obstacle_mask(self) -> np.ndarray:
        """The band voxels fcl treats as obstacles (this planner: observed ones and its
        policy's unknown columns)."""
        return obstacle_voxels(self.band, self.config.policy, self.swept)

    def soft_cost(self) -> SoftCost | None:
        """Extra path cost per column for OMPL (none here: paths are shortest)."""
        return None

    def gain_inputs(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Per-column voxels a view would gain and columns that block the view (None: count
        unknown voxels and stop at observed obstacles)."""
        return None, None

    def beyond_inputs(self) -> tuple[np.ndarray | None, tuple[float, ...]]:
        """Unknown columns where a viewpoint past its frontier may stand, and how far past
        the frontier's centre to look for one (none here: viewpoints stay in known space)."""
        return None, ()

    def reweigh(self, frontiers: list[Frontier]) -> list[Frontier]:
        """The scored frontiers, best utility first, after any change to their utilities
        (none here)."""
        return frontiers

    def plan(self, occ_map: OccupancyMap, pose: np.ndarray, prior: Any = None) -> Plan:
        """One planning cycle: frontiers, escape if inside the margin, goal choice, OMPL path,
        path check. ``prior`` (a predicted layer) is not used by this planner."""
        cfg = self.config
        t0 = time.perf_counter()
        self.record_pose(pose, occ_map.voxel_size)
        checker = self.update_checker(occ_map)
        frontiers = self.frontiers()
        overlays = {"frontiers": np.array([f.centroid for f in frontiers]).reshape(-1, 2)}
        xy = np.asarray(pose[:2], float)
        if not frontiers:
            return timed(Plan("no_frontiers", overlays=overlays), t0)
        if not checker.is_free(xy[0], xy[1]):
            escape = escape_point(xy, lambda p: self.checker.is_free(p[0], p[1]))
            if escape is None:
                return timed(Plan("start_in_collision", overlays=overlays), t0)
            return timed(Plan("escape", np.stack([xy, escape]), overlays=overlays), t0)
        nav = self.nav_grid()
        scored = self._score(frontiers, nav, pose, checker)
        if not scored:  # e.g. the robot stands where the grid cuts it off from open space
            nav = self.nav_grid(relaxed=True)
            scored = self._score(frontiers, nav, pose, checker)
        scored = [f for f in scored if f.retry_allowed]
        scored = self.reweigh([f for f in scored if f.in_sight] or scored)
        if not scored and all(f.retry_within is not None for f in frontiers):
            return timed(Plan("no_frontiers", overlays=overlays), t0)
        if cfg.goal_rule == "nearest":
            scored.sort(key=lambda f: f.cost)
        elif cfg.goal_rule == "tour":
            scored = tour_first(
                scored, nav, self.grid, xy, float(pose[2]), cfg.turn_cost, cfg.tour_size
            )
        candidates = [Candidate(f.viewpoint, f.utility, f.face_point) for f in scored]
        for frontier in scored[: cfg.goals_to_try]:
            plan = self._plan_to(frontier, xy, checker, candidates, overlays)
            if plan is not None:
                return timed(plan, t0)
        status = "no_path" if scored else "no_reachable_frontier"
        return timed(Plan(status, candidates=candidates, overlays=overlays), t0)

    def _score(
        self,
        frontiers: list[Frontier],
        nav: np.ndarray,
        pose: np.ndarray,
        checker: FclCollisionChecker,
    ) -> list[Frontier]:
        """The frontiers with a viewpoint reachable over ``nav``, scored, best first."""
        cfg = self.config
        return score_frontiers(
            frontiers,
            self.grid,
            nav,
            np.asarray(pose[:2], float),
            cfg.sensor_range,
            cfg.length_scale,
            checker.is_free,
            float(pose[2]),
            cfg.turn_cost,
            *self.gain_inputs(),
            *self.beyond_inputs(),
            in_sight=cfg.viewpoint_rule == "in_sight",
        )

    def _plan_to(
        self,
        frontier: Frontier,
        xy: np.ndarray,
        checker: FclCollisionChecker,
        candidates: list[Candidate],
        overlays: dict[str, np.ndarray],
    ) -> Plan | None:
        """A plan to the frontier's viewpoint: a turn in place when the robot already stands
        there, else an OMPL path that the fcl check accepts (None if there is none)."""
        common = dict(
            face=frontier.face_point,
            utility=frontier.utility,
            candidates=candidates,
            overlays=overlays,
            detail=frontier,
        )
        if np.hypot(*(frontier.viewpoint - xy)) <= self.config.look_radius:
            return Plan("ok", xy[None], goal=xy, look_on_arrival=True, **common)
        path = plan_path(
            checker.is_free,
            xy,
            frontier.viewpoint,
            self.grid.bounds_xy,
            self.config.ompl,
            self.soft_cost(),
        )
        if path is None or not checker.path_free(path):
            return None
        return Plan("ok", path, goal=frontier.viewpoint, **common)
