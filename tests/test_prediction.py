"""The predicted layer, its sources and worker, the soft objective, and the prediction-aware
planner."""

import dataclasses
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scenesense_explore.mapping import OCCUPIED, UNKNOWN, OccupancyMap, PredictedLayer
from scenesense_explore.planners import OmplConfig, make_method, plan_path, seed_ompl
from scenesense_explore.planners.ompl_planner import SoftCost
from scenesense_explore.planners.predictive import PredictiveExplorer
from scenesense_explore.runners import EpisodeConfig, EpisodeRunner, LatencyModel, LoopConfig
from scenesense_explore.runners.latency import LatencyModel as Latency
from scenesense_explore.runners.prediction import (
    WINDOW_SHAPE,
    HeuristicSource,
    OracleMapSource,
    OracleSource,
    PredictionConfig,
    PredictionWorker,
    window_keys,
)


def wall_map() -> OccupancyMap:
    """A map that has seen a floor and the start of a wall along x at y = 1 m."""
    occ = OccupancyMap()
    floor = np.array([[x, y, -0.05] for x in np.arange(-1.0, 1.0, 0.1) for y in (0.0, 0.5)])
    wall = np.array([[x, 1.05, z] for x in np.arange(-1.0, 0.0, 0.1) for z in (0.3, 0.6, 0.9)])
    occ.integrate_points(np.array([0.0, 0.0, 0.5]), np.vstack([floor, wall]))
    return occ


def test_the_layer_fuses_only_unknown_voxels_and_forgets_what_is_observed():
    occ = wall_map()
    layer = PredictedLayer()
    key = occ.crop_first_key(np.zeros(2), WINDOW_SHAPE)
    observed = occ.crop_keys(key, WINDOW_SHAPE) != UNKNOWN
    assert observed.any()
    fused = layer.fuse(np.full(WINDOW_SHAPE, 0.8, np.float32), key, occ)
    assert fused == int((~observed).sum()) == len(layer)
    window = layer.window(key, WINDOW_SHAPE)
    assert np.isnan(window[observed]).all() and np.allclose(window[~observed], 0.8)
    # newest weighted more: a second vote of 0 moves the mean half way
    layer.fuse(np.zeros(WINDOW_SHAPE, np.float32), key, occ)
    assert np.allclose(layer.window(key, WINDOW_SHAPE)[~observed], 0.4)
    # the map observes more: those voxels leave the layer at once
    occ.integrate_points(np.array([0.0, 0.0, 0.5]), np.array([[1.5, 0.0, 0.5]]))
    gone = layer.forget_observed(occ)
    assert gone > 0
    now_observed = occ.crop_keys(key, WINDOW_SHAPE) != UNKNOWN
    assert np.isnan(layer.window(key, WINDOW_SHAPE)[now_observed]).all()
    with pytest.raises(ValueError, match="probabilities"):
        layer.fuse(np.full(WINDOW_SHAPE, np.nan, np.float32), key, occ)


@given(
    votes=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6),
    shift=st.tuples(st.integers(-30, 30), st.integers(-30, 30)),
)
def test_the_layer_never_holds_an_observed_voxel(votes, shift):
    occ = wall_map()
    layer = PredictedLayer(newest_weight=0.3)
    for n, vote in enumerate(votes):
        key = occ.crop_first_key(np.array(shift) * 0.1 * n, WINDOW_SHAPE)
        layer.fuse(np.full(WINDOW_SHAPE, vote, np.float32), key, occ)
        occ.integrate_points(np.array([0.0, 0.0, 0.5]), np.array([[0.3 * n, 0.2 * n, 0.4]]))
        layer.forget_observed(occ)
        held = np.isfinite(layer.probability)
        observed = occ.crop_keys(layer.lo, layer.shape) != UNKNOWN
        assert not (held & observed).any()
        assert np.all((layer.probability[held] >= 0) & (layer.probability[held] <= 1))


def test_the_costmap_is_the_band_maximum_per_column():
    occ = OccupancyMap()
    layer = PredictedLayer()
    vote = np.zeros(WINDOW_SHAPE, np.float32)
    vote[5, 7, 4] = 0.9  # 0.3-0.4 m above the floor slab (layer 0 is -0.1..0)
    vote[6, 7, 20] = 0.9  # 1.9 m: above the robot
    key = np.array([0, 0, -1])
    layer.fuse(vote, key, occ)
    cm = layer.costmap(0.05, 1.0)
    assert cm.at(np.array([[0.55, 0.75]]))[0] == pytest.approx(0.9)
    assert cm.at(np.array([[0.65, 0.75]]))[0] == pytest.approx(0.0)
    assert np.isnan(cm.at(np.array([[50.0, 50.0]]))[0])


def test_soft_cost_is_zero_where_the_vote_is_zero_and_grows_with_it():
    costs = []
    for vote in (0.0, 0.25, 0.5, 1.0):
        grid = np.zeros((20, 20))
        grid[8:12, :] = 2.0 * vote
        costs.append(SoftCost(grid, np.zeros(2), 0.1).segment(0.05, 0.05, 1.95, 0.05))
    assert costs[0] == pytest.approx(1.9)  # length only
    assert np.all(np.diff(costs) > 0)
    # a thin soft wall is not dodged between two samples
    wall = np.zeros((20, 20))
    wall[10, :] = 100.0
    assert SoftCost(wall, np.zeros(2), 0.1).segment(0.0, 0.5, 2.0, 0.5) > 10.0


def test_a_soft_path_avoids_a_high_vote_region_that_a_shortest_path_crosses():
    seed_ompl(0)
    grid = np.zeros((100, 100))
    grid[45:55, 5:95] = 20.0  # a predicted wall across the direct route, open at both ends
    soft = SoftCost(grid, np.zeros(2), 0.1)
    bounds = np.array([[0.0, 0.0], [10.0, 10.0]])
    start, goal = np.array([1.0, 5.0]), np.array([9.0, 5.0])
    cfg = OmplConfig(planner="BITstar", iterations=2000)
    shortest = plan_path(lambda x, y: True, start, goal, bounds, cfg)
    assert soft.path(shortest) > 20.0  # straight through
    # the best of three runs: a single run sometimes ends on a costlier route (OMPL's stream
    # is seeded once per process, so which one depends on the tests run before)
    avoiding = [plan_path(lambda x, y: True, start, goal, bounds, cfg, soft) for _ in range(3)]
    assert min(soft.path(p) for p in avoiding) < 15.0  # round the end of the wall
    with pytest.raises(ValueError, match="ignores cost"):
        plan_path(lambda x, y: True, start, goal, bounds, OmplConfig(), soft)


def test_heuristic_continues_the_floor_and_walls():
    occ = wall_map()
    source = HeuristicSource()
    votes = source.predict_windows(occ, np.zeros((1, 2)), seed=0)
    key = votes.first_key[0]
    state = occ.crop_keys(key, WINDOW_SHAPE)
    vote = votes.vote[0]
    assert np.all(vote[:, :, 0][state[:, :, 0] == UNKNOWN] == 1.0)  # the floor continues
    wall_col = occ.keys_of(np.array([[-0.55, 1.05, 0.6]]))[0] - key
    assert vote[wall_col[0], wall_col[1], 15] == 1.0  # the wall continues upward
    beyond = occ.keys_of(np.array([[0.45, 1.05, 0.6]]))[0] - key
    assert vote[beyond[0], beyond[1], 5] == 1.0  # ... and along its line
    assert vote[beyond[0], beyond[1] - 5, 5] == 0.0  # open space stays free
    assert np.all(vote[state == OCCUPIED] == 1.0)


def test_the_worker_delays_predictions_by_their_latency(house0):
    from scenesense_explore.env import SceneSenseExploreEnv

    env = SceneSenseExploreEnv(house=house0, observations=("pose",))
    env.reset(seed=0)
    layer = PredictedLayer()
    cfg = PredictionConfig(source="oracle", period_s=1.0, min_new_voxels=1)
    worker = PredictionWorker(OracleSource(house0.ground_truth), cfg, layer, Latency("fixed", 0.5))
    centers = [env.robot.pose[:2]]
    worker.step(env.map, 0.0, centers)
    assert worker.busy and len(layer) == 0
    worker.step(env.map, 0.4, centers)
    assert len(layer) == 0
    worker.step(env.map, 0.5, centers)
    assert not worker.busy or worker.in_flight.ready_s > 0.5
    assert len(layer) > 0
    key = window_keys(env.map, np.array(centers))[0]
    truth = house0.ground_truth.crop_keys(key, WINDOW_SHAPE)
    held = np.isfinite(layer.window(key, WINDOW_SHAPE))
    assert np.array_equal(layer.window(key, WINDOW_SHAPE)[held] > 0.5, truth[held])


def test_prediction_methods_use_the_predictive_planner():
    planner = make_method("oracle")
    assert isinstance(planner, PredictiveExplorer)
    assert planner.config.ompl.planner == "BITstar"
    cfg = EpisodeConfig(method="scenesense-vote")
    # K is the checkpoint's unless a sweep names it
    assert cfg.prediction_config().k is None and cfg.prediction_config().source == "scenesense"
    assert EpisodeConfig(method="scenesense-vote", prediction={"k": 8}).prediction_config().k == 8
    with pytest.raises(ValueError, match="k and windows"):
        EpisodeConfig(method="scenesense-vote", prediction={"k": 0})
    assert EpisodeConfig(method="conservative").prediction_config() is None
    with pytest.raises(ValueError, match="unknown prediction settings"):
        EpisodeConfig(method="oracle", prediction={"samples": 3})
    with pytest.raises(ValueError, match="optimising"):
        make_method("oracle", settings={"ompl": {"planner": "RRTConnect"}})


@pytest.mark.slow
@pytest.mark.parametrize(
    ("method", "loop"),
    [
        ("oracle", "stop_and_plan"),
        ("oracle", "receding_horizon"),
        ("oracle-map", "receding_horizon"),
    ],
)
def test_an_oracle_episode_keeps_observed_space_out_of_the_layer(house0, method, loop):
    checked = []

    def check(env):
        layer = runner.layer
        held = np.isfinite(layer.probability)
        if held.any():
            observed = env.map.crop_keys(layer.lo, layer.shape) != UNKNOWN
            checked.append(int((held & observed).sum()))

    cfg = EpisodeConfig(
        method=method,
        loop=LoopConfig(kind=loop),
        latency=LatencyModel("fixed", 0.05),
        time_limit_s=25.0,
    )
    runner = EpisodeRunner(house0, cfg, make_method(method), on_step=check)
    m = runner.run().metrics
    assert checked and max(checked) == 0
    assert m["predictions"] > 0 and m["predicted_voxels_final"] > 0
    assert m["prediction"]["source"] == method and m["collisions"] == 0


def test_the_whole_house_oracle_fills_the_layer_once_with_the_truth(house0):
    occ = wall_map()
    source = OracleMapSource(house0.ground_truth)
    first = source.predict_windows(occ, np.zeros((1, 2)), seed=0)
    assert first.vote.shape == (1, *house0.ground_truth.shape)
    layer = PredictedLayer()
    layer.fuse(first.vote[0], first.first_key[0], occ)
    gt = house0.ground_truth
    inside = gt.centers(0)[5], gt.centers(1)[7], gt.centers(2)[3]
    key = occ.keys_of(np.array(inside))
    expected = float(gt.crop_keys(key, (1, 1, 1)).item())
    assert layer.window(key, (1, 1, 1)).item() == expected
    again = source.predict_windows(occ, np.zeros((1, 2)), seed=1)
    assert again.vote.shape[0] == 0 and again.first_key.shape == (0, 3)


@pytest.mark.parametrize("source", ["scenesense", "heuristic"])
def test_the_prediction_observation_env_passes_check_env_and_is_deterministic(source):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from scenesense_explore.sensors import CameraConfig

    def make():
        return gym.make(
            "SceneSensePredictExplore-v0",
            house=0,
            camera=CameraConfig(width=32, height=32),
            source=source,
            period_s=0.5,
        )

    from scenesense_explore.runners.observation import make_predict_env

    wrapped = make_predict_env(
        source=source, period_s=0.5, house=0, camera=CameraConfig(width=32, height=32)
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*different from the unwrapped")
        check_env(wrapped, skip_render_check=True)  # the wrapper itself, not the base env
    traces = []
    for _ in range(2):
        env = make()
        obs, _ = env.reset(seed=3)
        env.action_space.seed(3)
        trace = [obs["predicted"]]
        for _ in range(12):
            obs, *_ = env.step(env.action_space.sample())
            trace.append(obs["predicted"])
        traces.append(np.stack(trace))
        assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(*traces)
    assert (traces[0] != 0.5).any() and np.all((traces[0] >= 0) & (traces[0] <= 1))


@pytest.mark.slow
def test_explore_cli_runs_a_prediction_method_and_pictures_sit_side_by_side(tmp_path):
    import json
    import subprocess
    import sys

    from scenesense_explore.runners.report import side_by_side

    out = tmp_path / "oracle"
    cmd = [sys.executable, "-m", "scenesense_explore.cli", "explore", "--house", "9"]
    cmd += ["--method", "oracle", "--latency", "fixed", "--time-limit", "15", "--quiet"]
    subprocess.run([*cmd, "--out", str(out)], check=True, capture_output=True, timeout=300)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["prediction"]["source"] == "oracle" and metrics["predictions"] > 0
    assert "prediction_ms_median" in json.loads((out / "timing.json").read_text())
    picture = side_by_side([out / "run.png"] * 2, ["a", "b"], tmp_path / "both.png")
    assert picture.stat().st_size > 0


def _episode_bytes(tmp_path, names, method, latency):
    """metrics.json and trajectory.csv of the same episode run in fresh interpreters side by
    side (OMPL takes its seed once per process), one per name."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "scenesense_explore.cli", "explore", "--house", "9"]
    cmd += ["--method", method, "--latency", latency, "--time-limit", "8", "--quiet"]
    runs = [
        subprocess.Popen([*cmd, "--out", str(tmp_path / n)], stderr=subprocess.PIPE) for n in names
    ]
    for run in runs:
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err.decode()[-2000:]
    files = ("metrics.json", "trajectory.csv")
    return [tuple((tmp_path / n / f).read_bytes() for f in files) for n in names]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("method", "latency"),
    [  # oracle under fixed latency: tests/test_episode_golden.py
        ("oracle-map", "zero"),
        ("heuristic", "zero"),
        pytest.param("scenesense", "fixed", marks=pytest.mark.slow),
        pytest.param("scenesense-vote", "zero", marks=pytest.mark.slow),
    ],
)
def test_same_seed_gives_the_same_episode_for_every_prediction_method(tmp_path, method, latency):
    a, b = _episode_bytes(tmp_path, ("a", "b"), method, latency)
    assert a == b


@pytest.mark.parametrize(("vote", "past"), [(0.0, True), (0.5, False)])
def test_goals_lie_past_the_frontier_only_where_free_space_is_predicted_with_confidence(vote, past):
    occ = OccupancyMap()  # a floor seen around the robot, nothing else
    floor = [[x, y, -0.05] for x in np.arange(-1.0, 1.0, 0.1) for y in np.arange(-0.5, 0.6, 0.1)]
    occ.integrate_points(np.array([0.0, 0.0, 0.5]), np.array(floor))
    layer = PredictedLayer()
    key = occ.crop_first_key(np.zeros(2), WINDOW_SHAPE)
    layer.fuse(np.full(WINDOW_SHAPE, vote, np.float32), key, occ)
    seed_ompl(0)
    plan = make_method("oracle", settings={"beyond_m": [0.5, 1.0, 1.5]}).plan(
        occ, np.zeros(3), layer
    )
    goal_key = np.floor(np.array([*plan.goal, 0.05]) / occ.voxel_size).astype(int)
    column = occ.crop_keys(goal_key, (1, 1, 10))  # the robot's band, 0.05-1.05 m
    in_unknown = bool((column == UNKNOWN).all())  # a column no ray has crossed
    assert plan.status == "ok" and in_unknown == past
    if past:  # it looks on into the predicted room, away from the frontier
        assert np.hypot(*(plan.face - plan.goal)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="beyond_m"):
        make_method("oracle", settings={"beyond_m": [0.0]})


def _runner_following_a_path_behind(house0):
    """A heuristic-method runner, just reset, following a path 0.7 m ahead (space the first
    scan saw), back, and 2 m behind the robot (space it has not seen) over a window its
    layer predicts free."""
    cfg = EpisodeConfig(method="heuristic", latency=LatencyModel("zero"), time_limit_s=5.0)
    runner = EpisodeRunner(house0, cfg, make_method("heuristic"))
    occ, pose = runner.env.map, runner.env.robot.pose
    ahead = np.array([np.cos(pose[2]), np.sin(pose[2])])
    key = occ.crop_first_key(pose[:2] - ahead, WINDOW_SHAPE)
    runner.layer.fuse(np.zeros(WINDOW_SHAPE, np.float32), key, occ)
    path = pose[:2] + np.outer([0.0, 0.7, 0.0, -2.0], ahead)
    plan = runner.planner.plan(occ, pose, runner.layer)  # the planner takes in the layer
    runner.follow(dataclasses.replace(plan, status="ok", path=path, goal=path[-1]))
    assert runner.path_still_valid() and len(runner.relied_on) > 0
    return runner, pose[:2], ahead


@pytest.mark.parametrize(("where", "wrong"), [(-1.5, 1), (0.95, 0)])
def test_a_replan_counts_as_a_wrong_prediction_only_where_the_path_relied_on_one(
    house0, where, wrong
):
    runner, start, ahead = _runner_following_a_path_behind(house0)
    post = start + where * ahead  # the map sees a post: behind, where the layer said free
    if wrong:
        assert np.hypot(*(runner.relied_on - post).T).min() < 0.1
    else:  # or ahead, in space the first scan saw free, far from where the path relied
        assert np.hypot(*(runner.relied_on - post).T).min() > 0.6
    points = np.array([[post[0], post[1], z] for z in (0.3, 0.5, 0.7)])
    runner.env.map.integrate_points(np.array([*(post + [0.0, 0.5]), 0.5]), points)
    assert not runner.path_still_valid()
    assert runner.wrong_prediction_replans == wrong


def _candidate_utilities(settings: dict, agreement: float | None) -> np.ndarray:
    """The candidate utilities an oracle-method planner gives on the wall map with a layer
    voting 0.4 everywhere unknown, fused with the given sample ``agreement``."""
    occ = wall_map()
    layer = PredictedLayer()
    key = occ.crop_first_key(np.zeros(2), WINDOW_SHAPE)
    vote = np.full(WINDOW_SHAPE, 0.4, np.float32)
    agree = None if agreement is None else np.full(WINDOW_SHAPE, agreement, np.float32)
    layer.fuse(vote, key, occ, agree)
    seed_ompl(0)
    plan = make_method("oracle", settings=settings).plan(occ, np.zeros(3), layer)
    assert plan.candidates
    return np.array([c.utility for c in plan.candidates])


def test_the_agreement_gain_counts_a_split_vote_as_unknown_and_an_agreed_one_as_the_vote():
    default = _candidate_utilities({}, None)
    agreed = _candidate_utilities({"agreement_gain": True}, 1.0)
    split = _candidate_utilities({"agreement_gain": True}, 0.0)
    np.testing.assert_allclose(agreed, default, rtol=1e-6)
    # a split vote gains 1 per predicted voxel instead of 0.6 (unpredicted ones count 1 in both)
    assert 1.1 * default.sum() < split.sum() < default.sum() / 0.6


def test_the_layer_window_gives_agreement_only_where_something_is_predicted():
    occ = wall_map()
    layer = PredictedLayer()
    key = occ.crop_first_key(np.zeros(2), WINDOW_SHAPE)
    layer.fuse(np.full(WINDOW_SHAPE, 0.9, np.float32), key, occ)
    prob = layer.window(key, WINDOW_SHAPE)
    agree = layer.window(key, WINDOW_SHAPE, agreement=True)
    assert np.array_equal(np.isnan(prob), np.isnan(agree))
    assert np.allclose(agree[np.isfinite(agree)], 0.8)  # |2 p - 1|


def test_a_frontier_onto_a_small_predicted_pocket_ranks_lower():
    from scenesense_explore.planners.frontiers import Frontier
    from scenesense_explore.planners.predictive import pocket_factors

    open_columns = np.zeros((40, 40), bool)
    open_columns[:, 20:] = True  # a large unobserved region
    open_columns[5:8, 5:8] = True  # a closed pocket of 3 x 3 columns (0.09 m²)
    big = Frontier(np.array([[10, 19], [11, 19]]), np.zeros(2))
    pocket = Frontier(np.array([[6, 4]]), np.zeros(2))
    assert pocket_factors([big, pocket], open_columns, 0.1, 1.0) == pytest.approx([1.0, 0.09])
    # wired into the planner: a huge pocket area scales every utility down
    default = _candidate_utilities({}, None)
    scaled = _candidate_utilities({"dead_end_m2": 1e6}, None)
    assert len(scaled) == len(default) and scaled.sum() < 1e-3 * default.sum()
    with pytest.raises(ValueError, match="dead_end_m2"):
        make_method("oracle", settings={"dead_end_m2": -1.0})


@pytest.mark.slow
def test_a_sweep_worker_shares_one_warmed_predictor_per_checkpoint_version(tiny_checkpoint):
    import torch

    from scenesense_explore.predictor import FrozenDenoiser
    from scenesense_explore.predictor.checkpoint import update_metadata
    from scenesense_explore.runners.prediction import DiffusionSource, shared_predictor

    torch.set_num_threads(1)
    ckpt = str(tiny_checkpoint("bfloat16"))
    first = DiffusionSource(2, None, ckpt, windows=3)
    frozen = first.predictor.denoiser()
    # warmed up: a graph for each batch of 1, 2 and 3 windows x 2 samples, built before use
    assert isinstance(frozen, FrozenDenoiser) and frozen.graphs == 3
    assert DiffusionSource(2, None, ckpt, windows=3).predictor is first.predictor
    occ = wall_map()
    centers = np.array([[0.0, 0.0], [0.5, 0.5]])
    votes = first.predict_windows(occ, centers, seed=5)
    assert frozen.graphs == 3  # nothing more to build inside a timed call
    # a new description is the same version; another calibration is another, loaded anew
    update_metadata(ckpt, note="rewritten")
    assert shared_predictor(ckpt, windows=3, k=2) is first.predictor
    identity = {"votes": [0.0, 0.5, 1.0], "probability": [0.0, 0.5, 1.0]}
    update_metadata(ckpt, vote_calibration=identity)
    again = shared_predictor(ckpt, windows=3, k=2)
    assert again is not first.predictor  # the same seed and weights: the same votes
    assert shared_predictor(ckpt, windows=1, k=2) is again  # one load per version
    np.testing.assert_array_equal(
        DiffusionSource(2, None, ckpt, windows=3).predict_windows(occ, centers, seed=5).vote,
        votes.vote,
    )
