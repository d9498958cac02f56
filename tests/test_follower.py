"""The path follower keeps the real MuJoCo robot's centre within the planner's safety margin
of the planned polyline, also where pure pursuit used to cut a corner, and rolls through
turns (no stop) where that margin allows."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenesense_explore.env.robot import Robot, RobotConfig
from scenesense_explore.houses import Box, House, boxes_to_mesh, voxelize_boxes
from scenesense_explore.planners.follower import FollowerConfig, PathFollower, distance_to_polyline

MARGIN = 0.08  # m: the planner's safety margin around the robot's body
CONTROL_S = 0.1  # s between commands, as in the episode runner
TIME_LIMIT_S = 15.0  # simulated seconds per run
STOP_SPEED = 0.1  # m/s: slower, the robot counts as stopped (turning in place too)
STOP_S = 0.3  # s: a slow stretch this long is a stop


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


class Run(NamedTuple):
    """One drive along a path."""

    worst: float  # m: the largest deviation of the robot's centre from the path
    done: bool  # the follower got to the end
    elapsed: float  # simulated seconds to the end
    speeds: np.ndarray  # m/s: the linear speed after each control step while following
    commands: np.ndarray  # (N, 2): the follower's (linear m/s, angular rad/s) commands


def drive(
    robot: Robot,
    path: np.ndarray,
    yaw: float,
    config: FollowerConfig | None = None,
    run_up: float = 0.0,
    offset: tuple[float, float] = (0.0, 0.0),
) -> Run:
    """Follow ``path`` from its start (moved by ``offset`` metres), then let the robot brake
    to a stop. ``run_up``: first drive straight along ``yaw`` at this speed (m/s) for a
    second, and move the path to start where the robot then is (less ``offset``), so that it
    meets the path moving (0: from rest)."""
    robot.reset(np.array([path[0, 0] + offset[0], path[0, 1] + offset[1], yaw]))
    if run_up > 0:
        for _ in range(10):
            robot.step(run_up, 0.0, CONTROL_S)
        path = path + (robot.pose[:2] - path[0]) - offset
    follower = PathFollower(path, config)
    worst, elapsed, speeds, commands = 0.0, 0.0, [], []
    while elapsed < TIME_LIMIT_S:
        linear, angular = follower.command(robot.pose)
        if follower.done:
            break
        commands.append((linear, angular))
        elapsed += robot.step(linear, angular, CONTROL_S)[2]
        speeds.append(robot.speed)
        worst = max(worst, follower.deviation(robot.pose[:2]))
    for _ in range(10):  # the robot keeps moving while it brakes after the last command
        robot.step(0.0, 0.0, CONTROL_S)
        worst = max(worst, follower.deviation(robot.pose[:2]))
    return Run(worst, follower.done, elapsed, np.array(speeds), np.array(commands))


def longest_stop(speeds: np.ndarray) -> float:
    """Seconds (s) of the longest run of control steps that end under ``STOP_SPEED``."""
    longest = run = 0
    for slow in speeds < STOP_SPEED:
        run = run + 1 if slow else 0
        longest = max(longest, run)
    return longest * CONTROL_S


def start_at(angle_deg: float, left: bool = True, length: float = 1.5) -> np.ndarray:
    """A one-leg path from the origin at ``angle_deg`` to +x (the robot's heading)."""
    a = np.radians(angle_deg) * (1 if left else -1)
    return np.array([[0.0, 0.0], [length * np.cos(a), length * np.sin(a)]])


def zigzag() -> np.ndarray:
    """Five 1 m legs at ±30° to +x: four 60° vertices."""
    legs = [np.radians(30 if i % 2 == 0 else -30) for i in range(5)]
    return np.cumsum([[0.0, 0.0]] + [[np.cos(a), np.sin(a)] for a in legs], axis=0)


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
    run = drive(robot, corner(0.38, turn_deg), np.radians(yaw_deg))
    assert run.done
    assert run.worst <= MARGIN


def test_old_follower_cuts_the_corner_past_the_margin(robot):
    # without corner braking pure pursuit aims at the second leg at once: the check can fail
    old = FollowerConfig(corner_braking=False)
    run = drive(robot, corner(0.38, 90), 0.0, old)
    assert run.done
    assert run.worst > MARGIN + 0.02


@settings(max_examples=50, deadline=None)
@given(
    first=st.floats(0.1, 1.0),
    turn_deg=st.floats(20.0, 160.0),
    left=st.booleans(),
    yaw_deg=st.sampled_from([0.0, 90.0, -90.0]),
)
def test_any_corner_stays_in_margin(robot, first, turn_deg, left, yaw_deg):
    run = drive(robot, corner(first, turn_deg, left), np.radians(yaw_deg))
    assert run.done
    assert run.worst <= MARGIN


def test_zigzag_and_curve_stay_in_margin(robot):
    # a half circle of radius 0.3 m in 10° steps: no vertex is sharp, the curve is
    angles = np.radians(np.arange(0, 181, 10))
    arc = np.stack([0.3 * np.sin(angles), 0.3 - 0.3 * np.cos(angles)], axis=1)
    curve = np.vstack([[-0.5, 0.0], arc, arc[-1] + [-1.0, 0.0]])
    for path, yaw in ((zigzag(), np.radians(30)), (curve, 0.0)):
        run = drive(robot, path, yaw)
        assert run.done
        assert run.worst <= MARGIN


def test_straight_path_keeps_cruise_speed(robot):
    path = np.array([[-3.0, 0.0], [3.0, 0.0]])
    new = drive(robot, path, 0.0)
    old = drive(robot, path, 0.0, FollowerConfig(corner_braking=False))
    assert new.done and old.done
    assert new.elapsed == pytest.approx(old.elapsed)


@settings(max_examples=40, deadline=None)
@given(
    angle_deg=st.floats(30.0, 150.0),
    left=st.booleans(),
    run_up=st.sampled_from([0.0, 0.5]),
)
def test_start_at_an_angle_stays_in_margin(robot, angle_deg, left, run_up):
    # a path leaving the robot at an angle to its heading, with the robot at rest or moving
    run = drive(robot, start_at(angle_deg, left), 0.0, run_up=run_up)
    assert run.done
    assert run.worst <= MARGIN


def lead_in_path(turn_deg: float, speed: float = 0.5) -> np.ndarray:
    """What the episode runner gives a robot moving at ``speed`` (m/s) along +x whose new path
    leaves at ``turn_deg`` to its heading: a lead-in as long as its stopping distance plus
    0.05 m, then the path (1.5 m)."""
    cfg = FollowerConfig()
    lead = cfg.stopping_distance(speed) + 0.05
    return corner(lead, turn_deg)


def slowest(run: Run, from_rest: bool) -> float:
    """The lowest linear speed (m/s), after the first half second for a start from rest."""
    return float(run.speeds[5 if from_rest else 0 :].min())


@pytest.mark.parametrize(
    ("name", "path", "run_up"),
    [
        ("90° corner", corner(1.5, 90), 0.0),
        ("135° corner", corner(1.5, 135), 0.0),
        ("90° off a moving robot", lead_in_path(90), 0.5),
        ("120° off a moving robot", lead_in_path(120), 0.5),
    ],
)
def test_rolls_through_turns_without_a_stop(robot, name, path, run_up):
    rolled = drive(robot, path, 0.0, run_up=run_up)
    braked = drive(robot, path, 0.0, FollowerConfig(roll_speed=0.0), run_up=run_up)
    assert rolled.done and braked.done
    assert rolled.worst <= MARGIN
    assert longest_stop(rolled.speeds) < STOP_S - 1e-9
    assert slowest(rolled, run_up == 0) > STOP_SPEED + 0.03
    # without rolling the robot turns in place at the sharper turns (a stop) and slows to
    # just above the threshold at the right angles
    assert slowest(braked, run_up == 0) < STOP_SPEED + 0.01
    if "90°" not in name:
        assert longest_stop(braked.speeds) >= STOP_S - 1e-9


def test_rolling_shortens_the_turn_in_place_at_a_start_from_rest(robot):
    # from rest a path at 90° to the heading needs a turn in place first: rolling at once
    # would end a turning radius (0.1 m) off the path, and turning the 20° or so that make
    # room takes about 0.4 s at 4 rad/s², so a short stop remains; rolling shortens it
    path = start_at(90)
    rolled = drive(robot, path, 0.0)
    braked = drive(robot, path, 0.0, FollowerConfig(roll_speed=0.0))
    assert rolled.done and braked.done
    assert rolled.worst <= MARGIN
    assert longest_stop(rolled.speeds) <= longest_stop(braked.speeds) - 0.2 + 1e-9


# runs (path, yaw, run-up speed) on which roll_speed = 0 and align_turn_rate = 0 must give the
# old commands
OLD_RUNS = {
    "corner": (corner(1.5, 90), 0.0, 0.0),
    "start": (start_at(90), 0.0, 0.0),
    "zigzag": (zigzag(), np.radians(30), 0.0),
    "short leg": (corner(0.38, 135), np.radians(-90), 0.0),
    "moving start": (start_at(120, left=False), 0.0, 0.5),
}


def fingerprint(commands: np.ndarray) -> tuple[float, ...]:
    """Count, sums and index-weighted sums of a run's linear and angular commands."""
    k = np.arange(len(commands))
    return (len(commands), *commands.sum(0), *(k[:, None] * commands).sum(0))


def test_no_rolling_and_no_slack_give_the_commands_of_old(robot):
    # the fingerprints of the follower before rolling, on the same runs
    old = {
        "corner": (47, 28.36987949, 17.30034414, 638.2966581, 439.1740127),
        "start": (30, 13.21256839, 18.3673275, 256.4767001, 99.87068351),
        "zigzag": (84, 47.8476662, 1.318505234, 1928.613327, 509.8270018),
        "short leg": (43, 14.82841482, 42.60543037, 438.6673667, 607.2777097),
        "moving start": (36, 13.37955407, -23.34116464, 341.921619, -159.5369962),
    }
    for name, (path, yaw, run_up) in OLD_RUNS.items():
        old_config = FollowerConfig(roll_speed=0.0, align_turn_rate=0.0)
        run = drive(robot, path, yaw, old_config, run_up=run_up)
        assert fingerprint(run.commands) == pytest.approx(old[name], rel=1e-9, abs=1e-9), name


def test_a_robot_on_the_edge_of_its_allowance_is_not_held_still(robot):
    # 0.1 m before a 20° bend towards it, 0.075 m off the path (the edge of what the follower
    # allows itself), heading 10° outside the bearing of its target, whose line grazes that
    # edge: the proportional turn approached the bearing ever more slowly while the
    # straight-ahead braking cap held the robot still; now it turns past it and goes
    bend = np.radians(20)
    path = np.array([[-0.3, 0.0], [0.0, 0.0], 1.5 * np.array([np.cos(bend), np.sin(bend)])])
    start = dict(yaw=np.radians(10), offset=(0.2, 0.075))
    run = drive(robot, path, **start)
    held = drive(robot, path, config=FollowerConfig(align_turn_rate=0.0), **start)
    assert run.done and run.worst <= MARGIN - 0.004
    assert longest_stop(run.speeds) <= 0.4 + 1e-9  # the 10° turn that makes room
    assert longest_stop(held.speeds) >= 3.0


# The rolling join of house 29, seed 0, heuristic, zero latency, at t = 52.1 s (metres, from
# where the robot was): on along its heading (west) while it slows, round a circle of 0.22 m
# through south and east until it faces the new path, then straight to it and on.
U_TURN_JOIN = np.array(
    [
        [7.995, 2.495],
        [7.826, 2.474],
        [7.784, 2.465],
        [7.743, 2.449],
        [7.706, 2.426],
        [7.674, 2.397],
        [7.647, 2.362],
        [7.626, 2.324],
        [7.613, 2.283],
        [7.607, 2.239],
        [7.608, 2.196],
        [7.617, 2.153],
        [7.633, 2.113],
        [7.656, 2.076],
        [7.686, 2.043],
        [7.72, 2.016],
        [7.758, 1.996],
        [7.8, 1.982],
        [7.843, 1.976],
        [7.886, 1.978],
        [7.929, 1.987],
        [7.969, 2.003],
        [8.006, 2.026],
        [8.039, 2.055],
        [8.393, 2.482],
        [8.654, 2.807],
        [8.635, 3.267],
    ]
) - [7.995, 2.495]


def test_a_loop_within_the_lookahead_is_driven_not_cut(robot):
    # a little way into the loop, all of it lies within the lookahead of the robot, so the
    # follower skipped it, turned in place and drove straight across, 0.22 m off the path,
    # into a box
    run = drive(robot, U_TURN_JOIN, -3.021, run_up=0.68, offset=(0.004, -0.044))
    assert longest_stop(run.speeds) < STOP_S - 1e-9
    assert run.done
    assert run.worst <= MARGIN


def test_distance_to_polyline():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    points = np.array([[0.5, 0.2], [2.0, 0.5], [-1.0, 0.0], [1.0, 2.0]])
    np.testing.assert_allclose(distance_to_polyline(points, path), [0.2, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(distance_to_polyline(points[:1], path[:1]), [np.hypot(0.5, 0.2)])
