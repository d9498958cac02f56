"""Run one exploration episode: the explorer drives the env's robot until the house is
explored, the frontiers run out, or time is up; planning compute is charged to sim time."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from scenesense_explore.env import SceneSenseExploreEnv
from scenesense_explore.houses import House
from scenesense_explore.metrics import EpisodeRecorder
from scenesense_explore.planners.explorer import ExplorerConfig, FrontierExplorer
from scenesense_explore.planners.follower import FollowerConfig, PathFollower, heading_error
from scenesense_explore.planners.ompl_planner import seed_ompl
from scenesense_explore.sensors import CameraConfig

LATENCY_KINDS = ("zero", "measured", "fixed")


@dataclass(frozen=True)
class LatencyModel:
    """How planning compute time becomes simulated time during which the robot waits.

    ``measured`` (the default) charges the wall-clock time the planner took on this machine;
    ``zero`` charges nothing (an infinitely fast computer); ``fixed`` charges ``fixed_s``
    seconds per planning call. Charged time is rounded to whole control steps, carrying the
    remainder to the next call.
    """

    kind: str = "measured"
    fixed_s: float = 0.1

    def __post_init__(self) -> None:
        if self.kind not in LATENCY_KINDS:
            raise ValueError(f"latency must be one of {LATENCY_KINDS}, got {self.kind!r}")
        if self.fixed_s < 0:
            raise ValueError("fixed latency must be >= 0 seconds")

    def charge(self, compute_s: float) -> float:
        return {"zero": 0.0, "measured": compute_s, "fixed": self.fixed_s}[self.kind]


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything an episode depends on besides the house. Seconds and metres."""

    seed: int = 0
    explorer: ExplorerConfig = field(default_factory=ExplorerConfig)
    follower: FollowerConfig = field(default_factory=FollowerConfig)
    latency: LatencyModel = field(default_factory=LatencyModel)
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(width=128, height=128))
    time_limit_s: float = 600.0
    coverage_target: float = 0.95
    check_period_s: float = 0.5  # how often the current path and goal are re-validated
    initial_spin: bool = True  # turn a full circle before the first plan, as explorers do
    face_tolerance_deg: float = 20.0  # on arrival, turn until the frontier is this close ahead
    max_failures: int = 30  # consecutive failed plans before the episode ends as stuck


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
    progress: bool = False,
    on_step: Callable[[SceneSenseExploreEnv], None] | None = None,
) -> EpisodeResult:
    """Explore one house with the frontier explorer; see ``EpisodeConfig``. ``on_step`` is
    called with the env after every env step (data generation records from it)."""
    cfg = config or EpisodeConfig()
    seeded = seed_ompl(cfg.seed)
    env = SceneSenseExploreEnv(
        house=house,
        observations=("pose",),
        camera=cfg.camera,
        render_mode="rgb_array",
        coverage_target=cfg.coverage_target,
        time_limit_s=cfg.time_limit_s,
    )
    _, info = env.reset(seed=cfg.seed)
    robot = env.robot_config
    explorer = FrontierExplorer(cfg.explorer)
    rec = EpisodeRecorder(max_speed=robot.max_speed)
    rec.step(info, 0.0, waiting=False)
    dt = env.control_dt
    bar = _progress(progress, cfg.time_limit_s, env.house.name)
    follower, frontier, reason, failures, debt = None, None, "start", 0, 0.0
    end_reason, done, since_check = None, False, 0.0

    def advance(linear: float, angular: float, waiting: bool) -> bool:
        nonlocal info
        _, _, terminated, truncated, info = env.step(
            np.array([linear / robot.max_speed, angular / robot.max_turn_rate], np.float32)
        )
        explorer.record_pose(env.robot.pose, env.map.voxel_size)
        rec.step(info, env.robot.speed, waiting)
        if on_step is not None:
            on_step(env)
        if bar is not None:
            bar.n = min(bar.total, round(info["sim_time_s"], 1))
            bar.set_postfix(coverage=f"{info['coverage']:.0%}", refresh=False)
            bar.update(0)
        return terminated or truncated

    if cfg.initial_spin:
        turn = 0.0
        while turn < 2 * np.pi and not done:
            done = advance(0.0, robot.max_turn_rate, waiting=False)
            turn += robot.max_turn_rate * dt
    facing = None  # a frontier centroid to turn towards before the next plan
    escaping = False  # following a short escape path out of the safety margin
    idle, last_time = 0, env.sim_time  # loop passes since the env last stepped
    while not done:
        pose = env.robot.pose
        idle = 0 if env.sim_time != last_time else idle + 1
        last_time = env.sim_time
        if idle > 8:  # decisions that keep cancelling each other: let time pass
            done = advance(0.0, 0.0, waiting=True)
            continue
        if facing is not None:
            err = heading_error(pose, facing)
            if abs(err) > np.radians(cfg.face_tolerance_deg):
                done = advance(
                    0.0, float(np.clip(2.5 * err, -1, 1)) * robot.max_turn_rate, waiting=False
                )
                continue
            facing = None
            if explorer.frontier_still_open(frontier, env.map):
                explorer.give_up(frontier)
        if follower is None:
            plan = explorer.plan(env.map, pose)
            charged = cfg.latency.charge(plan.compute_s)
            debt += charged
            rec.plan(info["sim_time_s"], plan.compute_s, charged, plan.status, reason)
            env.overlays = {
                "frontiers": np.array([f.centroid for f in plan.frontiers]).reshape(-1, 2)
            }
            while debt >= dt and not done:  # the robot waits for its computer
                debt -= dt
                done = advance(0.0, 0.0, waiting=True)
            if done:
                break
            if plan.status == "ok":
                follower, frontier, failures = (
                    PathFollower(plan.path, cfg.follower),
                    plan.frontier,
                    0,
                )
                env.overlays["goal"] = frontier.viewpoint
                escaping = False
                continue
            if plan.status == "escape":  # inside the safety margin: back out, then replan
                precise = replace(cfg.follower, arrival_tolerance=0.02, lookahead=0.15)
                follower, escaping, reason = PathFollower(plan.path, precise), True, "escape"
                continue
            if plan.status == "no_frontiers":
                end_reason = "frontiers exhausted"
                break
            failures += 1
            reason = plan.status
            if failures >= cfg.max_failures:
                end_reason = f"stuck ({plan.status})"
                break
            done = advance(0.0, 0.0, waiting=True)
            continue
        linear, angular = follower.command(pose)
        if follower.done:
            follower, reason = None, "arrived"
            facing = None if escaping else frontier.centroid
            continue
        done = advance(linear, angular, waiting=False)
        since_check += dt
        if since_check >= cfg.check_period_s - 1e-9 and not done and not escaping:
            since_check = 0.0
            if not explorer.path_still_valid(env.map, follower.remaining(env.robot.pose)):
                follower, reason = None, "path_invalid"
            elif not explorer.frontier_still_open(frontier, env.map):
                follower, reason = None, "goal_not_frontier"
    if end_reason is None:
        end_reason = (
            "coverage target reached" if info["coverage"] >= cfg.coverage_target else "time limit"
        )
    if bar is not None:
        bar.close()
    metrics = rec.summary()
    metrics.update(
        {
            "house": env.house.name,
            "seed": cfg.seed,
            "policy": cfg.explorer.policy,
            "planner": cfg.explorer.ompl.planner,
            "goal_rule": cfg.explorer.goal_rule,
            "latency_model": asdict(cfg.latency),
            "end_reason": end_reason,
            "ompl_seeded": seeded,
            "settings": _jsonable(asdict(cfg)),
        }
    )
    return EpisodeResult(metrics, rec, env, end_reason)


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
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
