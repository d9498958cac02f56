"""Houses from real layouts: floor plans, house-file options on every command, the start
override, and coverage of the space the robot can reach (3-D and 2-D)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

from scenesense_explore.cli import main
from scenesense_explore.houses import (
    FloorPlanConfig,
    HouseLoadError,
    generate_house,
    house_from_floorplan,
    make_house,
)
from scenesense_explore.metrics.coverage import CoverageTracker

PIXEL = 0.05


def plan_image(sealed: bool = False) -> np.ndarray:
    """A 10 x 8 m plan at 0.05 m (rows run down from y = 8 m; dark = wall, 0.1 m thick):
    a left room, a right room split in two, doors between them; ``sealed`` walls off a
    2 m strip on the right with no door."""
    img = np.full((160, 200), 255, np.uint8)
    img[:, 98:100] = 0  # wall at x = 4.9-5.0 m
    img[60:80, 98:100] = 255  # a 1 m door at y = 4-5 m
    img[80:82, 100:] = 0  # wall at y = 3.9-4.0 m in the right half
    img[80:82, 140:156] = 255  # a 0.8 m door
    if sealed:
        img[:, 160:162] = 0  # x = 8.0-8.1 m, floor to ceiling, no door
    return img


@pytest.fixture
def plan_png(tmp_path):
    path = tmp_path / "plan.png"
    Image.fromarray(plan_image()).save(path)
    return path


def non_manifold_mesh(tmp_path, plan_png):
    """The plan's boxes exported with shared vertices: walls standing on the floor share
    edges with it, as in most real scans, so the mesh is non-manifold."""
    import trimesh

    house = make_house(plan_png)
    tm = trimesh.Trimesh(house.mesh.vertices, house.mesh.faces, process=True)
    path = tmp_path / "scan.ply"
    tm.export(path)
    with pytest.raises(HouseLoadError, match="non-manifold"):
        make_house(path)
    return path


# ---------------------------------------------------------------------- the loader
def test_png_npy_and_houseexpo_json_load(tmp_path, plan_png):
    house = make_house(plan_png)
    np.save(tmp_path / "plan.npy", plan_image() < 128)
    same = make_house(tmp_path / "plan.npy")
    np.testing.assert_array_equal(house.ground_truth.occupancy, same.ground_truth.occupancy)
    assert house.floor_area == pytest.approx(80.0)
    assert house.boxes is not None and len(house.boxes) < 20  # wall runs merge into boxes
    nav = house.ground_truth.navigable(0.2, 1.0)
    i, j, _ = house.ground_truth.index_of(np.r_[house.start_pose[:2], 0.0])
    assert nav[i, j]
    # an L-shaped HouseExpo outline (metres): 6 x 4 m with a 3 x 2 m corner cut out
    outline = {"verts": [[0, 0], [6, 0], [6, 2], [3, 2], [3, 4], [0, 4]]}
    (tmp_path / "expo.json").write_text(json.dumps(outline))
    expo = house_from_floorplan(tmp_path / "expo.json", FloorPlanConfig(pixel_size_m=0.05))
    reach = expo.ground_truth.navigable(0.2, 1.0)
    free_area = reach.sum() * 0.1**2
    assert 8.0 < free_area < 18.0  # 18 m² of floor, less a robot radius along the walls


def test_plan_walls_are_extruded_exactly(plan_png):
    cfg = FloorPlanConfig(pixel_size_m=PIXEL, wall_height_m=2.5)
    house = house_from_floorplan(plan_png, cfg)
    gt = house.ground_truth
    walls = plan_image()[::-1].T < 128
    walls[[0, -1], :] = walls[:, [0, -1]] = True  # the loader closes the border
    i0 = np.round(-gt.origin[0] / gt.voxel_size).astype(int)  # the grid has a margin
    j0 = np.round(-gt.origin[1] / gt.voxel_size).astype(int)
    plan = gt.occupancy[i0 : i0 + 100, j0 : j0 + 80]
    assert plan[:, :, gt.floor_layer].all()  # the floor slab under everything
    assert plan[:, :, gt.floor_layer + 26].all()  # the ceiling above 2.5 m
    # a voxel (2 x 2 pixels) is solid at every height iff one of its pixels is a wall
    blocks = walls.reshape(100, 2, 80, 2).any(axis=(1, 3))
    inside = plan[:, :, gt.floor_layer + 1 : gt.floor_layer + 25]  # 0-2.4 m
    np.testing.assert_array_equal(inside.all(axis=2), blocks)
    np.testing.assert_array_equal(inside.any(axis=2), blocks)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("plan.bmp", None, "unknown format .* floor plans"),
        ("missing.png", None, "file not found"),
        ("line.npy", np.zeros(10), "2-D image"),
        ("walls.npy", np.ones((20, 20), bool), "no free space"),
        ("bad.json", {"rooms": []}, "cannot read the floor plan"),
    ],
)
def test_bad_plans_give_clear_errors(tmp_path, name, content, message):
    path = tmp_path / name
    if isinstance(content, np.ndarray):
        np.save(path, content)
    elif content is not None:
        path.write_text(json.dumps(content))
    elif name.endswith(".bmp"):
        path.write_bytes(b"BM")
    with pytest.raises(HouseLoadError, match=message):
        make_house(path)


def test_bad_plan_options_are_refused(plan_png):
    with pytest.raises(ValueError, match="pixel_size_m"):
        FloorPlanConfig(pixel_size_m=0.0)
    with pytest.raises(ValueError, match="wall_height_m"):
        make_house(plan_png, wall_height_m=0.5)
    with pytest.raises(ValueError, match="unknown house options"):
        make_house(plan_png, colour="red")


def test_house_command_extrudes_a_floor_plan(tmp_path, plan_png, capsys):
    out = tmp_path / "house"
    assert (
        main(["house", "--floorplan", str(plan_png), "--pixel-size", "0.05", "--out", str(out)])
        == 0
    )
    summary = json.loads((out / "house.json").read_text())
    assert summary["floor_area_m2"] == pytest.approx(80.0)
    assert (out / "house.ply").exists() and (out / "house.png").exists()


# ---------------------------------------------------------------------- start pose
def test_start_override_and_its_error(tmp_path, plan_png):
    env = gym.make("SceneSenseExplore-v0", house=str(plan_png)).unwrapped
    with pytest.raises(ValueError, match=r"start \(4\.95, 2\.00\) is not free .* nearest free"):
        env.reset(seed=0, options={"start_pose": [4.95, 2.0, 0.0]})  # inside the wall
    _, info = env.reset(seed=0, options={"start_pose": [7.5, 2.0, 1.0]})
    np.testing.assert_allclose(info["pose"][:2], [7.5, 2.0], atol=1e-6)
    args = ["explore", "--house", str(plan_png), "--time-limit", "1", "--quiet"]
    assert main([*args, "--start", "4.95", "2", "0", "--out", str(tmp_path / "bad")]) == 2
    assert main([*args, "--start", "7.5", "2", "1", "--out", str(tmp_path / "ok")]) == 0
    with (tmp_path / "ok" / "trajectory.csv").open() as fh:
        first = fh.readlines()[1].split(",")
    assert float(first[1]) == pytest.approx(7.5, abs=0.02)


# ---------------------------------------------------------------------- house options
@pytest.mark.slow
def test_non_manifold_flag_on_every_command(tmp_path, plan_png):
    from scenesense_explore.runners.sweep import SweepConfig, run_sweep

    mesh = non_manifold_mesh(tmp_path, plan_png)
    flag = "--allow-non-manifold"
    house = ["house", "--mesh", str(mesh), "--out", str(tmp_path / "h")]
    assert main(house) == 2
    assert main([*house, flag]) == 0
    explore = ["explore", "--house", str(mesh), "--time-limit", "1", "--quiet"]
    assert main([*explore, "--out", str(tmp_path / "e")]) == 2
    assert main([*explore, flag, "--out", str(tmp_path / "e")]) == 0
    datagen = ["datagen", "--house", str(mesh), "--episode-time", "2", "--out", str(tmp_path / "d")]
    assert main(datagen) == 2
    assert main([*datagen, flag]) == 0
    assert (tmp_path / "d" / "scan.npz").exists()
    sweep = {
        "time_limit_s": 1.0,
        "houses": {"paths": [str(mesh)], "options": {"allow_non_manifold": True}},
        "latency": [{"name": "zero", "kind": "zero"}],
        "methods": [{"name": "conservative"}],
    }
    outcome = run_sweep(SweepConfig.from_dict(sweep), tmp_path / "s", workers=1, progress=False)
    assert outcome.failed == 0
    with pytest.raises(HouseLoadError, match="non-manifold"):
        gym.make("SceneSenseExplore-v0", house=str(mesh)).reset(seed=0)
    env = gym.make(
        "SceneSenseExplore-v0", house=str(mesh), house_options={"allow_non_manifold": True}
    )
    env.reset(seed=0)


# ---------------------------------------------------------------------- coverage
def test_coverage_counts_only_reachable_space(tmp_path):
    Image.fromarray(plan_image(sealed=True)).save(tmp_path / "sealed.png")
    house = make_house(tmp_path / "sealed.png")
    gt = house.ground_truth
    everything = CoverageTracker(gt)
    reachable = CoverageTracker(gt, robot_radius=0.2, robot_height=1.0)
    reachable.reset(start_xy=house.start_pose[:2])
    # the sealed strip x = 8.1-10 m holds air nobody can see from the reachable rooms
    i_sealed = int(np.floor((8.3 - gt.origin[0]) / gt.voxel_size))
    assert everything.observable[i_sealed:].sum() > 0
    assert reachable.observable[i_sealed + 1 :].sum() == 0
    assert reachable.total < everything.total
    assert reachable.area_total < everything.area_total
    # the floor area that counts: about 8 m of the 10 m width, less the walls
    assert 60.0 < reachable.reachable_floor_m2 < 64.0
    # starting inside the sealed room makes that room the reachable space
    inside = CoverageTracker(gt, robot_radius=0.2, robot_height=1.0)
    inside.reset(start_xy=np.array([9.0, 4.0]))
    assert inside.total < reachable.total and inside.observable[: i_sealed - 3].sum() == 0


@pytest.mark.parametrize("seed", [9, 19, 79, 0])
def test_procedural_houses_keep_their_coverage(seed):
    """Procedural houses are closed: everything is reachable, so figures stay as they were."""
    house = generate_house(seed)
    old = CoverageTracker(house.ground_truth)
    new = CoverageTracker(house.ground_truth, robot_radius=0.2, robot_height=1.0)
    new.reset(start_xy=house.start_pose[:2])
    assert new.total == old.total
    np.testing.assert_array_equal(new.observable, old.observable)
    np.testing.assert_array_equal(new.floor_cells, old.floor_cells)


def test_area_coverage_in_episode_metrics(plan_png):
    from scenesense_explore.runners import EpisodeConfig, LatencyModel, run_episode

    cfg = EpisodeConfig(time_limit_s=6.0, latency=LatencyModel("zero"))
    m = run_episode(str(plan_png), cfg).metrics
    assert 0.0 < m["area_coverage_final"] <= 1.0 and 0.0 < m["coverage_final"] <= 1.0
    assert m["reachable_floor_m2"] == pytest.approx(75.0, abs=2.0)
    for level in (50, 80, 90):
        assert f"area_time_to_{level}_s" in m
    assert m["end_detail"].startswith(m["end_reason"]) and "unseen" in m["end_detail"]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["conservative", "optimistic"])
def test_a_floor_plan_explores_to_95_percent_from_the_cli(tmp_path, plan_png, method):
    out = tmp_path / method
    args = ["explore", "--house", str(plan_png), "--method", method, "--latency", "zero"]
    assert main([*args, "--time-limit", "300", "--quiet", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["coverage_final"] >= 0.95 and m["end_reason"] == "coverage target reached"
    assert m["collisions"] == 0
