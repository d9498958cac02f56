"""Camera presets (ideal, D435-like, short-range) and a map that noise cannot break."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scenesense_explore.houses import Box, boxes_to_mesh
from scenesense_explore.mapping import FREE, OCCUPIED, UNKNOWN, MapConfig, OccupancyMap
from scenesense_explore.sensors import (
    CAMERA_PRESETS,
    CameraConfig,
    RGBDCamera,
    camera_preset,
    height_for_vfov,
)

FLOOR = [Box((-20, -20, -0.1), (20, 20, 0.0), kind="floor")]
D435 = camera_preset("d435")


def _wall(x: float) -> list[Box]:
    """A wall across the camera's view, its face at x metres."""
    return [Box((x, -20, -5), (x + 0.2, 20, 10))]


# ------------------------------------------------------------------ presets
def test_ideal_is_todays_default_camera():
    assert CAMERA_PRESETS["ideal"] == CameraConfig()
    assert camera_preset("ideal", width=128, height=128) == CameraConfig(width=128, height=128)


def test_d435_preset_follows_the_datasheet_and_the_pinhole_model():
    assert D435.hfov_deg == 87.0 and D435.max_range == 4.0 and D435.min_range == 0.28
    assert abs(D435.vfov_deg - 58.0) < 0.5  # the height is computed, not hard-coded
    assert D435.depth_sigma(2.0) == pytest.approx(0.04)  # 2 % at 2 m
    assert 0 < D435.dropout < 0.2
    # 128 x 80 px at 87 deg gives about 61 deg vertically
    assert camera_preset("d435", height=80).vfov_deg == pytest.approx(61.34, abs=0.01)
    wide = camera_preset("d435", width=256)
    assert wide.height == height_for_vfov(256, 87.0, 58.0) and abs(wide.vfov_deg - 58) < 0.3


def test_short_preset_is_the_habitat_exploration_camera():
    short = CAMERA_PRESETS["short"]
    assert short.max_range == 3.2 and short.hfov_deg == 90.0 and short.noisy


def test_preset_errors_name_the_allowed_values():
    with pytest.raises(ValueError, match="ideal, d435, short"):
        camera_preset("kinect")
    with pytest.raises(ValueError, match=r"allowed: .*max_range"):
        camera_preset("d435", range_m=3.0)
    with pytest.raises(ValueError, match="below the minimum range"):
        camera_preset("d435", max_range=0.2)
    with pytest.raises(ValueError, match=r"1\.\.170"):
        camera_preset("d435", hfov_deg=175.0)
    with pytest.raises(ValueError, match=r"1\.\.170"):
        CameraConfig(hfov_deg=0.5)
    with pytest.raises(ValueError, match=">= 0"):
        camera_preset("d435", depth_noise_quadratic=-0.01)
    with pytest.raises(ValueError, match=">= 0"):
        CameraConfig(depth_noise=-0.01)
    with pytest.raises(ValueError, match=r"\[0, 1\)"):
        camera_preset("short", dropout=1.0)
    base = CameraConfig(width=64, height=64)
    assert camera_preset(base, min_range=0.3) == dataclasses.replace(base, min_range=0.3)


# ------------------------------------------------------------------ the camera's noise
@given(distance=st.floats(0.02, 0.24), no_return_as_free=st.booleans(), yaw=st.floats(-0.1, 0.1))
def test_pixels_nearer_than_the_minimum_range_never_mark_free(distance, no_return_as_free, yaw):
    cam = RGBDCamera(boxes_to_mesh(_wall(distance)), camera_preset("d435", width=32))
    frame = cam.render(0.0, 0.0, yaw, rng=np.random.default_rng(0))
    assert (frame.depth == 0).all() and frame.failed is not None and frame.failed.all()
    for config in (MapConfig(no_return_as_free=no_return_as_free), MapConfig().for_camera(D435)):
        config = dataclasses.replace(config, no_return_as_free=no_return_as_free)
        m = OccupancyMap(config)
        assert m.integrate(frame).newly_observed == 0
        assert not (m.states()[0] == FREE).any()


def test_dropouts_never_clear_space_with_no_return_as_free():
    config = camera_preset("d435", width=32, dropout=0.5, depth_noise_quadratic=0.0)
    frame = RGBDCamera(boxes_to_mesh(_wall(2.05)), config).render(0, 0, 0, np.random.default_rng(1))
    assert frame.failed.mean() > 0.3 and (frame.depth[frame.failed] == 0).all()
    m = OccupancyMap(MapConfig(no_return_as_free=True).for_camera(config))
    m.integrate(frame)
    states, lo = m.states()
    beyond = np.argwhere(states == FREE)[:, 0] + lo[0]
    assert beyond.max() < 21  # nothing free behind the voxel of the wall's face (x = 2.05 m)
    frame.failed = None  # read as empty space, the dropouts would clear through the wall
    m = OccupancyMap(MapConfig(no_return_as_free=True).for_camera(config))
    m.integrate(frame)
    assert (np.argwhere(m.states()[0] == FREE)[:, 0] + m.states()[1][0]).max() > 50


def test_noise_is_reproducible_per_seed_and_off_without_a_generator():
    cam = RGBDCamera(boxes_to_mesh(FLOOR + _wall(3.0)), D435)
    a = cam.render(0.0, 0.0, 0.0, rng=np.random.default_rng(7))
    b = cam.render(0.0, 0.0, 0.0, rng=np.random.default_rng(7))
    c = cam.render(0.0, 0.0, 0.0, rng=np.random.default_rng(8))
    clean = cam.render(0.0, 0.0, 0.0)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.failed, b.failed)
    assert not np.array_equal(a.depth, c.depth) and not np.array_equal(a.depth, clean.depth)
    assert clean.failed is None  # no min-range pixel: nothing is nearer than 0.28 m


def test_same_seed_same_noisy_map_in_the_env():
    from scenesense_explore.env import SceneSenseExploreEnv

    def run(seed):
        env = SceneSenseExploreEnv(house=0, camera=camera_preset("d435", width=32))
        env.reset(seed=seed)
        for _ in range(3):
            env.step(np.array([0.5, 0.3], np.float32))
        assert env.map.config.handles_noise
        return env.map.logodds

    np.testing.assert_array_equal(run(4), run(4))
    assert not np.array_equal(run(4), run(5))


@pytest.mark.parametrize("quadratic", [0.01, 0.0019])
def test_quadratic_sigma_grows_with_the_square_of_the_distance(quadratic):
    spread = []
    for z in (1.0, 2.0):
        config = CameraConfig(width=64, height=64, depth_noise_quadratic=quadratic)
        cam = RGBDCamera(boxes_to_mesh(_wall(z)), config)
        frames = [cam.render(0.0, 0.0, 0.0, rng=np.random.default_rng(s)) for s in range(4)]
        error = np.concatenate([(f.depth - z).ravel() for f in frames])
        assert abs(error.mean()) < 0.05 * quadratic * z * z + 1e-6
        spread.append(error.std())
        assert spread[-1] == pytest.approx(quadratic * z * z, rel=0.05)
    assert spread[1] / spread[0] == pytest.approx(4.0, rel=0.08)


# ------------------------------------------------------------------ the map under noise
def _noisy_map(boxes, frames=20, noise_handling=True, seed=0):
    cam = RGBDCamera(boxes_to_mesh(boxes), D435)
    config = MapConfig().for_camera(D435)
    if not noise_handling:
        config = dataclasses.replace(config, noise_handling=None)
    m = OccupancyMap(config)
    rng = np.random.default_rng(seed)
    for i in range(frames):
        m.integrate(cam.render(0.0, 0.0, 0.03 * i, rng=rng))
    return m


def test_a_floor_under_noise_stays_free_in_the_first_air_layer():
    m = _noisy_map(FLOOR)
    states, lo = m.states()
    air = states[:, :, -lo[2]]  # voxels 0 .. 0.1 m above the floor
    assert (air == FREE).sum() > 200 and not (air == OCCUPIED).any()
    floor = states[:, :, -lo[2] - 1]
    assert (floor == OCCUPIED).sum() > 0.8 * (floor != UNKNOWN).sum()
    raw = _noisy_map(FLOOR, noise_handling=False)  # what plain single-hit updates make of it
    raw_states, raw_lo = raw.states()
    assert (raw_states[:, :, -raw_lo[2]] == OCCUPIED).sum() > 100


def test_a_real_obstacle_under_noise_is_still_mapped():
    m = _noisy_map(FLOOR + [Box((1.5, -0.3, 0.0), (1.8, 0.3, 0.3))])
    band = m.state_at(
        np.array([[1.55, y, z] for y in (-0.2, 0.0, 0.2) for z in (0.05, 0.15, 0.25)])
    )
    assert (band == OCCUPIED).mean() > 0.7


def test_a_single_isolated_hit_is_no_obstacle_when_the_noise_model_asks_for_evidence():
    origin, point = np.array([0.05, 0.05, 0.9]), np.array([[1.55, 0.25, 0.45]])
    plain = OccupancyMap()
    plain.integrate_points(origin, point)
    assert plain.state_at(point)[0] == OCCUPIED  # today's semantics: one hit suffices
    noisy = OccupancyMap(MapConfig().for_camera(D435))
    noisy.integrate_points(origin, point)
    assert noisy.state_at(point)[0] == FREE
    noisy.integrate_points(origin, point)
    assert noisy.state_at(point)[0] == OCCUPIED  # a second scan confirms it


@given(
    x=st.floats(0.4, 2.0),
    y=st.floats(-1.0, 1.0),
    z=st.floats(0.3, 1.5),
)
def test_one_stray_return_in_a_noisy_depth_image_never_blocks(x, y, z):
    """A depth image of empty space but for one pixel: that return leaves no occupied voxel."""
    cfg = camera_preset("d435", width=32)
    rot = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # looking along +x
    position = np.array([0.0, 0.0, cfg.mount_height])
    cam_point = rot.T @ (np.array([x, y, z]) - position)
    u = cam_point[0] / cam_point[2] * cfg.focal + cfg.width / 2
    v = cam_point[1] / cam_point[2] * cfg.focal + cfg.height / 2
    if not (0 <= u < cfg.width and 0 <= v < cfg.height):
        return
    depth = np.zeros((cfg.height, cfg.width), np.float32)
    depth[int(v), int(u)] = cam_point[2]
    m = OccupancyMap(MapConfig().for_camera(cfg))
    m.integrate_depth(depth, position, rot, cfg)
    assert not (m.states()[0] == OCCUPIED).any()


def test_noiseless_cameras_keep_octomap_semantics():
    config = MapConfig().for_camera(CameraConfig(width=64, height=64))
    assert config == MapConfig() and not config.handles_noise
    assert config.sensor_model() == (0.85, 0.4, 0.5)
    assert MapConfig().for_camera(D435).sensor_model() == (0.7, 0.4, 0.75)
    assert math.isclose(MapConfig().for_camera(D435).depth_noise_quadratic, 0.01)


# ------------------------------------------------------------------ end to end
@pytest.mark.slow
@pytest.mark.parametrize("preset", ["d435", "short"])
def test_exploration_with_a_noisy_camera_reaches_90_percent(preset):
    from scenesense_explore.runners import EpisodeConfig, LatencyModel, LoopConfig, run_episode

    config = EpisodeConfig(
        method="optimistic",
        camera=camera_preset(preset),
        loop=LoopConfig(kind="receding_horizon"),
        latency=LatencyModel("zero"),
        time_limit_s=300,
        coverage_target=0.9,
    )
    result = run_episode(9, config)
    assert result.metrics["coverage_final"] >= 0.9, result.end_reason
