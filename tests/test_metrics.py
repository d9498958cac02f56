"""Stops, obstacle clearance and bootstrap intervals of scenesense_explore.metrics."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import scenesense_explore.metrics.clearance as clearance_module
from scenesense_explore.metrics import (
    EpisodeRecorder,
    body_clearance,
    bootstrap_mean_ci,
    paired_difference_ci,
    paired_ratio_ci,
    stop_durations,
)


def record(speeds, spinning=None, xs=None, dt=0.1):
    """A recorder fed one row per speed, ``dt`` seconds apart, moving along x."""
    rec = EpisodeRecorder(max_speed=1.0)
    spinning = spinning or [False] * len(speeds)
    xs = xs if xs is not None else [0.0] * len(speeds)
    for i, (v, spin, x) in enumerate(zip(speeds, spinning, xs, strict=True)):
        info = {
            "sim_time_s": dt * i,
            "coverage": 0.0,
            "floor_area_m2": 0.0,
            "pose": (x, 0.0, 0.0),
            "collisions": 0,
            "collision_time_s": 0.0,
        }
        rec.step(info, v, waiting=False, spinning=spin)
    return rec


def test_stops_of_a_hand_made_speed_trace():
    # rows 0-2 spin in place (excluded), row 3 alone is slow: 0.1 s, would be 0.3 s with the spin
    # rows 6-7 stopped 0.2 s (too short), rows 9-11 turn in place 0.3 s (counts),
    # rows 14-18 stopped 0.5 s at the very end (counts).
    speeds = [0.0, 0.0, 0.0, 0.05, 0.5, 0.5, 0.0, 0.0, 0.5, 0.02, 0.02, 0.02, 0.5, 0.5]
    speeds += [0.0] * 5
    spinning = [True] * 3 + [False] * (len(speeds) - 3)
    m = record(speeds, spinning).summary()
    assert m["stops"] == 2
    assert m["stop_time_s"] == pytest.approx(0.8)
    assert m["longest_stop_s"] == pytest.approx(0.5)
    # the spin rows count once the flag is off: rows 0-3 last 0.3 s (row 0 has dt 0)
    assert record(speeds).summary()["stops"] == 3


def test_stops_of_an_empty_or_always_moving_trace():
    for speeds in ([], [0.5] * 10):
        m = record(speeds).summary()
        assert (m["stops"], m["stop_time_s"], m["longest_stop_s"]) == (0, 0.0, 0.0)


@given(
    st.lists(st.tuples(st.floats(0, 1), st.floats(0.01, 0.5), st.booleans()), max_size=60),
    st.floats(0, 1),
)
def test_stop_durations_invariants(rows, min_stop_s):
    table = np.array(rows, dtype=float).reshape(-1, 3)
    speed, dt, spin = table[:, 0], table[:, 1], table[:, 2].astype(bool)
    slow = (speed < 0.1) & ~spin
    d = stop_durations(speed, dt, 0.1, min_stop_s, spin)
    assert np.all(d >= min_stop_s - 1e-9)
    assert d.sum() <= dt[slow].sum() + 1e-9
    assert len(stop_durations(speed, dt, 0.1, 0.0, spin)) == np.sum(np.diff(slow, prepend=0) == 1)


def brute_clearance(xy, lo, hi, radius):
    out = []
    for px, py in xy:
        best = math.inf
        for (x0, y0), (x1, y1) in zip(lo, hi, strict=True):
            dx = max(x0 - px, 0.0, px - x1)
            dy = max(y0 - py, 0.0, py - y1)
            best = min(best, math.hypot(dx, dy))
        out.append(best - radius)
    return np.array(out)


coord = st.floats(-5, 5)
size = st.floats(0, 2)


@given(
    st.lists(st.tuples(coord, coord, size, size), min_size=1, max_size=12),
    st.lists(st.tuples(coord, coord), min_size=1, max_size=20),
    st.floats(0, 0.5),
)
def test_body_clearance_matches_a_per_box_loop(boxes, points, radius):
    b = np.array(boxes)
    lo, hi = b[:, :2], b[:, :2] + b[:, 2:]
    xy = np.array(points)
    expected = brute_clearance(xy, lo, hi, radius)
    np.testing.assert_allclose(body_clearance(xy, lo, hi, radius), expected, atol=1e-9)


def test_body_clearance_inside_a_box_chunks_and_no_boxes(monkeypatch):
    lo, hi = np.array([[0.0, 0.0], [3.0, 0.0]]), np.array([[1.0, 1.0], [4.0, 2.0]])
    xy = np.array([[0.5, 0.5], [2.0, 0.5], [5.0, 5.0], [3.5, 2.0]])
    gap = body_clearance(xy, lo, hi, 0.25)
    np.testing.assert_allclose(gap, [-0.25, 0.75, math.hypot(1.0, 3.0) - 0.25, -0.25])
    rng = np.random.default_rng(1)
    lo = rng.uniform(-5, 5, (37, 2))
    hi = lo + rng.uniform(0, 1, (37, 2))
    xy = rng.uniform(-6, 6, (101, 2))
    whole = body_clearance(xy, lo, hi, 0.2)
    monkeypatch.setattr(clearance_module, "_CHUNK_ELEMENTS", 7)  # split boxes and positions
    np.testing.assert_array_equal(body_clearance(xy, lo, hi, 0.2), whole)
    assert np.all(np.isinf(body_clearance(xy, np.zeros((0, 2)), np.zeros((0, 2)), 0.2)))


def test_clearance_figures_of_a_scripted_recorder():
    # body radius 0.2 m approaching a box whose near face is at x = 1 m; gaps 0.8, 0.5, 0.2, -0.1
    rec = record([0.3] * 4, xs=[0.0, 0.3, 0.6, 0.9])
    assert rec.summary()["min_clearance_m"] is None and rec.summary()["margin_time_s"] is None
    lo, hi = np.array([[1.0, -1.0], [-9.0, 5.0]]), np.array([[2.0, 1.0], [9.0, 6.0]])
    rec.set_obstacles(lo, hi, radius=0.2, margin=0.3)
    m = rec.summary()
    assert m["min_clearance_m"] == pytest.approx(-0.1)
    assert m["margin_time_s"] == pytest.approx(0.2)  # rows 2 and 3, 0.1 s each
    rec.set_obstacles(np.zeros((0, 2)), np.zeros((0, 2)), radius=0.2, margin=0.3)
    m = rec.summary()
    assert m["min_clearance_m"] is None and m["margin_time_s"] == 0.0


def test_collision_figures_as_the_field_reports_them():
    rec = record([0.3] * 4, xs=[0.0, 0.3, 0.6, 0.9])
    m = rec.summary()
    assert m["collision_free"] and m["impact_speed_max_mps"] is None
    assert m["impact_speed_mean_mps"] is None
    info = {"sim_time_s": 0.4, "coverage": 0.0, "floor_area_m2": 0.0, "pose": (0.9, 0.0, 0.0)}
    info |= {"collisions": 2, "collision_time_s": 0.3, "impact_speeds": (1.2, 0.4)}
    rec.step(info, 0.0, waiting=False)
    m = rec.summary()
    assert not m["collision_free"] and m["collisions"] == 2
    assert m["impact_speed_max_mps"] == 1.2 and m["impact_speed_mean_mps"] == pytest.approx(0.8)


def test_constant_ratio_gives_that_ratio_with_a_zero_width_interval():
    old = np.random.default_rng(0).uniform(1, 5, 20)
    assert paired_ratio_ci(2 * old, old) == (2.0, 2.0, 2.0)
    assert paired_difference_ci(old + 1.5, old) == pytest.approx((1.5, 1.5, 1.5))
    assert bootstrap_mean_ci(np.full(9, 3.0)) == (3.0, 3.0, 3.0)


def test_zero_old_mean_gives_nan():
    assert all(math.isnan(v) for v in paired_ratio_ci(np.ones(4), np.zeros(4)))


def explicit_percentile(values, q):
    """Linear-interpolation percentile, written out (numpy's default method)."""
    v = sorted(values)
    h = (len(v) - 1) * q / 100
    i = math.floor(h)
    return v[i] if i + 1 == len(v) else v[i] + (h - i) * (v[i + 1] - v[i])


def test_intervals_equal_an_explicit_loop_with_the_same_seed():
    new, old = [3.0, 1.0, 4.0], [0.0, 0.0, 2.0]  # many resamples have old mean 0: dropped
    n_boot, seed, level = 300, 7, 0.9
    rng = np.random.default_rng(seed)
    ratios, diffs = [], []
    for _ in range(n_boot):
        idx = rng.integers(0, len(new), size=len(new))
        num, den = sum(new[i] for i in idx), sum(old[i] for i in idx)
        diffs.append(sum(new[i] - old[i] for i in idx) / len(idx))
        if den != 0:
            ratios.append(num / den)
    assert 0 < len(ratios) < n_boot
    r, lo, hi = paired_ratio_ci(np.array(new), np.array(old), level, n_boot, seed)
    assert r == pytest.approx(8 / 2)
    assert (lo, hi) == pytest.approx(
        (explicit_percentile(ratios, 5), explicit_percentile(ratios, 95))
    )
    d, lo, hi = paired_difference_ci(np.array(new), np.array(old), level, n_boot, seed)
    assert d == pytest.approx(2.0)
    assert (lo, hi) == pytest.approx(
        (explicit_percentile(diffs, 5), explicit_percentile(diffs, 95))
    )


def test_interval_contains_the_point_estimate():
    rng = np.random.default_rng(4)
    old = rng.uniform(10, 20, 30)
    new = old * rng.uniform(0.6, 0.9, 30)
    for est, lo, hi in (
        bootstrap_mean_ci(old),
        paired_ratio_ci(new, old),
        paired_difference_ci(new, old),
    ):
        assert lo < est < hi


values = st.lists(st.floats(0.1, 100), min_size=1, max_size=15)


@given(values, st.data())
def test_interval_bounds(old, data):
    old = np.array(old)
    new = np.array(data.draw(st.lists(st.floats(0, 100), min_size=len(old), max_size=len(old))))
    m, lo, hi = bootstrap_mean_ci(new, n_boot=200)  # resampled means stay within the data
    assert new.min() - 1e-9 <= lo <= hi <= new.max() + 1e-9
    # a ratio of sums of positive terms lies between the smallest and largest pair ratio
    r, lo, hi = paired_ratio_ci(new, old, n_boot=200)
    pair = new / old
    assert pair.min() * (1 - 1e-12) <= lo <= hi <= pair.max() * (1 + 1e-12)
    assert pair.min() * (1 - 1e-12) <= r <= pair.max() * (1 + 1e-12)


@pytest.mark.parametrize(
    "new, old, kwargs",
    [
        ([1.0, 2.0], [1.0], {}),
        ([[1.0, 2.0]], [[1.0, 2.0]], {}),
        ([1.0, np.nan], [1.0, 2.0], {}),
        ([1.0, 2.0], [1.0, np.inf], {}),
        ([], [], {}),
        ([1.0, 2.0], [1.0, 2.0], {"level": 1.5}),
        ([1.0, 2.0], [1.0, 2.0], {"n_boot": 0}),
    ],
)
def test_bad_inputs_raise(new, old, kwargs):
    new, old = np.array(new), np.array(old)
    for fn in (paired_ratio_ci, paired_difference_ci):
        with pytest.raises(ValueError):
            fn(new, old, **kwargs)


@pytest.mark.parametrize(
    "x, kwargs",
    [
        ([], {}),
        ([[1.0, 2.0]], {}),
        ([1.0, np.nan], {}),
        ([1.0], {"level": 0.0}),
        ([1.0], {"n_boot": 2.5}),
    ],
)
def test_bad_single_array_inputs_raise(x, kwargs):
    with pytest.raises(ValueError):
        bootstrap_mean_ci(np.array(x), **kwargs)
