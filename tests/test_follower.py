"""The path follower keeps the real MuJoCo robot's centre within the planner's safety margin
of the planned polyline, also where pure pursuit used to cut a corner."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenesense_explore.env.robot import Robot, RobotConfig
from scenesense_explore.houses import Box, House, boxes_to_mesh, voxelize_boxes
from scenesense_explore.planners.follower import FollowerConfig, PathFollower

MARGIN = 0.08  # m: the planner's safety margin around the robot's body
CONTROL_S = 0.1  # s between commands, as in the episode runner
TIME_LIMIT_S = 15.0  # simulated seconds per run


def empty_room(half: float = 6.0, wall: float = 0.2) -> House:
    """A closed 12 m x 12 m room with nothing in it: the robot never reaches a wall."""
    h, w = half, wall
    boxes = [
        Box((-h, -h, 0.0), (-h + w, h, 2.5)),
        Box((h - w, -h, 0.0), (h, h, 2.5)),
        Box((-h + w, -h, 0.0), (h - w, -h + w, 2.5)),
        Box((-h + w, h - w, 0.0), (h - w, h, 2.5)),
    ]
    return House(
        "empty-room", boxes_to_mesh(boxes), voxelize_boxes(boxes, 0.25), np.zeros(3), [], boxes
    )


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot(empty_room(), RobotConfig())


def corner(first: float, turn_deg: float, left: bool = True, second: float = 1.5) -> np.ndarray:
    """A two-leg path from the origin along +x, turning by ``turn_deg`` at the vertex."""
    turn = np.radians(turn_deg) * (1 if left else -1)
    vertex = np.array([first, 0.0])
    return np.array([[0.0, 0.0], vertex, vertex + second * np.array([np.cos(turn), np.sin(turn)])])


def drive(
    robot: Robot, path: np.ndarray, yaw: float, config: FollowerConfig | None = None
) -> tuple[float, bool, float]:
    """Follow ``path`` from rest at its start, then let the robot brake to a stop; returns the
    largest deviation of its centre from the path (m), whether the follower got to the end,
    and the simulated seconds it took."""
    follower = PathFollower(path, config)
    robot.reset(np.array([path[0, 0], path[0, 1], yaw]))
    worst, elapsed = 0.0, 0.0
    while elapsed < TIME_LIMIT_S:
        linear, angular = follower.command(robot.pose)
        if follower.done:
            break
        elapsed += robot.step(linear, angular, CONTROL_S)[2]
        worst = max(worst, follower.deviation(robot.pose[:2]))
    for _ in range(10):  # the robot keeps moving while it brakes after the last command
        robot.step(0.0, 0.0, CONTROL_S)
        worst = max(worst, follower.deviation(robot.pose[:2]))
    return worst, follower.done, elapsed


def test_deviation_is_the_distance_to_the_nearest_point_of_the_polyline():
    f = PathFollower(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]]))
    assert f.deviation(np.array([1.0, 0.3])) == pytest.approx(0.3)
    assert f.deviation(np.array([2.5, 1.0])) == pytest.approx(0.5)
    assert f.deviation(np.array([1.0, 1.0])) == pytest.approx(1.0)  # between both legs
    assert f.deviation(np.array([3.0, -1.0])) == pytest.approx(np.sqrt(2))  # past the vertex
    assert f.deviation(np.array([-0.3, -0.4])) == pytest.approx(0.5)  # before the start
    assert f.deviation(np.array([2.0, 1.2, 0.7])) == pytest.approx(0.0)  # a pose: yaw ignored
    assert PathFollower(np.array([[1.0, 1.0]])).deviation(np.array([4.0, 5.0])) == 5.0


@pytest.mark.parametrize("turn_deg", [90, 135])
@pytest.mark.parametrize("yaw_deg", [0, 90, -90])
def test_short_first_leg_before_a_sharp_turn_stays_in_margin(robot, turn_deg, yaw_deg):
    # the reproduced case: a 0.38 m first leg, shorter than the 0.5 m lookahead
    worst, done, _ = drive(robot, corner(0.38, turn_deg), np.radians(yaw_deg))
    assert done
    assert worst <= MARGIN


def test_old_follower_cuts_the_corner_past_the_margin(robot):
    # without corner braking pure pursuit aims at the second leg at once: the check can fail
    old = FollowerConfig(corner_braking=False)
    worst, done, _ = drive(robot, corner(0.38, 90), 0.0, old)
    assert done
    assert worst > MARGIN + 0.02


@settings(max_examples=50, deadline=None)
@given(
    first=st.floats(0.1, 1.0),
    turn_deg=st.floats(20.0, 160.0),
    left=st.booleans(),
    yaw_deg=st.sampled_from([0.0, 90.0, -90.0]),
)
def test_any_corner_stays_in_margin(robot, first, turn_deg, left, yaw_deg):
    worst, done, _ = drive(robot, corner(first, turn_deg, left), np.radians(yaw_deg))
    assert done
    assert worst <= MARGIN


def test_zigzag_and_curve_stay_in_margin(robot):
    legs = [np.radians(30 if i % 2 == 0 else -30) for i in range(5)]  # four 60° vertices
    zigzag = np.cumsum([[0.0, 0.0]] + [[np.cos(a), np.sin(a)] for a in legs], axis=0)
    # a half circle of radius 0.3 m in 10° steps: no vertex is sharp, the curve is
    angles = np.radians(np.arange(0, 181, 10))
    arc = np.stack([0.3 * np.sin(angles), 0.3 - 0.3 * np.cos(angles)], axis=1)
    curve = np.vstack([[-0.5, 0.0], arc, arc[-1] + [-1.0, 0.0]])
    for path, yaw in ((zigzag, np.radians(30)), (curve, 0.0)):
        worst, done, _ = drive(robot, path, yaw)
        assert done
        assert worst <= MARGIN


def test_straight_path_keeps_cruise_speed(robot):
    path = np.array([[-3.0, 0.0], [3.0, 0.0]])
    new = drive(robot, path, 0.0)
    old = drive(robot, path, 0.0, FollowerConfig(corner_braking=False))
    assert new[1] and old[1]
    assert new[2] == pytest.approx(old[2])
