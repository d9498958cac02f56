"""Perception latency: a frame reaches the map ``CameraConfig.latency`` seconds after capture."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenesense_explore.env import SceneSenseExploreEnv
from scenesense_explore.mapping import IntegrationStats
from scenesense_explore.sensors import CameraConfig, camera_preset

DT = 0.1  # s, the env's control period


def _maps(latency: float, actions: list[tuple[float, float]]) -> list[tuple]:
    """The map's log-odds block and its first key after reset and after each action."""
    env = SceneSenseExploreEnv(
        house=0, camera=CameraConfig(width=24, height=24, latency=latency), control_dt=DT
    )
    env.reset(seed=3)
    out = [(env.map.logodds.copy(), env.map.lo.copy())]
    for action in actions:
        env.step(np.array(action, np.float32))
        out.append((env.map.logodds.copy(), env.map.lo.copy()))
    return out


def _same(a: tuple, b: tuple) -> bool:
    (grid_a, lo_a), (grid_b, lo_b) = a, b
    return np.array_equal(lo_a, lo_b) and np.array_equal(grid_a, grid_b, equal_nan=True)


@settings(max_examples=6, deadline=None)
@given(
    steps=st.integers(1, 3),
    actions=st.lists(st.tuples(st.floats(0.0, 1.0), st.floats(-1.0, 1.0)), min_size=6, max_size=6),
)
def test_a_delayed_map_is_the_prompt_map_of_steps_before(steps, actions):
    prompt = _maps(0.0, actions)
    delayed = _maps(steps * DT, actions)
    assert _same(delayed[0], prompt[0])  # the start frame is mapped at once
    for k in range(1, len(actions) + 1):
        assert _same(delayed[k], prompt[max(k - steps, 0)]), f"step {k}"


def test_latency_rounds_up_to_control_steps():
    actions = [(0.8, 0.3)] * 4
    prompt = _maps(0.0, actions)
    delayed = _maps(0.15, actions)  # 1.5 control periods: mapped 2 steps late
    for k in range(2, 5):
        assert _same(delayed[k], prompt[k - 2])


def test_nothing_is_reported_mapped_before_it_arrives():
    env = SceneSenseExploreEnv(house=0, camera=CameraConfig(width=24, height=24, latency=0.3))
    _, info = env.reset(seed=0)
    start = info["coverage"]
    for _ in range(3):  # frames of t = 0.1, 0.2, 0.3 s arrive at 0.4, 0.5, 0.6 s
        _, reward, *_, info = env.step(np.array([1.0, 1.0], np.float32))
        assert reward == 0.0 and info["coverage"] == start
        assert env.last_scan.newly_observed == 0 and env.last_scan.new_keys.shape == (0, 3)
    for _ in range(3):
        env.step(np.array([1.0, 1.0], np.float32))
    assert env.coverage.fraction > start


def test_combined_stats_sum_and_stack():
    keys = np.array([[1, 2, 3]], np.int64)
    one = IntegrationStats(5, 1, 4, 2, 3, 1, keys)
    both = IntegrationStats.combined([one, one])
    assert (both.rays, both.dropped, both.newly_observed) == (10, 2, 2)
    assert both.new_keys.shape == (2, 3)
    none = IntegrationStats.combined([])
    assert none.rays == 0 and none.new_keys.shape == (0, 3)


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf, 11.0])
def test_bad_latency_is_a_clear_error(bad):
    with pytest.raises(ValueError, match="latency"):
        CameraConfig(latency=bad)
    with pytest.raises(ValueError, match="latency"):
        camera_preset("d435", latency=bad)
