"""Robot presets: one platform spec that the env, the follower and the planner all read."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import scenesense_explore  # noqa: F401  (registers the envs)
from scenesense_explore.env.robot import RobotConfig
from scenesense_explore.planners import FollowerConfig, make_method
from scenesense_explore.robots import (
    DEFAULT_ROBOT,
    MAX_RADIUS_M,
    ROBOT_PRESETS,
    RobotSpec,
    robot_preset,
)
from scenesense_explore.runners import EpisodeConfig


def test_the_default_preset_is_the_robot_the_benchmark_has_always_used():
    robot, follower = RobotConfig(), FollowerConfig()
    assert (robot.radius, robot.height, robot.max_speed, robot.max_turn_rate) == (
        0.2,
        1.0,
        1.0,
        1.5,
    )
    assert (robot.max_accel, robot.max_turn_accel, robot.mass) == (2.0, 4.0, 20.0)
    assert (follower.cruise_speed, follower.max_decel, follower.response_time) == (0.7, 1.5, 0.12)
    assert follower.stopping_distance(0.7) == pytest.approx(0.7 * 0.12 + 0.7**2 / 3.0)
    assert DEFAULT_ROBOT.stopping_distance(0.7) == pytest.approx(0.247, abs=1e-3)


@pytest.mark.parametrize("name", sorted(ROBOT_PRESETS))
def test_every_preset_is_valid_and_fits_the_houses(name):
    spec = ROBOT_PRESETS[name]
    assert spec.name == name and 0 < spec.radius <= MAX_RADIUS_M
    assert spec.cruise_speed <= spec.max_speed and spec.braking_decel <= spec.max_accel
    assert robot_preset(name) is spec


def test_presets_are_ordered_by_speed_and_stopping_distance():
    speeds = [ROBOT_PRESETS[n].cruise_speed for n in ("turtlebot3", "default", "cmu-fast")]
    speeds.append(ROBOT_PRESETS["racecar"].cruise_speed)
    assert speeds == sorted(speeds) and speeds[-1] >= 3.0
    stops = {n: s.stopping_distance(s.cruise_speed) for n, s in ROBOT_PRESETS.items()}
    assert stops["racecar"] > stops["cmu-fast"] > stops["default"]


def test_custom_values_and_bad_values():
    custom = robot_preset("cmu-fast", cruise_speed=1.8)
    assert (
        custom.cruise_speed == 1.8 and custom.max_speed == 2.5 and custom.name == "cmu-fast+custom"
    )
    assert robot_preset({"preset": "racecar", "radius": 0.22}).radius == 0.22
    assert robot_preset({"cruise_speed": 0.5}).max_speed == DEFAULT_ROBOT.max_speed
    with pytest.raises(ValueError, match=r"unknown robot preset 'rocket'; known: \["):
        robot_preset("rocket")
    with pytest.raises(ValueError, match="unknown robot fields"):
        robot_preset("default", top_speed=3.0)
    with pytest.raises(ValueError, match="cruise_speed must be a finite number > 0"):
        robot_preset(cruise_speed=-1.0)
    with pytest.raises(ValueError, match="exceeds max_speed"):
        robot_preset(cruise_speed=5.0)
    with pytest.raises(ValueError, match=r"radius must be <= 0\.25"):
        robot_preset(radius=0.3)
    with pytest.raises(ValueError, match="could not follow its braking curve"):
        robot_preset(braking_decel=3.0)
    with pytest.raises(ValueError, match="response_time must be >= 0"):
        RobotSpec(response_time=float("nan"))
    with pytest.raises(TypeError, match="a robot is a preset name"):
        robot_preset(3)


@given(
    speed=st.floats(0.0, 4.0),
    response=st.floats(0.0, 0.5),
    decel=st.floats(0.1, 5.0),
)
def test_stopping_distance_grows_with_speed_and_response(speed, response, decel):
    spec = RobotSpec(max_speed=5.0, cruise_speed=1.0, max_accel=5.0, braking_decel=decel)
    spec = robot_preset(spec, response_time=response)
    d = spec.stopping_distance(speed)
    assert d >= 0 and spec.stopping_distance(speed + 0.1) > d
    assert robot_preset(spec, response_time=response + 0.1).stopping_distance(speed) >= d


def test_the_env_the_follower_and_the_planner_read_the_episodes_robot():
    cfg = EpisodeConfig(robot="cmu-fast", follower=FollowerConfig(lookahead=0.6))
    fast = ROBOT_PRESETS["cmu-fast"]
    assert cfg.robot is fast and cfg.follower.robot is fast and cfg.follower.lookahead == 0.6
    assert cfg.follower.cruise_speed == 2.0 and cfg.follower.max_decel == fast.braking_decel
    planner = make_method("optimistic", robot=cfg.robot)
    assert planner.config.robot_radius == fast.radius and planner.config.turn_cost > 0.5
    assert make_method("optimistic", robot=DEFAULT_ROBOT).config.turn_cost == 0.5
    given_cost = make_method("optimistic", settings={"turn_cost": 0.2}, robot=fast)
    assert given_cost.config.turn_cost == 0.2, "given settings win over the robot's"
    env = gym.make("SceneSenseExplore-v0", house=9, robot="racecar", observations=("pose",))
    env.reset(seed=0)
    base = env.unwrapped
    assert base.robot_config.max_speed == 4.0 and base.robot_config.radius == 0.25
    speeds = []
    for _ in range(6):
        env.step(np.array([1.0, 0.0], np.float32))
        speeds.append(base.robot.speed)
    assert max(speeds) > 2.5, "full throttle reaches the racecar's speeds (5 m/s² for 0.6 s)"
    env.close()
    with pytest.raises(ValueError, match="unknown robot preset"):
        EpisodeConfig(robot="rocket")
    with pytest.raises(ValueError, match="time_limit_s must be > 0"):
        EpisodeConfig(time_limit_s=-5)
