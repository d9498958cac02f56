"""Run one exploration episode: a planner plugin drives the env's robot until the house is
explored, the planner runs out of goals, or time is up. Planning compute is charged to
simulated time by a latency model, so a slow computer costs the robot time.

Two loops share the env, the path follower, the metrics and the latency accounting, so every
method is compared in the same loop:

* ``stop_and_plan`` (the default, see ``LoopConfig``): plan, wait
  for the computer, drive to the goal, turn to face it, plan again.
* ``receding_horizon``: every ``replan_period_s`` of simulated time the planner
  plans again while the robot keeps following its current path; a plan requested at time t
  is usable at t + its latency. The robot switches to the new plan when its path is no
  longer valid, its goal is no longer wanted, or the new goal is worth ``1 + switch_margin``
  times the current one. It stands still only when it has nothing valid to follow, or when
  it turns in place to look: at a goal the planner asks it to look at, and (by default) at
  its goal's point on arrival. While it follows a path it plans from the point of that path
  nearest it, not from a pose that may lie inside the planner's safety margin.

In both loops a scan that newly observes an obstacle near the rest of the path has the path
checked again at once (``recheck_reach_m``), so a path through space the robot had not seen
is dropped when the camera sees what blocks it, not up to a cycle later.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from scenesense_explore.env import SceneSenseExploreEnv
from scenesense_explore.env.robot import RobotConfig, collision_boxes
from scenesense_explore.houses import House
from scenesense_explore.mapping import OCCUPIED, UNKNOWN, Costmap2D, MapConfig, PredictedLayer
from scenesense_explore.metrics import EpisodeRecorder
from scenesense_explore.planners import (
    METHODS,
    TRUSTS,
    FollowerConfig,
    PathFollower,
    Plan,
    Planner,
    distance_to_polyline,
    heading_error,
    make_method,
    polyline_length,
    polyline_prefix,
    polyline_suffix,
    resolve_method,
    seed_ompl,
    stop_speed,
    trusted_length,
    turning_arc,
)
from scenesense_explore.robots import DEFAULT_ROBOT, RobotSpec, robot_preset
from scenesense_explore.runners.latency import LatencyModel
from scenesense_explore.runners.prediction import PredictionConfig, PredictionWorker, make_source
from scenesense_explore.sensors import CameraConfig

LOOPS = ("stop_and_plan", "receding_horizon")  # the first is the default
_EPS = 1e-9


@dataclass(frozen=True)
class LoopConfig:
    """How the exploration loop cycles. Seconds, metres, degrees.

    The receding-horizon period and margin, and facing on arrival, were chosen on validation
    houses. The receding horizon stops less than stop-and-plan on the test houses, but on
    validation houses the optimistic one is slower to 90 % coverage, so stop-and-plan stays
    the default (see ``experiments/results/loop/``, ``experiments/results/loop_validation/``
    and ``experiments/results/baselines/``).
    """

    kind: str = LOOPS[0]
    replan_period_s: float = 1.0  # receding horizon: simulated seconds between cycles
    switch_margin: float = 0.5  # a new goal must be worth (1 + margin) x the current one
    same_goal_m: float = 0.5  # goals closer than this are the same goal
    check_period_s: float = 0.5  # stop_and_plan: how often the path and goal are re-checked
    initial_spin: bool = True  # turn a full circle before the first plan, as explorers do
    # receding horizon: on arrival turn to face the goal's point (as stop-and-plan does) before
    # the next plan, instead of going straight on with a plan made from the goal (chosen on
    # validation houses: faster to 80 and 90 % coverage, no longer stopped)
    face_on_arrival: bool = True
    face_tolerance_deg: float = 20.0  # turning to look ends with the point this close ahead
    face_gain: float = 2.5  # turn rate per radian of heading error, as a share of the maximum
    max_failures: int = 30  # consecutive failed plans, with nothing to follow, end as stuck
    max_idle_passes: int = 8  # loop passes without simulated time passing before it waits
    preplan_distance_m: float = 0.7  # this close to its goal, the cycle plans from the goal
    escape_arrival_m: float = 0.02  # an escape path out of the margin is followed this close
    escape_lookahead_m: float = 0.15
    moving_speed: float = 0.05  # m/s: slower, the robot counts as at rest when it switches
    # rolling turns onto a new path, on the first of these circles the planner accepts (m);
    # none: turn in place instead
    join_radii_m: tuple[float, ...] = (0.25, 0.12)
    join_turn_share: float = 0.8  # of the follower's top turn rate, on the joining circle
    join_points_m: tuple[float, ...] = (0.3, 0.6, 1.0, 1.5, 2.0)  # along the new path
    join_max_turn_deg: float = 90.0  # the sharpest corner allowed where the join meets the path
    # check the path again at once when a scan newly observes an obstacle within this far (m)
    # of the robot's body along the rest of it, not at the next cycle or check (a path through
    # unknown space met a corner the camera saw 0.6 s before the next cycle); None: off
    recheck_reach_m: float | None = 0.1

    def __post_init__(self) -> None:
        if self.kind not in LOOPS:
            raise ValueError(f"loop must be one of {LOOPS}, got {self.kind!r}")
        if self.replan_period_s <= 0 or self.check_period_s <= 0:
            raise ValueError("loop periods must be > 0 seconds")
        if self.switch_margin < 0:
            raise ValueError("switch_margin must be >= 0")
        if self.recheck_reach_m is not None and self.recheck_reach_m < 0:
            raise ValueError("recheck_reach_m must be >= 0 metres (or None: off)")


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything an episode depends on besides the house and the planner. Seconds, metres.

    ``method`` names a preset (``scenesense_explore.planners.METHODS``); ``planner`` replaces
    its plugin and ``planner_settings`` are merged into its settings. ``run_episode`` also
    takes a planner object directly. ``robot`` (a ``RobotSpec``, a preset name of
    ``ROBOT_PRESETS`` or a mapping) is the platform the env simulates, the follower drives
    (``follower.robot`` is set to it) and the method's planner keeps its margins for.
    """

    seed: int = 0
    method: str = "conservative"
    planner: str | None = None
    planner_settings: Mapping[str, Any] = field(default_factory=dict)
    loop: LoopConfig = field(default_factory=LoopConfig)
    follower: FollowerConfig = field(default_factory=FollowerConfig)
    latency: LatencyModel = field(default_factory=LatencyModel)
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(width=128, height=128))
    time_limit_s: float = 600.0
    coverage_target: float = 0.95
    clearance_margin_m: float = 0.08  # margin_time_s counts time closer than this to obstacles
    prediction: Mapping[str, Any] = field(default_factory=dict)  # overrides the method's
    start_pose: tuple[float, float, float] | None = None  # (x, y, yaw); None: the house's
    no_return_as_free: bool = False  # camera rays with no return mark free space (MapConfig)
    robot: RobotSpec = DEFAULT_ROBOT
    # what the robot trusts for stopping (planners.TRUSTS; None: the method's own, and a
    # method trusting what it plans through needs no cap beyond the follower's)
    stop_trust: str | None = None
    # "predicted" trust: unobserved band columns predicted occupied with a probability below
    # this count as free for stopping (the planner's own threshold is its hard_vote)
    stop_free_below: float = 0.5

    def __post_init__(self) -> None:
        robot = robot_preset(self.robot)
        object.__setattr__(self, "robot", robot)
        object.__setattr__(self, "follower", replace(self.follower, robot=robot))
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ValueError(f"time_limit_s must be > 0 seconds, got {self.time_limit_s}")
        if not 0 < self.coverage_target <= 1:
            raise ValueError(f"coverage_target must lie in (0, 1], got {self.coverage_target}")
        resolve_method(self.method, self.planner, self.planner_settings)  # a clear error now
        if self.stop_trust is not None and self.stop_trust not in TRUSTS:
            raise ValueError(f"stop_trust must be one of {TRUSTS} or None, got {self.stop_trust!r}")
        if not 0.0 < self.stop_free_below <= 1.0:
            raise ValueError(f"stop_free_below must lie in (0, 1], got {self.stop_free_below}")
        if self.trusted_for_stopping == "predicted" and self.prediction_config() is None:
            raise ValueError("stop_trust 'predicted' needs a method with a predicted layer")
        self.prediction_config()

    @property
    def trusted_for_stopping(self) -> str | None:
        """What the robot trusts for stopping where that caps its speed (None: no cap)."""
        return self.stop_trust or METHODS[self.method].stop_trust

    def prediction_config(self) -> PredictionConfig | None:
        """What fills the planner's predicted layer: the method's prediction settings with
        ``prediction`` merged in (None: the method predicts nothing)."""
        base = METHODS[self.method].prediction
        if base is None and not self.prediction:
            return None
        return PredictionConfig.from_settings({**(base or {}), **self.prediction})


@dataclass
class EpisodeResult:
    metrics: dict
    recorder: EpisodeRecorder
    env: SceneSenseExploreEnv
    end_reason: str

    def trajectory(self) -> np.ndarray:
        """(T, 5): time, x, y, yaw, coverage."""
        pos = np.array(self.recorder.positions)
        return np.column_stack([self.recorder.time_s, pos, self.recorder.coverage])


def run_episode(
    house: int | str | Path | House,
    config: EpisodeConfig | None = None,
    planner: Planner | None = None,
    progress: bool = False,
    on_step: Callable[[SceneSenseExploreEnv], None] | None = None,
) -> EpisodeResult:
    """Explore one house; see ``EpisodeConfig``. ``planner`` is any object that meets the
    ``Planner`` interface (default: built from the config's method). ``on_step`` is called
    with the env after every env step (data generation records from it)."""
    cfg = config or EpisodeConfig()
    seeded = seed_ompl(cfg.seed)
    if planner is None:
        planner = make_method(cfg.method, cfg.planner, cfg.planner_settings, robot=cfg.robot)
    elif not isinstance(planner, Planner):
        raise TypeError(f"{type(planner).__name__} does not meet the Planner interface")
    return EpisodeRunner(house, cfg, planner, progress, on_step).run(seeded)


class Mode(enum.Enum):
    """What the robot is doing: the episode runner is always in exactly one of these."""

    PLANNING = "planning"  # nothing to follow: the next cycle plans
    WAITING = "waiting"  # nothing to follow: standing still while a plan is computed
    FOLLOWING = "following"  # driving along a planned path
    ESCAPING = "escaping"  # driving precisely along an escape path out of the safety margin
    LOOKING = "looking"  # turning in place to face a plan's point
    DONE = "done"  # the loop ended the episode (frontiers exhausted, stuck)


# the modes each mode may change to; every change goes through ``EpisodeRunner.transition``
_ENDS_OR_MOVES = frozenset({Mode.FOLLOWING, Mode.ESCAPING, Mode.DONE})
TRANSITIONS: dict[Mode, frozenset[Mode]] = {
    Mode.PLANNING: _ENDS_OR_MOVES | {Mode.WAITING, Mode.LOOKING},
    Mode.WAITING: _ENDS_OR_MOVES | {Mode.PLANNING, Mode.LOOKING},
    Mode.FOLLOWING: _ENDS_OR_MOVES | {Mode.PLANNING, Mode.WAITING},
    Mode.ESCAPING: _ENDS_OR_MOVES | {Mode.PLANNING, Mode.WAITING},
    Mode.LOOKING: _ENDS_OR_MOVES | {Mode.PLANNING, Mode.WAITING},
    Mode.DONE: frozenset(),
}
MOVING_MODES = (Mode.FOLLOWING, Mode.ESCAPING)  # the modes with a path and a follower
IDLE_MODES = (Mode.PLANNING, Mode.WAITING)  # the modes with nothing to follow or face


@dataclass(frozen=True)
class ArrivalPlan:
    """A plan made from the goal ahead, for when the robot gets there, and its record."""

    plan: Plan
    record: dict


@dataclass(frozen=True)
class RunnerState:
    """The runner's mode and the data that mode holds: the plan followed (``FOLLOWING``,
    ``ESCAPING``) or faced (``LOOKING``), its path follower, the plan kept for the arrival
    (``FOLLOWING``), why the episode ended (``DONE``)."""

    mode: Mode = Mode.PLANNING
    plan: Plan | None = None
    follower: PathFollower | None = None
    arrival: ArrivalPlan | None = None
    end_reason: str | None = None


@dataclass
class _Pending:
    """A plan computed at ``requested_s`` that the robot may use from ``ready_s``."""

    plan: Plan
    ready_s: float
    requested_s: float
    reason: str
    compute_s: float
    charged_s: float
    for_arrival: bool = False  # planned from the goal, for when the robot gets there


class EpisodeRunner:
    """One episode's state: the env, the plan being followed, the plan in flight."""

    def __init__(
        self,
        house: int | str | Path | House,
        config: EpisodeConfig,
        planner: Planner,
        progress: bool = False,
        on_step: Callable[[SceneSenseExploreEnv], None] | None = None,
    ) -> None:
        self.cfg = config
        self.planner = planner
        self.on_step = on_step
        self.env = SceneSenseExploreEnv(
            house=house,
            observations=("pose",),
            camera=config.camera,
            robot=config.robot,
            render_mode="rgb_array",
            map_config=MapConfig(no_return_as_free=config.no_return_as_free),
            coverage_target=config.coverage_target,
            time_limit_s=config.time_limit_s,
        )
        start = {} if config.start_pose is None else {"start_pose": config.start_pose}
        _, self.info = self.env.reset(seed=config.seed, options=start)
        self.robot: RobotConfig = self.env.robot_config
        self.dt = self.env.control_dt
        self.rec = EpisodeRecorder(max_speed=self.robot.max_speed, time_limit_s=config.time_limit_s)
        lo, hi = obstacle_rectangles(self.env.house, self.robot)
        self.rec.set_obstacles(lo, hi, self.robot.radius, config.clearance_margin_m)
        self.rec.step(self.info, 0.0, waiting=False, spinning=config.loop.initial_spin)
        self.bar = _progress(progress, config.time_limit_s, self.env.house.name)
        self._record_pose = getattr(planner, "record_pose", None)
        self._arrived = getattr(planner, "arrived", None)
        self.state = RunnerState()  # the robot's mode and its data
        self.env_ended = False  # the env ended the episode (coverage target or time limit)
        self.pending: _Pending | None = None  # a plan in flight (receding horizon)
        self.debt = 0.0  # charged compute not yet turned into whole control steps
        self.last_rest: np.ndarray | None = None  # the rest of the last path left
        self.reason = "start"  # why the next cycle happens
        self.next_cycle_s = 0.0  # receding horizon: when the next cycle is due
        self.last_request_s = -np.inf  # receding horizon: when the last plan was requested
        self.since_check_s = 0.0  # stop and plan: simulated seconds since the last check
        self.stop_trust = config.trusted_for_stopping  # None: no trusted-space speed cap
        # a robot that cannot stop within the follower's lookahead from its cruise speed (the
        # cmu-fast and racecar presets) joins a new path only by a lead-in it can brake along;
        # slower ones (default, turtlebot3) keep the plain join the published sweeps ran with
        follower = config.follower
        self.fast_joins = follower.stopping_distance(follower.cruise_speed) > follower.lookahead
        self.speed_caps = 0  # control steps on which the trusted-space cap bound
        self.failures = 0
        self.max_deviation = 0.0
        self._idle, self._last_time = 0, self.env.sim_time
        self.layer: PredictedLayer | None = None
        self.worker: PredictionWorker | None = None
        self.candidate_faces: list[np.ndarray] = []  # where the last plan's best goals look
        # points of the followed path over columns the predicted layer held when it was adopted
        self.relied_on: np.ndarray = np.zeros((0, 2))
        self.wrong_prediction_replans = 0
        self.obstacle_rechecks = 0  # path checks made at once for a newly seen obstacle
        self.blocked_on_sight = 0  # of those, the ones that found the path blocked
        self.obstacle_news = False  # the last scan saw a new obstacle near the path
        self._costmap: tuple[int, Costmap2D] | None = None  # (layer version, band costmap)
        prediction = config.prediction_config()
        if prediction is not None:
            self.layer = PredictedLayer(self.env.map.voxel_size, prediction.newest_weight)
            latency = prediction.latency or replace(
                config.latency, fixed_s=prediction.fixed_latency_s
            )
            source = make_source(prediction, self.env.house.ground_truth)
            self.worker = PredictionWorker(source, prediction, self.layer, latency, config.seed)

    # ------------------------------------------------------------------ the state
    @property
    def mode(self) -> Mode:
        return self.state.mode

    @property
    def current(self) -> Plan | None:
        """The plan whose path is being followed (None when not moving along one)."""
        return self.state.plan if self.state.mode in MOVING_MODES else None

    @property
    def follower(self) -> PathFollower | None:
        return self.state.follower

    @property
    def finished(self) -> bool:
        return self.env_ended or self.state.mode is Mode.DONE

    @property
    def end_reason(self) -> str | None:
        return self.state.end_reason

    def transition(self, mode: Mode, **data: Any) -> None:
        """Change the runner's mode, with the data the new mode holds (``RunnerState``);
        the only place the state changes. Data not given is cleared."""
        if mode not in TRANSITIONS[self.state.mode]:
            raise RuntimeError(f"no transition from {self.state.mode.value} to {mode.value}")
        self.state = RunnerState(mode, **data)

    def idle(self) -> None:
        """Nothing to follow or face: wait for the plan in flight, or plan next."""
        self.transition(Mode.WAITING if self.pending is not None else Mode.PLANNING)

    def end(self, reason: str) -> None:
        """The loop ends the episode."""
        self.transition(Mode.DONE, end_reason=reason)

    # ------------------------------------------------------------------ shared steps
    def run(self, ompl_seeded: bool = True) -> EpisodeResult:
        if self.cfg.loop.initial_spin:
            self.spin()
        if self.cfg.loop.kind == "receding_horizon":
            self._receding_horizon()
        else:
            self._stop_and_plan()
        return self._finish(ompl_seeded)

    def advance(
        self, linear: float, angular: float, waiting: bool = False, spinning: bool = False
    ) -> None:
        """One control step with a (linear m/s, angular rad/s) command; ``waiting`` marks a
        robot that stands still while a computation is in flight."""
        env, robot = self.env, self.robot
        action = np.clip([linear / robot.max_speed, angular / robot.max_turn_rate], -1, 1)
        _, _, terminated, truncated, self.info = env.step(action.astype(np.float32))
        pose = env.robot.pose
        if self._record_pose is not None:
            self._record_pose(pose, env.map.voxel_size)
        if self.layer is not None:
            self.layer.forget_keys(env.last_scan.new_keys)
            centers = [pose[:2], *self.candidate_faces]
            self.worker.step(env.map, env.sim_time, centers)
        self.rec.step(self.info, env.robot.speed, waiting, spinning)
        self.obstacle_news = self.obstacle_near_path()
        if self.follower is not None:
            self.max_deviation = max(self.max_deviation, self.follower.deviation(pose[:2]))
        if self.on_step is not None:
            self.on_step(env)
        if self.bar is not None:
            self.bar.n = min(self.bar.total, round(self.info["sim_time_s"], 1))
            self.bar.set_postfix(coverage=f"{self.info['coverage']:.0%}", refresh=False)
            self.bar.update(0)
        self.env_ended = terminated or truncated

    def cap_speed(self) -> None:
        """The speed law bounded by trusted space: cap the follower so that the robot, after
        its response time, can brake to a stop before its body would meet space it does not
        trust along the rest of its path (``planners.trusted``)."""
        if self.stop_trust is None or self.current.status == "escape":
            return
        robot = self.cfg.robot
        rest = self.follower.rest(self.env.robot.pose[:2])
        horizon = robot.stopping_distance(robot.max_speed) + self.env.map.voxel_size
        predicted = self.band_costmap() if self.stop_trust == "predicted" else None
        trusted = trusted_length(
            self.env.map,
            rest,
            robot,
            self.stop_trust,
            self.robot.clearance,
            0.0,
            horizon,
            predicted,
            self.cfg.stop_free_below,
        )
        limit = stop_speed(trusted - self.env.map.voxel_size, robot)
        self.follower.speed_limit = limit
        self.speed_caps += limit < robot.cruise_speed

    def obstacle_near_path(self) -> bool:
        """Whether the last scan newly observed an occupied voxel, in the robot's body band,
        within the robot's radius, the follower's margin and ``recheck_reach_m`` of the part of
        the path still to drive."""
        reach = self.cfg.loop.recheck_reach_m
        if reach is None or self.follower is None or self.current.status == "escape":
            return False
        keys = self.env.last_scan.new_keys
        if not len(keys):
            return False
        occ_map, robot = self.env.map, self.robot
        v = occ_map.voxel_size
        keys = keys[occ_map.state_of_keys(keys) == OCCUPIED]
        z = (keys[:, 2] + 0.5) * v
        keys = keys[(z >= robot.clearance) & (z <= robot.clearance + robot.height)]
        if not len(keys):
            return False
        rest = self.follower.rest(self.env.robot.pose[:2])
        near = robot.radius + self.cfg.follower.max_deviation + reach + v / 2
        return bool((distance_to_polyline((keys[:, :2] + 0.5) * v, rest) <= near).any())

    def recheck(self) -> bool:
        """A newly seen obstacle lies near the path: check it now; True if it was blocked
        (then its clear part is kept, or it is dropped, as at a cycle)."""
        self.obstacle_news = False
        if self.current is None or self.current.status == "escape":
            return False
        self.obstacle_rechecks += 1
        if self.path_still_valid():
            return False
        self.blocked_on_sight += 1
        return True

    def spin(self) -> None:
        """Turn a full circle in place to see around the start (not counted as a stop)."""
        turned = 0.0
        while turned < 2 * np.pi and not self.env_ended:
            self.advance(0.0, self.robot.max_turn_rate, spinning=True)
            turned += self.robot.max_turn_rate * self.dt

    def face_step(self, point: np.ndarray) -> bool:
        """Turn one control step towards ``point``; False (and no step) once it is ahead."""
        err = heading_error(self.env.robot.pose, point)
        if abs(err) <= np.radians(self.cfg.loop.face_tolerance_deg):
            return False
        turn = float(np.clip(self.cfg.loop.face_gain * err, -1, 1)) * self.robot.max_turn_rate
        self.advance(0.0, turn)
        return True

    def charge(self, compute_s: float) -> tuple[float, int]:
        """(charged seconds, whole control steps until the result is usable)."""
        charged = self.cfg.latency.charge(compute_s)
        self.debt += charged
        steps = 0
        while self.debt >= self.dt - 1e-12:
            self.debt -= self.dt
            steps += 1
        return charged, steps

    def follow(self, plan: Plan) -> None:
        """Start following ``plan`` (an escape path precisely, turning in place, to leave
        the margin)."""
        follower = self.cfg.follower
        if plan.status == "escape":
            loop = self.cfg.loop
            follower = replace(
                follower,
                arrival_tolerance=loop.escape_arrival_m,
                lookahead=loop.escape_lookahead_m,
                roll_speed=0.0,  # inside the margin already: turn in place, never roll
            )
        mode = Mode.ESCAPING if plan.status == "escape" else Mode.FOLLOWING
        self.transition(mode, plan=plan, follower=PathFollower(plan.path, follower))
        self.relied_on = self.predicted_points(plan.path)
        self.env.overlays.update(goal=plan.goal, path=plan.path)
        self.failures = 0

    def from_here(self, plan: Plan, smooth_only: bool = False) -> Plan | None:
        """The plan, starting where the robot is now rather than where it was planned from
        (planning took time, or it was planned from the goal ahead); None if the planner
        rejects every joined path (or, with ``smooth_only``, every join that the robot can
        drive without stopping to turn).

        A path that leaves at an angle sharper than a corner is joined, where the planner
        accepts it, by a rolling turn: on along the robot's heading while it slows to the
        turn's speed, round a circle of ``join_radius_m`` until it faces a point of the path,
        straight to that point (the nearest of those tried), then on along the path. Else a
        moving robot, which cannot turn onto the path without leaving it, first drives a
        lead-in as long as its stopping distance, along the path it was following (else
        straight along its heading), and brakes and turns at its end; a robot at rest turns
        in place. A fast robot (``fast_joins``) gets no join without a lead-in where its
        braking would carry it further off the new path than the follower's margin, and
        leads in along the path it is following now."""
        pose = self.anchor_pose()
        here = pose[None, :2]
        if len(plan.path) < 2:  # turn in place: here
            return replace(plan, path=here.copy(), goal=pose[:2].copy())
        tries = [here]
        speed, cfg = self.env.robot.speed, self.cfg.follower
        turn = abs(heading_error(np.array([0.0, 0.0, pose[2]]), plan.path[1] - pose[:2]))
        if turn > np.radians(cfg.corner_angle_deg):
            if speed >= self.cfg.loop.moving_speed:
                braking = cfg.stopping_distance(speed)
                fast = self.fast_joins
                if fast and braking * np.sin(min(turn, np.pi / 2)) > cfg.max_deviation:
                    tries = []  # braking straight on would leave the new path's margin
                stop = braking + 0.05
                heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
                tries.insert(0, np.stack([pose[:2], pose[:2] + stop * heading]))
                following = fast and self.follower is not None
                left = self.follower.rest(pose[:2]) if following else self.last_rest
                if left is not None:
                    rest = np.vstack([here, left[1:]])
                    tries.insert(0, polyline_prefix(rest, stop))
            for joined in self.rolling_joins(plan.path, pose, speed):
                if self.planner.still_valid(self.env.map, pose, replace(plan, path=joined)):
                    return replace(plan, path=joined)
            if smooth_only:
                return None
        for lead in tries:
            joined = replace(plan, path=np.vstack([lead, plan.path[1:]]))
            if self.planner.still_valid(self.env.map, pose, joined):
                return joined
        return None

    def anchor_pose(self) -> np.ndarray:
        """Where the robot counts as standing when it plans or joins a new path while it
        follows one: the point of that path nearest it, with its heading. The follower keeps
        it within its margin of a path the planner checked, so planning from its raw pose,
        which may lie inside the margin, would make a needless escape manoeuvre; a robot
        further off than that, or with nothing to follow, plans from where it is."""
        pose = self.env.robot.pose
        if self.follower is None or self.current.status == "escape":
            return pose
        foot = self.follower.rest(pose[:2])[0]
        if np.hypot(*(foot - pose[:2])) > self.cfg.follower.max_deviation:
            return pose
        return np.array([foot[0], foot[1], pose[2]])

    def rolling_joins(self, path: np.ndarray, pose: np.ndarray, speed: float):
        """Paths from the robot onto ``path`` by a rolling turn (see ``from_here``): on each
        circle of ``join_radii_m`` in turn, joining the path ever further along."""
        loop, cfg = self.cfg.loop, self.cfg.follower
        length = polyline_length(path)
        heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
        for radius in loop.join_radii_m:
            turn_speed = min(speed, radius * loop.join_turn_share * cfg.max_turn_rate)
            slow = max(0.0, cfg.stopping_distance(speed) - cfg.stopping_distance(turn_speed))
            start = np.array([*(pose[:2] + slow * heading), pose[2]])
            for along in loop.join_points_m:
                rest = polyline_suffix(path, min(along, length))
                arc = turning_arc(start, rest[0], radius)
                max_turn = np.radians(loop.join_max_turn_deg)
                if arc is not None and _turn_at_join(arc, rest) <= max_turn:
                    joined = np.vstack([pose[:2], arc, rest[1:]])
                    steps = np.hypot(*np.diff(joined, axis=0).T)
                    yield joined[np.concatenate([[True], steps > 1e-6])]
                if along >= length:
                    break

    def drop(self, reason: str) -> None:
        """Stop following the current plan."""
        self.remember_rest()
        self.idle()
        self.env.overlays.pop("path", None)
        self.reason = reason

    def look_at(self, plan: Plan) -> None:
        """Turn in place to face the plan's point."""
        self.transition(Mode.LOOKING, plan=plan)

    def remember_rest(self) -> None:
        """Keep the rest of the path being left: a robot still moving brakes along it."""
        if self.follower is not None:
            self.last_rest = self.follower.rest(self.env.robot.pose[:2])

    def path_still_valid(self) -> bool:
        """The planner accepts the rest of the current path, from the point of the path
        nearest the robot: the follower keeps the robot within its margin of the planned
        path, so the path itself (not the robot's small offset from it) is what must stay
        clear. A path blocked where it relied on the predicted layer (its first blocked point
        within the robot's check radius of a point that lay over an unobserved, predicted
        column when the path was adopted) counts as a replan caused by a wrong prediction."""
        pose = self.env.robot.pose
        rest = self.follower.rest(pose[:2])
        valid = self.planner.still_valid(self.env.map, pose, replace(self.current, path=rest))
        if not valid and len(self.relied_on):
            blocked = polyline_prefix(rest, self.clear_length(rest))[-1]
            reach = self.robot.radius + self.cfg.follower.max_deviation + self.env.map.voxel_size
            if np.hypot(*(self.relied_on - blocked).T).min() <= reach:
                self.wrong_prediction_replans += 1
                self.relied_on = np.zeros((0, 2))
        return valid

    def clear_length(self, rest: np.ndarray) -> float:
        """How far along ``rest`` (metres) the planner accepts it, found by bisection with the
        planner's own check (to 1/128 of its length)."""
        pose = self.env.robot.pose
        lo, hi = 0.0, polyline_length(rest)
        for _ in range(7):
            mid = (lo + hi) / 2
            probe = replace(self.current, path=polyline_prefix(rest, mid))
            lo, hi = (mid, hi) if self.planner.still_valid(self.env.map, pose, probe) else (lo, mid)
        return lo

    def predicted_points(self, path: np.ndarray) -> np.ndarray:
        """The points of a path, a voxel apart, over columns that the map has not observed in
        the robot's band and the predicted layer holds: where the planner took the space
        from the prediction."""
        if self.layer is None or len(self.layer) == 0 or len(path) < 2:
            return np.zeros((0, 2))
        v = self.layer.voxel_size
        n = max(2, int(np.ceil(polyline_length(path) / v)) + 1)
        length = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        along = np.linspace(0.0, length[-1], n)
        xy = np.column_stack([np.interp(along, length, path[:, k]) for k in (0, 1)])
        xy = xy[np.isfinite(self.band_costmap().at(xy))]
        if not len(xy):
            return xy
        robot = self.robot
        cols = np.floor(xy / v).astype(np.int64)
        k0 = int(np.floor(robot.clearance / v))
        k1 = int(np.ceil((robot.clearance + robot.height) / v))
        lo = np.array([*cols.min(axis=0), k0])
        shape = (*(cols.max(axis=0) - lo[:2] + 1), k1 - k0)
        band = self.env.map.crop_keys(lo, tuple(int(d) for d in shape))
        unobserved = (band == UNKNOWN).all(axis=2)
        return xy[unobserved[cols[:, 0] - lo[0], cols[:, 1] - lo[1]]]

    def band_costmap(self) -> Costmap2D:
        """The predicted layer over the robot's body band, rebuilt only when it changed."""
        if self._costmap is None or self._costmap[0] != self.layer.version:
            robot = self.robot
            band = self.layer.costmap(robot.clearance, robot.clearance + robot.height)
            self._costmap = (self.layer.version, band)
        return self._costmap[1]

    def look_done(self, plan: Plan) -> None:
        """The robot faces the plan's point: tell the planner, then plan again."""
        self.idle()
        if self._arrived is not None:
            self._arrived(plan, self.env.map)
        self.reason = "looked"

    def wait_if_idle(self) -> bool:
        """Decisions that keep cancelling each other without time passing: let time pass."""
        now = self.env.sim_time
        self._idle = 0 if now != self._last_time else self._idle + 1
        self._last_time = now
        if self._idle > self.cfg.loop.max_idle_passes:
            self.advance(0.0, 0.0)
            return True
        return False

    def plan_from(self, pose: np.ndarray) -> Plan:
        """One planning cycle, with the predicted layer as the planner's prior."""
        plan = self.planner.plan(self.env.map, pose, self.layer)
        if self.worker is not None:
            faces = [c.face for c in plan.candidates if c.face is not None]
            self.candidate_faces = faces[: self.worker.config.windows - 1]
            self.show_predicted()
        return plan

    def show_predicted(self) -> None:
        """The columns predicted in the robot's band and their votes, for the pictures."""
        costmap = self.band_costmap()
        cells = np.argwhere(np.nan_to_num(costmap.cost) > 0)
        self.env.overlays["predicted"] = costmap.origin + (cells + 0.5) * costmap.resolution
        self.env.overlays["predicted_vote"] = costmap.cost[cells[:, 0], cells[:, 1]]

    @property
    def predicting(self) -> bool:
        return self.worker is not None and self.worker.busy

    def show_frontiers(self, plan: Plan) -> None:
        if "frontiers" in plan.overlays:
            self.env.overlays["frontiers"] = plan.overlays["frontiers"]

    # ------------------------------------------------------------------ receding horizon
    def _receding_horizon(self) -> None:
        self.next_cycle_s = self.env.sim_time
        while not self.finished:
            if self.wait_if_idle():
                continue
            if self.obstacle_news and self.recheck():
                self.leave_blocked_path()
                self.next_cycle_s = min(self.next_cycle_s, self.env.sim_time)
            if self.pending is not None and self.env.sim_time >= self.pending.ready_s - _EPS:
                self._receive(self.pending)
            elif self.pending is None and self._cycle_due():
                self._request()
            else:
                self._act()

    def _cycle_due(self) -> bool:
        now = self.env.sim_time
        if now >= self.next_cycle_s - _EPS:
            return True
        return self.mode in IDLE_MODES and now > self.last_request_s + _EPS

    def _request(self) -> None:
        """One cycle: check the path being followed, plan, and put the plan in flight. Close
        to its goal, the robot plans from the goal, so that the next plan is ready when it
        arrives."""
        now = self.env.sim_time
        t0 = time.perf_counter()
        if self.current is not None and not self.path_still_valid():
            self.leave_blocked_path()
        pose = self.anchor_pose()
        arrival = self._arrival_pose()
        plan = self.plan_from(pose if arrival is None else arrival)
        compute = time.perf_counter() - t0
        charged, steps = self.charge(compute)
        self.pending = _Pending(
            plan,
            now + steps * self.dt,
            now,
            "preplan" if arrival is not None else self.reason,
            compute,
            charged,
            arrival is not None,
        )
        if self.mode is Mode.PLANNING:
            self.transition(Mode.WAITING)
        self.next_cycle_s = now + self.cfg.loop.replan_period_s
        self.last_request_s = now
        self.reason = "period"
        self.show_frontiers(plan)

    def leave_blocked_path(self) -> None:
        """The current path became blocked: keep its clear first part or drop it, and plan
        again for that reason."""
        if not self.keep_clear_part():
            self.drop("path_invalid")
        self.reason = "path_invalid"

    def keep_clear_part(self) -> bool:
        """The current path became blocked: keep driving its clear first part while the new
        plan is computed, when that part is longer than the robot's stopping distance (the
        plan kept for the old path's end is dropped); False when it is too short."""
        rest = self.follower.rest(self.env.robot.pose[:2])
        cfg, speed = self.cfg.follower, self.env.robot.speed
        stop = cfg.stopping_distance(speed)
        keep = self.clear_length(rest) - cfg.arrival_tolerance
        if keep < stop + cfg.arrival_tolerance:
            return False
        part = polyline_prefix(rest, keep)
        plan = replace(self.current, path=part, goal=part[-1], face=None, look_on_arrival=False)
        follower = PathFollower(part, self.cfg.follower)
        self.transition(self.mode, plan=plan, follower=follower)
        return True

    def _arrival_pose(self) -> np.ndarray | None:
        """Where the robot will stand at the end of its path, once it is close to it (and
        has no plan for then yet): None otherwise."""
        plan, follower = self.current, self.follower
        if plan is None or plan.status == "escape" or self._looks_on_arrival(plan):
            return None
        if self.state.arrival is not None or len(plan.path) < 2:
            return None
        rest = follower.rest(self.env.robot.pose[:2])
        if polyline_length(rest) > self.cfg.loop.preplan_distance_m:
            return None
        a, b = plan.path[-2], plan.path[-1]
        return np.array([b[0], b[1], np.arctan2(b[1] - a[1], b[0] - a[0])])

    def _looks_on_arrival(self, plan: Plan) -> bool:
        """The robot turns to face the plan's point when it reaches the path's end."""
        if plan.face is None or plan.status == "escape":
            return False
        return plan.look_on_arrival or self.cfg.loop.face_on_arrival

    def _receive(self, pending: _Pending) -> None:
        """A plan became usable: switch to it, keep the current one, keep it for the arrival,
        or count a failure."""
        plan, self.pending = pending.plan, None
        if self.mode is Mode.WAITING:
            self.transition(Mode.PLANNING)
        busy = self.mode not in IDLE_MODES
        if pending.for_arrival and (plan.status == "no_frontiers" or (busy and plan.followable)):
            # kept for the arrival (nothing left, as seen from the goal, is not the end)
            self._record(pending, adopted=False)
            if plan.followable and self.mode is Mode.FOLLOWING:
                arrival = ArrivalPlan(plan, self.rec.plans[-1])
                self.transition(
                    Mode.FOLLOWING, plan=self.current, follower=self.follower, arrival=arrival
                )
            return
        adopted = False
        switch = None if not busy or not plan.followable else self._switch(plan)
        if plan.status == "no_frontiers":
            self.end("frontiers exhausted")
        elif plan.followable and (not busy or plan.status == "escape" or switch is not None):
            if plan.status == "escape":  # out of the margin from where the robot is now
                joined = replace(plan, path=np.vstack([self.env.robot.pose[:2], plan.path[1:]]))
            else:
                # a goal that is merely better is not worth stopping to turn round for
                moving = self.env.robot.speed >= self.cfg.loop.moving_speed
                joined = self.from_here(plan, smooth_only=switch == "better" and moving)
            if joined is not None:
                self.remember_rest()
                self.follow(joined)
                adopted = True
            elif not busy:
                self._failed("no_path")
        elif not plan.followable and not busy:
            self._failed(plan.status)
        self._record(pending, adopted)

    def _record(self, pending: _Pending, adopted: bool) -> None:
        self.rec.plan(
            pending.requested_s,
            pending.compute_s,
            pending.charged_s,
            pending.plan.status,
            pending.reason,
            adopted,
        )

    def _failed(self, status: str) -> None:
        """A plan the robot, which has nothing to follow, cannot use."""
        self.failures += 1
        self.reason = status
        if self.failures >= self.cfg.loop.max_failures:
            self.end(f"stuck ({status})")

    def _switch(self, plan: Plan) -> str | None:
        """Whether to leave the current goal for the plan's: ``"must"`` when the current goal
        is no longer wanted, ``"better"`` when the new one is worth clearly more (so goals do
        not flicker), None to keep the current goal."""
        current = self.state.plan
        if current.status == "escape":
            return None
        near = self.cfg.loop.same_goal_m
        if np.hypot(*(plan.goal - current.goal)) < near:
            return None
        now_worth = [
            c.utility for c in plan.candidates if np.hypot(*(c.goal - current.goal)) < near
        ]
        if not now_worth:
            # not among this cycle's goals; a planner that can tell whether its goal is still
            # open (the frontier explorer's goals move as their frontier shrinks) keeps it
            goal_open = getattr(self.planner, "goal_still_open", None)
            if goal_open is None or not goal_open(self.env.map, current):
                return "must"
            now_worth = [current.utility]
        if plan.utility > (1.0 + self.cfg.loop.switch_margin) * max(now_worth):
            return "better"
        return None

    def use_arrival_plan(self, arrival: ArrivalPlan | None) -> bool:
        """On arrival: switch to the plan made from the goal, if it is still good."""
        if arrival is None:
            return False
        joined = self.from_here(arrival.plan)
        if joined is None:
            return False
        self.follow(joined)
        arrival.record["adopted"] = True
        return True

    def _act(self) -> None:
        """One control step: turn to look, follow the path, or stand still."""
        if self.mode is Mode.LOOKING:
            if not self.face_step(self.state.plan.face):
                self.look_done(self.state.plan)
            return
        if self.mode in MOVING_MODES:
            self.cap_speed()
            linear, angular = self.follower.command(self.env.robot.pose)
            if self.follower.done:
                plan, arrival = self.current, self.state.arrival
                self.drop("arrived")
                if self._looks_on_arrival(plan):
                    self.look_at(plan)
                else:
                    self.use_arrival_plan(arrival)
                return
            self.advance(linear, angular)
            return
        self.advance(0.0, 0.0, waiting=self.pending is not None or self.predicting)

    # ------------------------------------------------------------------ stop and plan
    def _stop_and_plan(self) -> None:
        while not self.finished:
            if self.wait_if_idle():
                continue
            if self.mode is Mode.LOOKING:
                if self.face_step(self.state.plan.face):
                    continue
                self.look_done(self.state.plan)
            if self.mode in IDLE_MODES:
                self._plan_and_wait()
            else:
                self._drive_and_check()

    def _drive_and_check(self) -> None:
        """One control step along the path; on arrival turn to face its point; check the
        path at once for a newly seen obstacle, and every check period."""
        self.cap_speed()
        linear, angular = self.follower.command(self.env.robot.pose)
        if self.follower.done:
            plan = self.current
            self.drop("arrived")
            if plan.status != "escape" and plan.face is not None:
                self.look_at(plan)
            return
        self.advance(linear, angular)
        self.since_check_s += self.dt
        if self.env_ended:
            return
        if self.obstacle_news and self.recheck():
            self.since_check_s = 0.0
            self.drop("path_invalid")
        elif self.since_check_s >= self.cfg.loop.check_period_s - _EPS:
            self.since_check_s = 0.0
            self._check_while_driving()

    def _plan_and_wait(self) -> None:
        """Plan, stand still while the computer works, then follow the plan or count the
        failure (standing one step: a stop, not a pause)."""
        plan = self.plan_from(self.env.robot.pose)
        charged, steps = self.charge(plan.compute_s)
        self.rec.plan(self.info["sim_time_s"], plan.compute_s, charged, plan.status, self.reason)
        self.show_frontiers(plan)
        self.transition(Mode.WAITING)
        for _ in range(steps):
            if self.env_ended:
                return
            self.advance(0.0, 0.0, waiting=True)
        self.transition(Mode.PLANNING)
        if self.env_ended:
            return
        if plan.followable:
            if plan.status == "ok":  # a robot still rolling needs its lead-in too
                plan = self.from_here(plan) or plan
            self.follow(plan)
            self.reason = "escape" if plan.status == "escape" else self.reason
        elif plan.status == "no_frontiers":
            self.end("frontiers exhausted")
        else:
            self._failed(plan.status)
            if not self.finished:
                self.advance(0.0, 0.0)

    def _check_while_driving(self) -> None:
        """Every check period: drop a path that became blocked or a goal that closed."""
        if self.current.status == "escape":
            return
        goal_open = getattr(self.planner, "goal_still_open", None)
        if not self.path_still_valid():
            self.drop("path_invalid")
        elif goal_open is not None and not goal_open(self.env.map, self.current):
            self.drop("goal_not_frontier")

    # ------------------------------------------------------------------ results
    def _finish(self, ompl_seeded: bool) -> EpisodeResult:
        cfg, info = self.cfg, self.info
        if self.mode is not Mode.DONE:
            reached = info["coverage"] >= cfg.coverage_target
            self.end("coverage target reached" if reached else "time limit")
        if self.bar is not None:
            self.bar.close()
        planner_config = getattr(self.planner, "config", None)
        metrics = self.rec.summary()
        metrics.update(
            {
                "house": self.env.house.name,
                "seed": cfg.seed,
                "method": cfg.method,
                "planner": type(self.planner).__name__,
                "policy": getattr(planner_config, "policy", None),
                "loop": cfg.loop.kind,
                "latency_model": asdict(cfg.latency),
                "end_reason": self.end_reason,
                "end_detail": self._end_detail(),
                "max_path_deviation_m": self.max_deviation,
                # path checks made at once for an obstacle seen near the path, and how many of
                # them found it blocked (uncharged: a few milliseconds of fcl each)
                "obstacle_rechecks": self.obstacle_rechecks,
                "blocked_on_sight": self.blocked_on_sight,
                **({"speed_capped_steps": self.speed_caps} if self.stop_trust else {}),
                # standing still while planning or prediction is in flight, per sim second
                "waiting_share": metrics["pause_time_s"] / max(metrics["sim_time_s"], _EPS),
                **self._prediction_figures(),
                "ompl_seeded": ompl_seeded,
                "settings": _jsonable(asdict(cfg)),
                "planner_settings": _jsonable(
                    asdict(planner_config) if dataclasses.is_dataclass(planner_config) else {}
                ),
            }
        )
        return EpisodeResult(metrics, self.rec, self.env, self.end_reason)

    def _end_detail(self) -> str:
        """Why the episode ended, with how much of the reachable space was left unseen."""
        unseen = 1.0 - self.info["coverage"]
        area = 1.0 - self.info["area_coverage"]
        return (
            f"{self.end_reason} at {self.env.sim_time:.1f} s with {unseen:.1%} of the "
            f"reachable space ({area:.1%} of its floor area) unseen"
        )

    def _prediction_figures(self) -> dict:
        if self.worker is None:
            return {"prediction": None}
        cfg = self.worker.config
        return {
            "prediction": {**_jsonable(asdict(cfg)), "latency_model": asdict(self.worker.latency)},
            **self.worker.stats.summary(),
            "predicted_voxels_final": len(self.layer),
            "wrong_prediction_replans": self.wrong_prediction_replans,
        }


def _turn_at_join(arc: np.ndarray, rest: np.ndarray) -> float:
    """Heading change (radians) where a joining arc, ending at ``rest[0]``, meets ``rest``."""
    if len(rest) < 2 or len(arc) < 2:
        return 0.0
    return _angle_between(arc[-1] - arc[-2], rest[1] - rest[0])


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Unsigned angle (radians) between two planar vectors."""
    return float(abs(np.arctan2(a[0] * b[1] - a[1] * b[0], np.dot(a, b))))


def obstacle_rectangles(house: House, robot: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) lower and upper x, y corners of the house's boxes at the robot's height: what
    the robot's body can touch, for its clearance."""
    z0, z1 = robot.clearance, robot.clearance + robot.height
    boxes = [b for b in collision_boxes(house) if b.hi[2] > z0 and b.lo[2] < z1]
    lo = np.array([b.lo[:2] for b in boxes], float).reshape(-1, 2)
    hi = np.array([b.hi[:2] for b in boxes], float).reshape(-1, 2)
    return lo, hi


def _progress(enabled: bool, total: float, name: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=f"exploring {name}",
        unit="sim s",
        bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} sim s {postfix}",
    )


def _jsonable(value):
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
