"""The speed law bounded by trusted space, and the safe-optimistic method that uses it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenesense_explore.mapping import FREE, OCCUPIED, UNKNOWN
from scenesense_explore.planners import (
    METHODS,
    FollowerConfig,
    PathFollower,
    stop_speed,
    trusted_length,
)
from scenesense_explore.robots import DEFAULT_ROBOT, ROBOT_PRESETS

VOXEL = 0.1
FAST = ROBOT_PRESETS["cmu-fast"]


class GridMap:
    """A dense voxel grid answering the two queries the speed law makes of a map."""

    voxel_size = VOXEL

    def __init__(self, states: np.ndarray, first_key=(-20, -20, 0)):
        self.states, self.lo = states, np.array(first_key)

    def crop_keys(self, first_key, shape):
        out = np.full(shape, UNKNOWN, np.int8)
        lo = np.asarray(first_key) - self.lo
        extent = zip(lo, shape, self.states.shape, strict=True)
        src = [slice(max(a, 0), min(a + n, m)) for a, n, m in extent]
        dst = [slice(s.start - a, s.stop - a) for s, a in zip(src, lo, strict=True)]
        if all(s.stop > s.start for s in src):
            out[tuple(dst)] = self.states[tuple(src)]
        return out


def corridor(free_until_x: float, obstacle: tuple[float, float] | None = None, side=None):
    """Observed free band columns for x < ``free_until_x`` (world x from -2 m), unknown
    beyond; optionally an occupied column at ``obstacle`` and an unknown one at ``side``."""
    states = np.full((100, 40, 11), UNKNOWN, np.int8)
    x = (np.arange(100) - 20 + 0.5) * VOXEL
    states[x < free_until_x] = FREE
    for where, value in ((obstacle, OCCUPIED), (side, UNKNOWN)):
        if where is not None:
            i, j = (np.floor(np.array(where) / VOXEL) + 20).astype(int)
            states[i, j] = value
    return GridMap(states)


PATH = np.array([[0.0, 0.0], [6.0, 0.0]])


def length(grid, trust, path=PATH, robot=DEFAULT_ROBOT):
    return trusted_length(grid, path, robot, trust, clearance=0.01, margin=0.0, horizon_m=5.0)


def test_observed_trust_stops_before_unknown_space_and_every_trust_before_obstacles():
    open_ahead = corridor(3.0)
    assert length(open_ahead, "observed") == pytest.approx(3.0 - 0.25, abs=0.06)
    assert length(open_ahead, "unknown") == math.inf, "optimistic trusts unknown space"
    blocked = corridor(8.0, obstacle=(2.05, 0.05))
    assert length(blocked, "unknown") == pytest.approx(2.0 - 0.25, abs=0.06)
    assert length(corridor(8.0), "observed") == math.inf, "observed free ahead: no limit"
    with pytest.raises(ValueError, match="trust must be one of"):
        length(open_ahead, "predicted-free")


def test_the_whole_body_is_checked_not_the_centre_line():
    beside = length(corridor(8.0, side=(1.5, 0.15)), "observed")  # within the 0.2 m radius
    assert beside == pytest.approx(1.5 - 0.25, abs=0.06)
    clear = length(corridor(8.0, side=(1.5, 0.45)), "observed")  # beyond it
    assert clear == math.inf


@given(distance=st.floats(0.0, 20.0), delay=st.floats(0.0, 0.5))
def test_stop_speed_inverts_the_stopping_distance(distance, delay):
    robot = FAST
    v = stop_speed(distance, robot, delay)
    assert v >= 0
    travelled = v * (robot.response_time + delay) + v**2 / (2 * robot.braking_decel)
    assert travelled == pytest.approx(distance, rel=1e-9, abs=1e-9)
    assert stop_speed(distance + 0.1, robot, delay) > v


def _drive(grid, steps=40, robot=FAST):
    """A robot driving +x along PATH, its follower capped by the trusted-space law;
    (speeds, trusted lengths) per control step and where it ended, on a point-mass model of
    the robot."""
    follower = PathFollower(PATH, FollowerConfig(robot=robot))
    pose, speed, dt = np.array([0.0, 0.0, 0.0]), 0.0, 0.1
    speeds, trusted = [], []
    for _ in range(steps):
        rest = follower.rest(pose[:2])
        horizon = robot.stopping_distance(robot.max_speed) + VOXEL
        t = trusted_length(grid, rest, robot, "observed", 0.01, 0.0, horizon)
        follower.speed_limit = stop_speed(t - VOXEL, robot)
        linear, _ = follower.command(pose)
        step = robot.max_accel * dt if linear > speed else robot.braking_decel * dt
        speed = float(np.clip(linear, speed - step, speed + step))
        speeds.append(speed)
        trusted.append(t)
        pose = pose + np.array([speed * dt, 0.0, 0.0])
    return np.array(speeds), np.array(trusted), pose[0]


def test_a_robot_heading_into_unknown_space_slows_to_stop_inside_what_it_trusts():
    speeds, trusted, end = _drive(corridor(2.5))
    assert speeds[-1] == 0.0 and end + FAST.radius <= 2.5, "it stops with its body inside"
    stops = np.array([FAST.stopping_distance(v) for v in speeds])
    assert (stops <= trusted + 1e-9).all(), "the braking distance fits the trusted space"
    free_speeds, _, _ = _drive(corridor(9.0), steps=25)
    assert free_speeds.max() == pytest.approx(FAST.cruise_speed), "observed free: no slowing"


@settings(max_examples=25, deadline=None)
@given(free_until=st.floats(0.6, 5.5), robot=st.sampled_from(sorted(ROBOT_PRESETS)))
def test_at_every_step_the_braking_distance_fits_the_trusted_space(free_until, robot):
    spec = ROBOT_PRESETS[robot]
    speeds, trusted, end = _drive(corridor(free_until), steps=60, robot=spec)
    stops = np.array([spec.stopping_distance(v) for v in speeds])
    assert (stops <= trusted + 1e-9).all()
    edge = VOXEL * (math.floor(free_until / VOXEL - 0.5) + 1)  # of the last free voxel
    assert end + spec.radius <= edge + 1e-9, "it stops with its body inside"


def test_safe_optimistic_plans_like_optimistic_and_trusts_only_observed_space():
    safe, optimistic = METHODS["safe-optimistic"], METHODS["optimistic"]
    assert safe.planner == optimistic.planner and safe.settings == optimistic.settings
    assert safe.stop_trust == "observed" and optimistic.stop_trust is None
    assert all(METHODS[m].stop_trust is None for m in METHODS if m != "safe-optimistic")


def _layer_costmap(probability_ahead: float, from_x: float = 3.0):
    """A band costmap predicting ``probability_ahead`` for every column with x >= from_x."""
    from scenesense_explore.mapping import Costmap2D

    cost = np.full((100, 40), np.nan, np.float32)
    x = (np.arange(100) - 20 + 0.5) * VOXEL
    cost[x >= from_x] = probability_ahead
    return Costmap2D(cost, np.array([-2.0, -2.0]), VOXEL)


@pytest.mark.parametrize(
    ("probability", "free_below", "trusted"),
    [(0.1, 0.5, True), (0.6, 0.5, False), (0.6, 0.75, True), (0.3, 0.25, False)],
)
def test_predicted_trust_counts_unobserved_space_predicted_free(probability, free_below, trusted):
    grid = corridor(3.0)  # observed free to x = 3 m, unknown beyond, predicted from x = 3 m
    got = trusted_length(
        grid,
        PATH,
        DEFAULT_ROBOT,
        "predicted",
        clearance=0.01,
        margin=0.0,
        horizon_m=5.0,
        predicted=_layer_costmap(probability),
        free_below=free_below,
    )
    if trusted:
        assert got == math.inf
    else:
        assert got == pytest.approx(3.0 - 0.25, abs=0.06)


def test_predicted_trust_never_trusts_unpredicted_or_observed_occupied_space():
    kw = dict(clearance=0.01, margin=0.0, horizon_m=5.0, free_below=0.5)
    gap = _layer_costmap(0.0, from_x=4.0)  # nothing predicted between 3 and 4 m
    got = trusted_length(corridor(3.0), PATH, DEFAULT_ROBOT, "predicted", predicted=gap, **kw)
    assert got == pytest.approx(3.0 - 0.25, abs=0.06)
    none = trusted_length(corridor(3.0), PATH, DEFAULT_ROBOT, "predicted", predicted=None, **kw)
    assert none == pytest.approx(3.0 - 0.25, abs=0.06), "no layer: observed trust"
    wall = corridor(8.0, obstacle=(2.05, 0.05))
    got = trusted_length(
        wall, PATH, DEFAULT_ROBOT, "predicted", predicted=_layer_costmap(0.0), **kw
    )
    assert got == pytest.approx(2.0 - 0.25, abs=0.06)
    with pytest.raises(ValueError, match="free_below"):
        trusted_length(corridor(3.0), PATH, DEFAULT_ROBOT, "predicted", **{**kw, "free_below": 0})


@settings(max_examples=30, deadline=None)
@given(i=st.integers(-30, 110), j=st.integers(-30, 50), n=st.integers(1, 25), m=st.integers(1, 25))
def test_a_costmap_window_reads_what_at_reads_at_the_cell_centres(i, j, n, m):
    costmap = _layer_costmap(0.3)
    ii, jj = np.mgrid[0:n, 0:m]
    centres = (np.column_stack([ii.ravel(), jj.ravel()]) + [i, j] + 0.5) * VOXEL
    expected = costmap.at(centres).reshape(n, m)
    np.testing.assert_array_equal(costmap.window(np.array([i, j]), (n, m)), expected)
