"""The Gymnasium exploration environment: a MuJoCo robot with an RGB-D camera in a house."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from scenesense_explore.env.robot import Robot, RobotConfig
from scenesense_explore.env.topdown import map_picture
from scenesense_explore.houses import House, make_house, seeds_for
from scenesense_explore.mapping import (
    PAPER_CROP_SHAPE,
    IntegrationStats,
    MapConfig,
    OccupancyMap,
)
from scenesense_explore.metrics.coverage import CoverageTracker
from scenesense_explore.robots import RobotSpec
from scenesense_explore.sensors import CameraConfig, Frame, RGBDCamera

ACTION_TYPES = ("velocity", "discrete", "waypoint")
OBSERVATION_KEYS = ("rgb", "depth", "pose", "local_map")
DISCRETE_ACTIONS = ("forward 0.25 m", "turn left 30 deg", "turn right 30 deg")


class SceneSenseExploreEnv(gym.Env):
    """Explore a house: observe as much of it as possible, without hitting anything.

    * ``house``: a procedural seed, a mesh path, or None to draw a new house from ``split``
      (among its first ``house_pool`` seeds) at every reset.
    * ``action_type``: ``"velocity"`` (Box [-1, 1]^2: linear and angular velocity as fractions
      of the robot's limits, held for ``control_dt`` seconds), ``"discrete"`` (forward 0.25 m,
      turn left 30 deg, turn right 30 deg, as in Habitat's exploration tasks) or
      ``"waypoint"`` (Box [-1, 1]^2: a target (x, y) in the robot frame, in units of
      ``waypoint_range`` metres, reached by a built-in turn-then-drive follower).
    * Observations (a Dict, any subset of ``OBSERVATION_KEYS``): ``rgb`` uint8 (H, W, 3),
      ``depth`` float32 metres (0 = no return), ``pose`` float32 (x, y, yaw) and ``local_map``
      int8 crop around the robot (-1 unknown, 0 free, 1 occupied; world-axis aligned). The
      images are the current frame; the map (and coverage) hold the frames the camera's
      ``latency`` has delivered.
    * Reward: newly observed volume (m³) minus ``collision_penalty`` for each second in
      contact. ``terminated`` when coverage reaches ``coverage_target``; ``truncated`` when the
      simulated time exceeds ``time_limit_s`` (the registered env also has a step limit).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        house: int | str | Path | House | None = None,
        split: str = "train",
        house_pool: int = 64,
        camera: CameraConfig | None = None,
        map_config: MapConfig | None = None,
        crop_shape: tuple[int, int, int] = PAPER_CROP_SHAPE,
        robot: RobotConfig | RobotSpec | str | Mapping[str, Any] | None = None,
        action_type: str = "velocity",
        observations: tuple[str, ...] = OBSERVATION_KEYS,
        control_dt: float = 0.1,
        waypoint_range: float = 2.0,
        coverage_target: float = 0.9,
        collision_penalty: float = 1.0,
        time_limit_s: float = 600.0,
        random_start: bool = False,
        render_mode: str | None = None,
        house_options: Mapping[str, Any] | None = None,
    ) -> None:
        if action_type not in ACTION_TYPES:
            raise ValueError(f"action_type must be one of {ACTION_TYPES}, got {action_type!r}")
        unknown = set(observations) - set(OBSERVATION_KEYS)
        if unknown or not observations:
            raise ValueError(f"observations must be a non-empty subset of {OBSERVATION_KEYS}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        if not 0 < coverage_target <= 1:
            raise ValueError(f"coverage_target must lie in (0, 1], got {coverage_target}")
        self.camera_config = camera or CameraConfig(width=128, height=128)
        # the map's sensor model follows the camera's depth noise (evidence where it is noisy)
        self.map_config = (map_config or MapConfig()).for_camera(self.camera_config)
        self.robot_config = RobotConfig.of(robot)
        self.crop_shape = tuple(int(n) for n in crop_shape)
        self.action_type = action_type
        self.observation_keys = tuple(observations)
        self.control_dt = control_dt
        self.waypoint_range = waypoint_range
        self.coverage_target = coverage_target
        self.collision_penalty = collision_penalty
        self.time_limit_s = time_limit_s
        self.random_start = random_start
        self.render_mode = render_mode
        self._house_spec = house
        self.house_options = dict(house_options or {})
        self._split, self._pool = split, house_pool
        if house is None:
            seeds_for(split, 1)  # validate the split now, not at the first reset
        self._built_for: Any = object()
        self.overlays: dict[str, np.ndarray] = {}

        cam = self.camera_config
        obs = {
            "rgb": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8),
            "depth": spaces.Box(0.0, cam.max_range, (cam.height, cam.width), np.float32),
            "pose": spaces.Box(
                np.array([-1e4, -1e4, -np.pi], np.float32),
                np.array([1e4, 1e4, np.pi], np.float32),
                dtype=np.float32,
            ),
            "local_map": spaces.Box(-1, 1, self.crop_shape, np.int8),
        }
        self.observation_space = spaces.Dict({k: obs[k] for k in self.observation_keys})
        if action_type == "velocity":
            self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        elif action_type == "discrete":
            self.action_space = spaces.Discrete(3)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        if isinstance(self.action_space, spaces.Box):
            self._low, self._high = self.action_space.low.tolist(), self.action_space.high.tolist()
        self._needs_reset = True

    # ------------------------------------------------------------------ setup
    def _build(self, spec: Any) -> None:
        """(Re)build house-dependent objects; reused while the house stays the same."""
        if spec == self._built_for:
            return
        house = make_house(spec, **self.house_options)
        if not np.isclose(house.ground_truth.voxel_size, self.map_config.voxel_size):
            raise ValueError(
                f"map voxel_size {self.map_config.voxel_size} m must equal the ground truth's "
                f"{house.ground_truth.voxel_size} m: coverage compares them voxel for voxel"
            )
        self.house = house
        self.robot = Robot(self.house, self.robot_config)
        self.camera = RGBDCamera(self.house.mesh, self.camera_config)
        self.coverage = CoverageTracker(
            self.house.ground_truth,
            robot_radius=self.robot_config.radius,
            robot_height=self.robot_config.height,
        )
        (x0, y0, _), (x1, y1, _) = self.house.mesh.bounds
        self.bounds_xy = np.array([[x0, y0], [x1, y1]])
        self._built_for = spec

    def _start_pose(self) -> np.ndarray:
        if not self.random_start:
            return self.house.start_pose.copy()
        gt = self.house.ground_truth
        nav = np.argwhere(gt.navigable(self.robot_config.radius + 0.05, self.robot_config.height))
        i, j = nav[self.np_random.integers(len(nav))]
        return np.array([gt.centers(0)[i], gt.centers(1)[j], self.np_random.uniform(-np.pi, np.pi)])

    def _checked_start(self, start) -> np.ndarray:
        """A start pose given by the user: a finite (x, y, yaw) where the robot fits."""
        pose = np.asarray(start, dtype=float)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"start_pose must be a finite (x, y, yaw), got {pose.tolist()}")
        gt, robot = self.house.ground_truth, self.robot_config
        nav = gt.navigable(robot.radius, robot.height)
        i, j = gt.index_of(np.array([pose[0], pose[1], 0.0]))[:2]
        if not (0 <= i < nav.shape[0] and 0 <= j < nav.shape[1] and nav[i, j]):
            free = np.argwhere(nav)
            if len(free) == 0:
                raise ValueError(f"{self.house.name} has no spot where the robot fits")
            near = free[np.argmin(np.hypot(*(free - [i, j]).T))]
            raise ValueError(
                f"start ({pose[0]:.2f}, {pose[1]:.2f}) is not free for the robot (radius "
                f"{robot.radius} m) in {self.house.name}; the nearest free spot is "
                f"({gt.centers(0)[near[0]]:.2f}, {gt.centers(1)[near[1]]:.2f})"
            )
        return pose

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        spec = self._house_spec
        if spec is None:
            pool = seeds_for(self._split, self._pool)
            spec = pool[int(self.np_random.integers(len(pool)))]
        self._build(spec)
        self.map = OccupancyMap(self.map_config)
        options = options or {}
        if "start_pose" in options:
            pose = self._checked_start(options["start_pose"])
        else:
            pose = self._start_pose()
        self.coverage.reset(start_xy=pose[:2])
        self.robot.reset(pose)
        self.sim_time = 0.0
        self.collisions = 0
        self.collision_time = 0.0
        self.pose = self.robot.pose  # (x, y, yaw) after the last action, read once per step
        self.trajectory = [self.pose]
        self.overlays = {}
        self._needs_reset = False
        self._in_flight: deque[tuple[float, Frame]] = deque()  # (capture time s, frame)
        new_volume = self._observe(at_once=True)
        return self._observation(), self._info(new_volume)

    # ------------------------------------------------------------------ stepping
    def _check_action(self, action) -> int | tuple[float, float]:
        """The action as plain Python numbers (an index, or two floats) once it is valid."""
        if self.action_type == "discrete":
            if not (np.ndim(action) == 0 and float(action) in (0, 1, 2)):
                raise ValueError(
                    f"discrete action must be 0, 1 or 2 ({DISCRETE_ACTIONS}), got {action!r}"
                )
            return int(action)
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"{self.action_type} action must have shape (2,), got {a.shape}")
        (v0, v1), (lo0, lo1), (hi0, hi1) = a.tolist(), self._low, self._high  # Python floats
        if not (math.isfinite(v0) and math.isfinite(v1)):
            raise ValueError(f"action must be finite, got {[v0, v1]}")
        if not (lo0 - 1e-6 <= v0 <= hi0 + 1e-6 and lo1 - 1e-6 <= v1 <= hi1 + 1e-6):
            raise ValueError(f"action {[v0, v1]} is outside {self.action_space}")
        return v0, v1

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("the episode has ended (or never started): call reset() first")
        contact_s, onsets, duration = self._act(self._check_action(action))
        self.sim_time += duration
        self.collisions += onsets
        self.collision_time += contact_s
        self.pose = self.robot.pose
        self.trajectory.append(self.pose)
        new_volume = self._observe()
        reward = new_volume - self.collision_penalty * contact_s
        terminated = self.coverage.fraction >= self.coverage_target
        truncated = self.sim_time >= self.time_limit_s
        self._needs_reset = terminated or truncated
        return self._observation(), float(reward), terminated, truncated, self._info(new_volume)

    def _act(self, action: int | tuple[float, float]) -> tuple[float, int, float]:
        """Run a checked action; returns (contact seconds, contact onsets, simulated seconds)."""
        cfg = self.robot_config
        if self.action_type == "velocity":
            linear, angular = action
            return self.robot.step(
                linear * cfg.max_speed, angular * cfg.max_turn_rate, self.control_dt
            )
        if self.action_type == "discrete":
            x, y, yaw = self.robot.pose
            if action == 0:
                target = (x + 0.25 * np.cos(yaw), y + 0.25 * np.sin(yaw))
                return self.drive_to(np.array(target), None, timeout=3.0)
            turn = np.radians(30.0) * (1 if action == 1 else -1)
            return self.drive_to(None, yaw + turn, timeout=3.0)
        x, y, yaw = self.robot.pose
        dx, dy = action[0] * self.waypoint_range, action[1] * self.waypoint_range
        target = np.array(
            [x + dx * np.cos(yaw) - dy * np.sin(yaw), y + dx * np.sin(yaw) + dy * np.cos(yaw)]
        )
        return self.drive_to(target, None, timeout=8.0)

    def drive_to(
        self,
        target_xy: np.ndarray | None,
        target_yaw: float | None,
        timeout: float,
        tick: float = 0.05,
        tolerance: float = 0.03,
    ) -> tuple[float, int, float]:
        """Turn-then-drive follower: rotate towards the target, drive to it (or turn to the
        target heading). Stops at the target, at the timeout, or when blocked."""
        cfg = self.robot_config
        contact_s = elapsed = 0.0
        onsets = 0
        while elapsed < timeout - 1e-9:
            x, y, yaw = self.robot.pose
            if target_xy is not None:
                dx, dy = target_xy[0] - x, target_xy[1] - y
                dist = np.hypot(dx, dy)
                if dist < tolerance:
                    break
                err = _wrap(np.arctan2(dy, dx) - yaw)
                linear = min(cfg.max_speed, 1.5 * dist) * max(0.0, np.cos(err)) ** 4
                angular = np.clip(3.0 * err, -cfg.max_turn_rate, cfg.max_turn_rate)
            else:
                err = _wrap(target_yaw - yaw)
                if abs(err) < np.radians(1.0):
                    break
                linear, angular = 0.0, np.clip(3.0 * err, -cfg.max_turn_rate, cfg.max_turn_rate)
            c, n, dt = self.robot.step(linear, angular, tick)
            contact_s, onsets, elapsed = contact_s + c, onsets + n, elapsed + dt
        if elapsed == 0.0:  # already there: still advance time by one tick
            return self.robot.step(0.0, 0.0, tick)
        return contact_s, onsets, elapsed

    # ------------------------------------------------------------------ sensing
    def _observe(self, at_once: bool = False) -> float:
        """Capture a frame and map the frames whose perception latency has passed (all of
        them ``at_once``: the robot stood at its start before the episode)."""
        x, y, yaw = self.pose
        self.frame = self.camera.render(x, y, yaw, rng=self.np_random)
        self._in_flight.append((self.sim_time, self.frame))
        due = self.sim_time - self.camera_config.latency + 1e-9
        scans = []
        while self._in_flight and (at_once or self._in_flight[0][0] <= due):
            scans.append(self.map.integrate(self._in_flight.popleft()[1]))
        stats = self.last_scan = IntegrationStats.combined(scans)  # what this step mapped
        self.coverage.update(stats.new_keys)
        return stats.newly_observed * self.map_config.voxel_size**3

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {}
        keys = self.observation_keys
        if "rgb" in keys:
            obs["rgb"] = self.frame.rgb
        if "depth" in keys:
            obs["depth"] = self.frame.depth
        if "pose" in keys:
            obs["pose"] = self.pose.astype(np.float32)
        if "local_map" in keys:
            obs["local_map"] = self.map.crop(self.pose[:2], self.crop_shape)
        return obs

    def _info(self, new_volume: float) -> dict[str, Any]:
        return {
            "coverage": self.coverage.fraction,
            "floor_area_m2": self.coverage.floor_area_m2,
            "area_coverage": self.coverage.area_fraction,
            "reachable_floor_m2": self.coverage.reachable_floor_m2,
            "new_volume_m3": new_volume,
            "collisions": self.collisions,
            "collision_time_s": self.collision_time,
            "impact_speeds": tuple(self.robot.impact_speeds),
            "pose": self.pose.copy(),
            "sim_time_s": self.sim_time,
            "house": self.house.name,
        }

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self.picture()

    def picture(self, pixels_per_voxel: int = 4) -> np.ndarray:
        """The top-down picture of the map with the robot and the ``overlays`` (frontiers,
        path, goal, predicted columns and votes, true obstacles)."""
        return map_picture(
            self.map,
            self.bounds_xy,
            band=(0.0, self.robot_config.height),
            pixels_per_voxel=pixels_per_voxel,
            trajectory=np.array(self.trajectory),
            pose=self.robot.pose,
            robot_radius=self.robot_config.radius,
            frontiers=self.overlays.get("frontiers"),
            predicted=self.overlays.get("predicted"),
            predicted_vote=self.overlays.get("predicted_vote"),
            goal=self.overlays.get("goal"),
            path=self.overlays.get("path"),
            truth=self.overlays.get("truth"),
        )


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)
