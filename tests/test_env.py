import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import scenesense_explore  # noqa: F401  (registers the env)
from scenesense_explore.env import ACTION_TYPES, SceneSenseExploreEnv, boxes_from_voxels
from scenesense_explore.houses import export_mesh, generate_house, voxelize_boxes
from scenesense_explore.houses.geometry import boxes_overlap
from scenesense_explore.mapping import MapConfig
from scenesense_explore.sensors import CameraConfig

SMALL = CameraConfig(width=32, height=32)


def make(action_type="velocity", **kw):
    kw.setdefault("camera", SMALL)
    return SceneSenseExploreEnv(house=kw.pop("house", 0), action_type=action_type, **kw)


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_check_env_passes(action_type):
    # made through the registry, so that check_env also tries the other render modes
    env = gym.make(
        "SceneSenseExplore-v0",
        house=0,
        camera=SMALL,
        action_type=action_type,
        render_mode="rgb_array",
    ).unwrapped
    check_env(env, skip_render_check=False)


def test_registered_under_both_names():
    for name in ("SceneSenseExplore-v0", "scenesense_explore:SceneSenseExplore-v0"):
        env = gym.make(name, house=0, camera=SMALL)
        assert env.spec.max_episode_steps == 2000
        obs, info = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        env.close()


def rollout(env, seed, steps=25):
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [obs, info["coverage"]]
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(env.action_space.sample())
        trace += [obs, reward, info["coverage"], info["collisions"], info["pose"]]
        if term or trunc:
            break
    return trace


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, dict):
            for k in x:
                np.testing.assert_array_equal(x[k], y[k])
        else:
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_same_seed_same_episode(action_type):
    kw = {"house": None, "split": "train", "house_pool": 4, "random_start": True}
    noisy = CameraConfig(width=32, height=32, depth_noise=0.01, dropout=0.05)
    a = rollout(make(action_type, camera=noisy, **kw), seed=11)
    b = rollout(make(action_type, camera=noisy, **kw), seed=11)
    assert_same(a, b)


def test_different_seeds_draw_different_houses():
    env = make(house=None, split="train", house_pool=16)
    houses = {env.reset(seed=s)[1]["house"] for s in range(6)}
    assert len(houses) > 1


def test_observations_and_reward():
    env = make()
    obs, info = env.reset(seed=0)
    assert obs["rgb"].shape == (32, 32, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].dtype == np.float32 and obs["local_map"].shape == (40, 40, 23)
    assert set(np.unique(obs["local_map"])) <= {-1, 0, 1}
    assert info["new_volume_m3"] > 0 and 0 < info["coverage"] < 1
    total = info["new_volume_m3"]
    for _ in range(10):
        obs, reward, *_, info = env.step(np.array([0.0, 1.0], np.float32))
        total += info["new_volume_m3"]
        assert reward == pytest.approx(info["new_volume_m3"] - 0.0)
    assert info["sim_time_s"] == pytest.approx(1.0)
    assert total > 0


def test_subset_of_observations():
    env = gym.make(
        "SceneSenseExplore-v0", house=0, camera=SMALL, observations=("pose", "local_map")
    ).unwrapped
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"pose", "local_map"}
    check_env(env)
    with pytest.raises(ValueError, match="subset"):
        make(observations=("lidar",))


def test_collision_counted_when_driving_into_a_wall():
    house = generate_house(0)
    x, y, _ = house.start_pose
    env = make(house=house)
    env.reset(seed=0, options={"start_pose": [x, y, 0.0]})
    walls = [b for b in house.boxes if b.kind == "wall"]
    info, reward = None, 0.0
    for _ in range(80):
        *_, reward, term, trunc, info = env.step(np.array([1.0, 0.0], np.float32))
    assert info["collisions"] >= 1 and info["collision_time_s"] > 0.5
    assert reward < 0, "pressing against a wall costs reward"
    # each contact's onset speed: the first at cruise into the wall, later ones pressing
    speeds = info["impact_speeds"]
    assert len(speeds) == info["collisions"] and 0.5 < speeds[0] <= 1.0 + 1e-6
    px, py, _ = info["pose"]
    # the robot never passes through: its centre stays a radius away from every wall box
    for b in walls:
        dx = max(b.lo[0] - px, 0, px - b.hi[0])
        dy = max(b.lo[1] - py, 0, py - b.hi[1])
        assert np.hypot(dx, dy) > 0.2 - 0.02


def test_no_collision_when_turning_in_free_space():
    env = make()
    env.reset(seed=0)
    for _ in range(40):
        *_, info = env.step(np.array([0.0, 1.0], np.float32))
    assert info["collisions"] == 0 and info["collision_time_s"] == 0
    assert info["impact_speeds"] == ()


def test_discrete_actions_move_as_documented():
    env = make("discrete")
    env.reset(seed=0)
    x0, y0, yaw0 = env.unwrapped.robot.pose

    def turned():
        return np.degrees((info["pose"][2] - yaw0 + np.pi) % (2 * np.pi) - np.pi)

    *_, info = env.step(1)
    assert turned() == pytest.approx(30, abs=2)
    *_, info = env.step(2)
    *_, info = env.step(2)
    assert turned() == pytest.approx(-30, abs=2)
    x1, y1, _ = info["pose"]
    *_, info = env.step(0)
    assert np.hypot(info["pose"][0] - x1, info["pose"][1] - y1) == pytest.approx(0.25, abs=0.04)


def test_waypoint_action_reaches_target():
    env = make("waypoint")
    obs, _ = env.reset(seed=0)
    x, y, yaw = obs["pose"]
    *_, info = env.step(np.array([0.0, 0.0], np.float32))
    np.testing.assert_allclose(info["pose"][:2], [x, y], atol=0.05)


@pytest.mark.parametrize(
    "action_type, bad",
    [
        ("velocity", np.array([np.nan, 0.0])),
        ("velocity", np.array([2.0, 0.0])),
        ("velocity", np.array([0.1, 0.2, 0.3])),
        ("discrete", 5),
        ("discrete", 1.5),
        ("waypoint", np.array([np.inf, 0.0])),
    ],
)
def test_bad_actions_raise_clear_errors(action_type, bad):
    env = make(action_type)
    env.reset(seed=0)
    pose = env.robot.pose
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    np.testing.assert_array_equal(env.robot.pose, pose)


def test_step_after_end_or_before_reset_is_an_error():
    env = make(time_limit_s=0.2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    *_, trunc, _ = env.step(np.zeros(2, np.float32))
    assert trunc
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))


def test_coverage_target_terminates():
    env = make(coverage_target=0.02)
    _, info = env.reset(seed=0)
    assert info["coverage"] >= 0.02
    _, _, terminated, _, _ = env.step(np.zeros(2, np.float32))
    assert terminated


def test_render_shows_map_and_robot():
    env = make(render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.5, 0.5], np.float32))
    env.unwrapped.overlays = {"frontiers": np.array([[3.0, 3.0]])}
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3
    colors = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert (255, 255, 255) in colors and (40, 40, 48) in colors and (30, 160, 60) in colors


def test_loaded_mesh_house_uses_merged_voxel_boxes(tmp_path):
    house = generate_house(3)
    path = export_mesh(house.mesh, tmp_path / "house.glb")
    env = SceneSenseExploreEnv(house=str(path), camera=SMALL)
    obs, info = env.reset(seed=0)
    assert info["house"] == "house"
    boxes = boxes_from_voxels(env.house.ground_truth)
    assert env.robot.model.ngeom == len(boxes) + 1
    assert len(boxes) < 0.05 * env.house.ground_truth.occupancy.sum()
    # merged boxes are disjoint and cover exactly the occupied voxels above the floor
    for i, a in enumerate(boxes[:60]):
        assert not any(boxes_overlap(a, b) for b in boxes[i + 1 :])
    gt = env.house.ground_truth
    cover = voxelize_boxes(boxes, gt.voxel_size)
    occ = gt.occupancy.copy()
    occ[:, :, : gt.floor_layer + 1] = False
    occ[:, :, int(np.ceil((2.5 - gt.origin[2]) / gt.voxel_size)) :] = False  # no ceiling
    idx = np.argwhere(cover.occupancy) + np.round((cover.origin - gt.origin) / 0.1).astype(int)
    assert {tuple(i) for i in idx} == {tuple(i) for i in np.argwhere(occ)}


def test_broken_house_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "broken.obj"
    bad.write_text("this is not a mesh\n")
    env = SceneSenseExploreEnv(house=str(bad), camera=SMALL)
    with pytest.raises(ValueError, match=r"broken\.obj"):
        env.reset(seed=0)


@pytest.mark.parametrize("vector", ["sync", "async"])
def test_vector_envs(vector):
    fns = [lambda i=i: make(house=i) for i in range(2)]
    cls = gym.vector.SyncVectorEnv if vector == "sync" else gym.vector.AsyncVectorEnv
    venv = cls(fns)
    try:
        obs, info = venv.reset(seed=3)
        assert obs["local_map"].shape == (2, 40, 40, 23)
        for _ in range(5):
            obs, reward, term, trunc, info = venv.step(venv.action_space.sample())
        assert reward.shape == (2,) and np.all(info["coverage"] > 0)
    finally:
        venv.close()


@pytest.mark.slow
def test_ppo_example_smoke():
    pytest.importorskip("stable_baselines3")
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "experiments" / "train_ppo.py"
    spec = importlib.util.spec_from_file_location("train_ppo", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    result = module.train(steps=256, envs=1, seed=0)
    assert result["steps"] >= 256


@pytest.mark.parametrize("action_type", ACTION_TYPES)
def test_simulated_time_is_the_time_physics_ran(action_type):
    env = make(action_type)
    env.reset(seed=0)
    for _ in range(4):
        *_, info = env.step(env.action_space.sample())
    assert info["sim_time_s"] == pytest.approx(env.robot.data.time)
    assert info["sim_time_s"] > 0


def test_map_voxel_size_must_match_the_ground_truth():
    env = make(map_config=MapConfig(voxel_size=0.05))
    with pytest.raises(ValueError, match="voxel_size"):
        env.reset(seed=0)
