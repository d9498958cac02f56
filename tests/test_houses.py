import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from scenesense_explore.cli import main
from scenesense_explore.houses import (
    GENERATORS,
    Box,
    HouseConfig,
    HouseLoadError,
    boxes_to_mesh,
    export_mesh,
    generate_house,
    house_from_mesh,
    load_mesh,
    seeds_for,
    split_of,
    voxelize_boxes,
    voxelize_mesh,
)
from scenesense_explore.houses.geometry import boxes_overlap
from scenesense_explore.houses.procedural import connectivity_report


def test_same_seed_gives_identical_house():
    a, b = generate_house(7), generate_house(7)
    assert a.boxes == b.boxes
    np.testing.assert_array_equal(a.ground_truth.occupancy, b.ground_truth.occupancy)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.start_pose, b.start_pose)
    assert generate_house(8).boxes != a.boxes


@pytest.mark.parametrize("seed", range(24))
def test_houses_are_valid_and_connected(seed):
    cfg = HouseConfig()
    house = generate_house(seed, cfg)
    assert 40 <= house.floor_area <= 200
    kinds = {r.kind for r in house.rooms}
    assert {"living", "hallway"} <= kinds and kinds & {"bedroom", "kitchen"}
    walls = [b for b in house.boxes if b.kind == "wall"]
    thickness = {round(float(min(b.size[:2])), 3) for b in walls}
    assert len(thickness) == 1 and 0.1 <= thickness.pop() <= 0.2
    assert max(b.hi[2] for b in walls) == pytest.approx(cfg.wall_height)
    furniture = [b for b in house.boxes if b.kind not in ("wall", "floor", "ceiling")]
    assert len({b.kind for b in furniture}) >= 4
    ok, _nav, reach = connectivity_report(house.ground_truth, house.rooms, cfg)
    assert ok
    i, j, _ = house.ground_truth.index_of(np.r_[house.start_pose[:2], 0.5])
    assert reach[i, j], "start pose must be in the reachable area"


@pytest.mark.parametrize(
    ("generator", "seed"),
    [("varied", s) for s in (0, 3, 9, 17, 22, 41, 160)] + [("varied-sparse", s) for s in (1, 5)],
)
def test_varied_houses_are_valid_connected_and_keep_out_of_the_generalisation_set(generator, seed):
    cfg = GENERATORS[generator]
    house = generate_house(seed, cfg)
    ok, _nav, reach = connectivity_report(house.ground_truth, house.rooms, cfg)
    assert ok
    i, j, _ = house.ground_truth.index_of(np.r_[house.start_pose[:2], 0.5])
    assert reach[i, j]
    bare = GENERATORS["wide-thin-bare"]  # never trained on: no overlap in widths or walls
    assert cfg.room_width[1] < bare.room_width[0]
    assert min(cfg.wall_thickness) > max(bare.wall_thickness)


def test_variety_options_each_change_the_house():
    def count(cfg, kind=None):
        boxes = generate_house(4, cfg).boxes
        if kind == "furniture":
            return sum(b.kind not in ("wall", "floor", "ceiling") for b in boxes)
        return generate_house(4, cfg).ground_truth.occupancy.sum()

    base = HouseConfig()
    assert count(HouseConfig(open_plan=1.0)) < count(base)  # wide openings: less wall
    assert count(HouseConfig(merge_rooms=1.0)) < count(base)  # walls between rooms left out
    assert count(HouseConfig(furniture_density=(0.0, 0.0)), "furniture") == 0
    dense = count(HouseConfig(furniture_density=(2.0, 2.0)), "furniture")
    assert dense > count(base, "furniture")
    for bad in ({"open_plan": 1.5}, {"merge_rooms": -0.1}, {"furniture_density": (1.5, 1.0)}):
        with pytest.raises(ValueError):
            HouseConfig(**bad)


@pytest.mark.parametrize("seed", [0, 5, 11])
def test_boxes_never_overlap(seed):
    boxes = generate_house(seed).boxes
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not boxes_overlap(a, b), (a, b)


def test_tables_leave_space_underneath():
    boxes = generate_house(0).boxes + generate_house(1).boxes
    tops = [b for b in boxes if b.kind == "table" and b.size[2] < 0.1]
    assert tops and all(b.lo[2] > 0.3 for b in tops)


def test_known_box_scene_is_exact():
    box = Box((0.0, 0.0, 0.0), (0.3, 0.25, 0.1))
    gt = voxelize_boxes([box], 0.1)
    np.testing.assert_allclose(gt.origin, [-0.1, -0.1, 0.0])
    expected = np.zeros(gt.shape, bool)
    expected[1:4, 1:4, 0:1] = True  # y 0..0.25 touches three voxel rows
    np.testing.assert_array_equal(gt.occupancy, expected)
    mesh_gt = voxelize_mesh(boxes_to_mesh([box]), 0.1)
    np.testing.assert_array_equal(mesh_gt.occupancy, expected)


coord = st.integers(0, 60).map(lambda v: v * 0.025)


@st.composite
def box_scenes(draw):
    boxes = []
    for _ in range(draw(st.integers(1, 4))):
        lo = [draw(coord) for _ in range(3)]
        size = [draw(st.integers(1, 30)) * 0.02 for _ in range(3)]
        boxes.append(Box(tuple(lo), tuple(a + s for a, s in zip(lo, size, strict=True))))
    return boxes


@given(box_scenes())
def test_mesh_voxelisation_matches_exact_boxes(boxes):
    exact = voxelize_boxes(boxes, 0.1)
    from_mesh = voxelize_mesh(boxes_to_mesh(boxes), 0.1)
    np.testing.assert_allclose(exact.origin, from_mesh.origin)
    np.testing.assert_array_equal(exact.occupancy, from_mesh.occupancy)


@pytest.mark.parametrize("fmt", ["ply", "glb", "obj"])
def test_export_then_load_gives_same_ground_truth(tmp_path, house0, fmt):
    path = export_mesh(house0.mesh, tmp_path / f"house.{fmt}")
    loaded = house_from_mesh(path)
    np.testing.assert_allclose(loaded.ground_truth.origin, house0.ground_truth.origin)
    np.testing.assert_array_equal(loaded.ground_truth.occupancy, house0.ground_truth.occupancy)
    np.testing.assert_allclose(loaded.mesh.face_colors, house0.mesh.face_colors, atol=1 / 255)
    nav = loaded.ground_truth.navigable(0.25, 1.0)
    i, j, _ = loaded.ground_truth.index_of(np.r_[loaded.start_pose[:2], 0.5])
    assert nav[i, j]


def test_loader_options_units_and_up_axis(tmp_path, house0):
    mesh = boxes_to_mesh(house0.boxes)
    mesh.vertices = mesh.vertices[:, [0, 2, 1]] * [1000.0, 1000.0, -1000.0]  # y-up, millimetres
    path = export_mesh(mesh, tmp_path / "mm_yup.ply")
    loaded = house_from_mesh(path, up_axis="y", unit_scale=0.001)
    np.testing.assert_array_equal(loaded.ground_truth.occupancy, house0.ground_truth.occupancy)


def _write(path, text):
    path.write_text(text)
    return path


BAD_FILES = {
    "missing": (lambda d: d / "nothing.ply", "file not found"),
    "empty": (lambda d: _write(d / "empty.obj", ""), "empty"),
    "unknown": (lambda d: _write(d / "house.stl", "solid x"), "unknown format"),
    "corrupt": (lambda d: _write(d / "house.glb", "not a gltf at all"), "cannot be parsed"),
    "nan": (
        lambda d: _write(d / "nan.obj", "v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n"),
        "NaN",
    ),
    "no_triangles": (lambda d: _write(d / "pts.obj", "v 0 0 0\nv 1 0 0\n"), "no triangles"),
    "non_manifold": (
        lambda d: _write(
            d / "fan.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\nf 1 2 3\nf 2 1 4\nf 1 2 5\n",
        ),
        "non-manifold",
    ),
    "no_floor": (
        lambda d: _write(d / "wall.obj", "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nf 1 2 3\nf 1 3 4\n"),
        "no floor",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_files_give_clear_errors(tmp_path, case):
    make, message = BAD_FILES[case]
    path = make(tmp_path)
    with pytest.raises(HouseLoadError) as err:
        house_from_mesh(path)
    assert path.name in str(err.value) and message in str(err.value)


def test_non_manifold_can_be_allowed(tmp_path):
    make, _ = BAD_FILES["non_manifold"]
    mesh = load_mesh(make(tmp_path), up_axis="z", allow_non_manifold=True)
    assert len(mesh.faces) == 3


def test_splits_are_deterministic_and_disjoint():
    train, test = seeds_for("train", 50), seeds_for("test", 10)
    assert not set(train) & set(test)
    assert all(split_of(s) == "test" for s in test)
    assert seeds_for("val", 3) == seeds_for("val", 3)
    with pytest.raises(ValueError):
        seeds_for("holdout", 1)


def test_cli_house_writes_outputs(tmp_path, capsys):
    assert main(["house", "--seed", "3", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "house.json").read_text())
    assert summary["seed"] == 3 and summary["voxel_size_m"] == 0.1
    for name in ("house.ply", "ground_truth.npz", "house.png"):
        assert (tmp_path / name).stat().st_size > 0
    loaded = house_from_mesh(tmp_path / "house.ply")
    gt = np.load(tmp_path / "ground_truth.npz")
    np.testing.assert_array_equal(loaded.ground_truth.occupancy, gt["occupancy"])


def test_cli_reports_bad_mesh_without_traceback(tmp_path, capsys):
    assert main(["house", "--mesh", str(tmp_path / "missing.glb"), "--out", str(tmp_path)]) == 2
    assert "missing.glb: file not found" in capsys.readouterr().err
