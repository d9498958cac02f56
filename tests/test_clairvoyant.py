"""The clairvoyant reference: views that cover the house, a tour through them, one route."""

import json

import numpy as np
import pytest

from scenesense_explore.houses import HouseConfig, generate_house
from scenesense_explore.mapping import OccupancyMap, PredictedLayer
from scenesense_explore.metrics import CoverageTracker
from scenesense_explore.planners import METHODS, ClairvoyantPlanner, make_method
from scenesense_explore.planners.clairvoyant import _nearest_neighbour, open_tour, tour_length
from scenesense_explore.robots import DEFAULT_ROBOT
from scenesense_explore.sensors import CameraConfig, RGBDCamera

SMALL = HouseConfig(floor_area=(40.0, 45.0))


@pytest.fixture(scope="module")
def small_house():
    return generate_house(0, SMALL)


def oracle_map_layer(house, occ_map):
    """The layer the ``oracle-map`` source fills: the whole ground truth."""
    gt = house.ground_truth
    layer = PredictedLayer(gt.voxel_size)
    layer.fuse(gt.occupancy.astype(np.float32), np.round(gt.origin / gt.voxel_size), occ_map)
    return layer


def planned(house):
    occ_map = OccupancyMap()
    planner = make_method("clairvoyant", robot=DEFAULT_ROBOT)
    plan = planner.plan(occ_map, np.array(house.start_pose), oracle_map_layer(house, occ_map))
    return planner, plan


def test_the_planned_views_cover_the_target_share_of_the_ground_truth(small_house):
    planner, plan = planned(small_house)
    assert plan.status == "ok" and plan.look_on_arrival
    gt = small_house.ground_truth
    camera = RGBDCamera(small_house.mesh, CameraConfig(width=128, height=128))
    coverage = CoverageTracker(gt, robot_radius=DEFAULT_ROBOT.radius, robot_height=1.0)
    coverage.reset(start_xy=np.array(small_house.start_pose[:2]))
    occ_map = OccupancyMap()
    for view in planner.planned:
        x, y, yaw = planner.views.poses[view]
        coverage.update(occ_map.integrate(camera.render(x, y, yaw)).new_keys)
    # the real camera at the views sees at least the share the cover was planned for
    assert coverage.fraction >= planner.config.target_share
    # the sampled voxels are the coverage's observable space, and views stand on free floor
    keys = planner.truth.sample_keys - coverage.key_lo
    assert coverage.observable[keys[:, 0], keys[:, 1], keys[:, 2]].all()
    poses = planner.views.poses[planner.planned]
    assert all(planner.on_grid(xy[None]) for xy in poses[:, :2])


def test_the_tour_is_no_longer_than_nearest_neighbour():
    rng = np.random.default_rng(3)
    for _ in range(20):
        points = rng.uniform(0, 10, (int(rng.integers(3, 25)), 2))
        dist = np.hypot(*(points[:, None] - points[None]).transpose(2, 0, 1))
        order = open_tour(dist)
        assert order[0] == 0 and sorted(order) == list(range(len(points)))
        assert tour_length(order, dist) <= tour_length(_nearest_neighbour(dist), dist) + 1e-9


def test_the_plan_is_deterministic_and_its_path_is_clear(small_house):
    (a, plan_a), (b, plan_b) = planned(small_house), planned(small_house)
    assert a.planned == b.planned
    np.testing.assert_array_equal(plan_a.path, plan_b.path)
    assert a.still_valid(OccupancyMap(), np.array(small_house.start_pose), plan_a)
    # the goal is a planned view, and facing it completes that view
    assert plan_a.detail in a.planned
    a.arrived(plan_a, OccupancyMap())
    assert plan_a.detail not in a.planned


def test_without_the_ground_truth_there_is_nothing_to_plan():
    planner = ClairvoyantPlanner()
    assert planner.plan(OccupancyMap(), np.zeros(3), PredictedLayer()).status == "no_path"
    with pytest.raises(ValueError, match="unknown ClairvoyantPlanner settings"):
        ClairvoyantPlanner.from_settings(goal_rule="tour")
    assert METHODS["clairvoyant"].prediction == {"source": "oracle-map"}


@pytest.mark.slow
def test_the_cli_covers_a_small_house_to_90_percent(tmp_path):
    from scenesense_explore.cli import main

    args = ["explore", "--house", "0", "--method", "clairvoyant", "--out", str(tmp_path)]
    args += ["--loop", "receding_horizon", "--latency", "fixed", "--time-limit", "120"]
    args += ["--coverage-target", "0.9", "--resolution", "64", "--quiet"]
    assert main(args) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["coverage_final"] >= 0.9 and metrics["time_to_90_s"] is not None
