"""Large worlds: the apartment and office generator settings, their specs everywhere a house
goes (make_house, the CLI, sweeps, gym), and their floor plans written and reloaded."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from scenesense_explore.cli import build_parser, house_spec, main
from scenesense_explore.houses import (
    GENERATORS,
    Box,
    FloorPlanConfig,
    boxes_to_mesh,
    generate_house,
    house_from_floorplan,
    make_house,
    seeds_for,
    split_of,
    voxelize_boxes,
    voxelize_mesh,
)
from scenesense_explore.houses.buildings import APARTMENT, OFFICE, BuildingConfig, plan_building
from scenesense_explore.houses.floorplan import write_floorplan
from scenesense_explore.houses.procedural import connectivity_report
from scenesense_explore.runners.sweep import SweepConfig, SweepConfigError

LARGE = ("apartment", "office")
SEEDS = (0, 3, 8, 9, 17, 42)


@pytest.fixture(scope="module")
def houses():
    """A sample of seeds of both settings, built once."""
    return {(g, s): generate_house(s, GENERATORS[g]) for g in LARGE for s in SEEDS}


def _rooms(house):
    return [r for r in house.rooms if r.kind != "corridor"]


def _reachable_cells(gt, radius: float = 0.25) -> int:
    nav = gt.navigable(radius, 1.0)
    labels, count = ndimage.label(nav)
    return int(np.bincount(labels.ravel())[1:].max()) if count else 0


# ---------------------------------------------------------------------- the worlds
@pytest.mark.parametrize("generator", LARGE)
def test_floor_area_rooms_and_walls_lie_in_the_setting_ranges(houses, generator):
    cfg = GENERATORS[generator]
    for seed in SEEDS:
        house = houses[(generator, seed)]
        assert cfg.floor_area[0] <= house.floor_area <= cfg.floor_area[1]
        assert cfg.rooms[0] <= len(_rooms(house)) <= cfg.rooms[1]
        assert house.name == f"{generator}-{seed}" and house.seed == seed
        walls = [b for b in house.boxes if b.kind == "wall"]
        thickness = {round(float(min(b.size[:2])), 3) for b in walls}
        assert min(thickness) in cfg.wall_thickness  # thin partitions
        assert max(thickness) in cfg.exterior_thickness  # thick outer walls
    areas = [houses[(generator, s)].floor_area for s in SEEDS]
    assert max(areas) - min(areas) > 0.25 * (cfg.floor_area[1] - cfg.floor_area[0])


def test_offices_have_long_corridors_open_areas_dead_ends_and_loops(houses):
    for seed in SEEDS:
        house = houses[("office", seed)]
        corridors = [r for r in house.rooms if r.kind == "corridor"]
        longest = max(max(r.rect[2] - r.rect[0], r.rect[3] - r.rect[1]) for r in corridors)
        assert longest >= 15.0
        kinds = [r.kind for r in house.rooms]
        assert {"office", "meeting", "restroom", "kitchen"} <= set(kinds)
        furniture = [b for b in house.boxes if b.kind not in ("wall", "floor", "ceiling")]
        assert len(furniture) / house.floor_area > 0.4  # boxes per m²: office density
        assert {"chair", "table", "shelf", "cabinet"} <= {b.kind for b in furniture}
        assert _loops(house) >= 1
    layouts = [plan_building(np.random.default_rng(s), OFFICE, 0.1, 0.25) for s in SEEDS]
    assert all(sum(len(p) == 1 for p in lay.portals.values()) >= 5 for lay in layouts)
    assert sum(any(r.kind == "open" for r in lay.rooms) for lay in layouts) >= len(SEEDS) - 1


def _loops(house) -> int:
    """Holes in the robot's reachable area of the empty shell: each is a loop around it."""
    shell = [b for b in house.boxes if b.kind in ("wall", "floor")]
    gt = voxelize_boxes(shell, 0.1)
    nav = gt.navigable(0.25, 1.0)
    labels, _ = ndimage.label(nav)
    reach = labels == int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
    blocked, count = ndimage.label(~reach)
    border = set(np.unique(np.r_[blocked[0], blocked[-1], blocked[:, 0], blocked[:, -1]]))
    return len(set(range(1, count + 1)) - border)


@pytest.mark.parametrize("generator", LARGE)
def test_every_room_is_reachable_by_the_025_m_robot_and_the_building_is_closed(houses, generator):
    cfg = GENERATORS[generator]
    assert cfg.robot_radius == 0.25
    for seed in SEEDS:
        house = houses[(generator, seed)]
        ok, _nav, reach = connectivity_report(house.ground_truth, house.rooms, cfg)
        assert ok, (generator, seed)
        i, j, _ = house.ground_truth.index_of(np.r_[house.start_pose[:2], 0.5])
        assert reach[i, j]
        # nothing reachable lies outside the outer walls
        assert not (
            reach[:3].any() or reach[-3:].any() or reach[:, :3].any() or reach[:, -3:].any()
        )


@pytest.mark.parametrize("generator", LARGE)
def test_ground_truth_is_exact(houses, generator):
    house = houses[(generator, 9)]
    exact = voxelize_boxes(house.boxes, 0.1)
    np.testing.assert_array_equal(house.ground_truth.occupancy, exact.occupancy)
    lo = np.array([b.lo for b in house.boxes])
    hi = np.array([b.hi for b in house.boxes])
    overlap = np.minimum(hi[:, None], hi[None]) - np.maximum(lo[:, None], lo[None])
    pairs = np.all(overlap > 1e-9, axis=2)
    np.fill_diagonal(pairs, False)
    assert not pairs.any(), "boxes must not overlap"
    # the mesh voxelises to the same occupancy (checked on a 10 m window: whole floors of
    # this size take the mesh voxeliser tens of seconds)
    x0, y0 = house.start_pose[0] - 5.0, house.start_pose[1] - 5.0
    window = [
        Box(
            (max(b.lo[0], x0), max(b.lo[1], y0), b.lo[2]),
            (min(b.hi[0], x0 + 10), min(b.hi[1], y0 + 10), b.hi[2]),
            b.color,
            b.kind,
        )
        for b in house.boxes
        if b.lo[0] < x0 + 10 and b.hi[0] > x0 and b.lo[1] < y0 + 10 and b.hi[1] > y0
    ]
    assert sum(b.kind not in ("wall", "floor", "ceiling") for b in window) > 10
    from_mesh = voxelize_mesh(boxes_to_mesh(window), 0.1)
    boxes_gt = voxelize_boxes(window, 0.1)
    np.testing.assert_allclose(from_mesh.origin, boxes_gt.origin)
    np.testing.assert_array_equal(from_mesh.occupancy, boxes_gt.occupancy)


@pytest.mark.parametrize("generator", LARGE)
def test_same_seed_same_world_and_seeds_split_as_the_houses_do(houses, generator):
    cfg = GENERATORS[generator]
    a, b = houses[(generator, 9)], generate_house(9, cfg)
    assert a.boxes == b.boxes and a.rooms == b.rooms
    np.testing.assert_array_equal(a.ground_truth.occupancy, b.ground_truth.occupancy)
    np.testing.assert_array_equal(a.start_pose, b.start_pose)
    assert houses[(generator, 8)].boxes != a.boxes
    for split in ("train", "val", "test"):
        for seed in seeds_for(split, 2):
            assert split_of(make_house(f"{generator}:{seed}").seed) == split
    assert split_of(9) == "test" and split_of(8) == "val"


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), config=st.sampled_from([APARTMENT, OFFICE]))
def test_every_plan_tiles_its_floor_with_rooms_behind_doors_of_08_to_12_m(seed, config):
    layout = plan_building(np.random.default_rng(seed), config, 0.1, 0.25)
    rooms = layout.rooms
    assert config.floor_area[0] <= sum(r.area for r in rooms) <= config.floor_area[1]
    rects = np.array([r.rect for r in rooms])
    assert (rects[:, 2] > rects[:, 0]).all() and (rects[:, 3] > rects[:, 1]).all()
    inter_x = np.minimum(rects[:, None, 2], rects[None, :, 2]) - np.maximum(
        rects[:, None, 0], rects[None, :, 0]
    )
    inter_y = np.minimum(rects[:, None, 3], rects[None, :, 3]) - np.maximum(
        rects[:, None, 1], rects[None, :, 1]
    )
    both = (inter_x > 1e-6) & (inter_y > 1e-6)
    np.fill_diagonal(both, False)
    assert not both.any(), "rooms must not overlap"
    assert set(layout.portals) == {r.name for r in rooms if r.kind != "corridor"}
    doors = [d for w in layout.walls for d in w.doors]
    assert doors and all(0.8 - 1e-6 <= d1 - d0 <= 1.2 + 1e-6 for d0, d1 in doors)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_furnished_apartments_stay_connected(seed):
    house = generate_house(seed, APARTMENT)
    assert connectivity_report(house.ground_truth, house.rooms, APARTMENT)[0]


def test_building_config_checks_its_ranges():
    for bad in (
        {"door_width": (0.5, 0.9)},  # too narrow for the robot
        {"corridor_width": (0.9, 1.2)},  # no door fits at the corridor's end
        {"suite": 1.5},
        {"bands": (0, 2)},
        {"floor_area": (300.0, 200.0)},
    ):
        with pytest.raises(ValueError):
            BuildingConfig(**{**OFFICE.__dict__, **bad})


# ---------------------------------------------------------------------- floor plans
@pytest.mark.parametrize(
    ("generator", "seed", "pixel"), [("office", 3, 0.05), ("apartment", 9, 0.1)]
)
def test_floor_plan_png_reloads_with_the_same_reachable_floor(
    houses, tmp_path, generator, seed, pixel
):
    house = houses[(generator, seed)]
    path = write_floorplan(house, tmp_path / "plan.png", pixel)
    back = house_from_floorplan(path, FloorPlanConfig(pixel_size_m=pixel))
    before, after = _reachable_cells(house.ground_truth), _reachable_cells(back.ground_truth)
    assert after == pytest.approx(before, rel=0.02)
    walls_only = write_floorplan(house, tmp_path / "walls.png", pixel, walls_only=True)
    bare = house_from_floorplan(walls_only, FloorPlanConfig(pixel_size_m=pixel))
    assert _reachable_cells(bare.ground_truth) > after  # furniture left out: more floor


@pytest.mark.slow
def test_house_command_writes_a_plan_that_loads_back(tmp_path, capsys):
    out = tmp_path / "apt"
    args = ["house", "--seed", "9", "--generator", "apartment", "--write-plan", "--pixel-size"]
    assert main([*args, "0.05", "--out", str(out)]) == 0
    summary = json.loads((out / "house.json").read_text())
    assert summary["name"] == "apartment-9" and summary["split"] == "test"
    plan = summary["files"]["floorplan"]
    back = make_house(plan, pixel_size_m=0.05)
    assert _reachable_cells(back.ground_truth) == pytest.approx(
        _reachable_cells(make_house("apartment:9").ground_truth), rel=0.02
    )


# ---------------------------------------------------------------------- specs everywhere
def test_make_house_takes_generator_specs_and_the_generator_option():
    house = make_house("apartment:19")
    assert house.name == "apartment-19"
    assert make_house(19, generator="apartment").boxes == house.boxes
    assert make_house("19", generator="default").boxes == generate_house(19).boxes
    with pytest.raises(ValueError, match=r"unknown house generator 'castle'.*office"):
        make_house("castle:3")
    with pytest.raises(ValueError, match="unknown house generator"):
        make_house(3, generator="castle")
    with pytest.raises(ValueError, match="integer >= 0"):
        make_house("office:-1")
    with pytest.raises(ValueError, match="names generator"):
        make_house("office:3", generator="apartment")


def test_cli_house_specs_name_a_generator():
    assert house_spec("office:7") == "office:7"
    assert house_spec("12") == 12
    for bad, message in (("castle:7", "unknown house generator"), ("office:x", "integer")):
        with pytest.raises(argparse.ArgumentTypeError, match=message):
            house_spec(bad)
    parser = build_parser()
    args = parser.parse_args(["explore", "--house", "apartment:9", "--out", "x"])
    assert args.house == "apartment:9"
    assert (
        parser.parse_args(["datagen", "--generator", "office", "--out", "x"]).generator == "office"
    )
    with pytest.raises(SystemExit):
        parser.parse_args(["explore", "--house", "castle:9", "--out", "x"])


def test_sweep_houses_table_takes_a_generator():
    data = {
        "houses": {"split": "test", "count": 2, "seeds": [8], "generator": "office"},
        "latency": [{"name": "zero", "kind": "zero"}],
        "methods": [{"name": "conservative"}],
    }
    config = SweepConfig.from_dict(data)
    assert config.houses == ("office:9", "office:19", "office:8")
    assert {j["house"] for j in config.jobs()} == set(config.houses)
    with_paths = {**data, "houses": {"seeds": [9], "paths": ["apartment:29"]}}
    assert SweepConfig.from_dict(with_paths).houses == (9, "apartment:29")
    with pytest.raises(SweepConfigError, match="unknown house generator"):
        SweepConfig.from_dict({**data, "houses": {"seeds": [9], "generator": "castle"}})


@pytest.mark.slow
def test_gym_env_takes_a_generator_spec_or_option():
    import gymnasium as gym

    import scenesense_explore  # noqa: F401  (registers the env)

    env = gym.make("SceneSenseExplore-v0", house="apartment:9")
    env.reset(seed=0)
    assert env.unwrapped.house.name == "apartment-9"
    env.close()
    pool = gym.make(
        "SceneSenseExplore-v0", split="val", house_pool=2, house_options={"generator": "apartment"}
    )
    pool.reset(seed=0)
    assert pool.unwrapped.house.name in ("apartment-8", "apartment-18")
    pool.close()
