import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from scenesense_explore.houses import Box, boxes_to_mesh, generate_house, voxelize_boxes
from scenesense_explore.houses.geometry import TriangleMesh
from scenesense_explore.mapping import FREE, OCCUPIED, UNKNOWN, MapConfig, OccupancyMap
from scenesense_explore.metrics.coverage import CoverageTracker
from scenesense_explore.sensors import CameraConfig, RGBDCamera, camera_rotation
from scenesense_explore.sensors.camera import spanning_horizontal_faces

# A closed 4.1 m box room whose inner faces sit mid-voxel, so every return lands unambiguously.
ROOM = [
    Box((-2.05, -2.05, -0.1), (2.05, 2.05, -0.05), kind="floor"),
    Box((-2.05, -2.05, 2.45), (2.05, 2.05, 2.5), kind="ceiling"),
    Box((-2.05, -2.05, -0.05), (-1.95, 2.05, 2.45)),
    Box((1.95, -2.05, -0.05), (2.05, 2.05, 2.45)),
    Box((-1.95, -2.05, -0.05), (1.95, -1.95, 2.45)),
    Box((-1.95, 1.95, -0.05), (1.95, 2.05, 2.45)),
    Box((0.45, -0.55, -0.05), (0.95, 0.55, 0.75), kind="table"),
]


def _crossed_voxels(a, b, voxel, strict):
    """Voxels a segment crosses with positive length (strict) or merely touches (not)."""
    lo = np.floor(np.minimum(a, b) / voxel).astype(int) - 1
    hi = np.floor(np.maximum(a, b) / voxel).astype(int) + 1
    grid = np.stack(
        np.meshgrid(*[np.arange(l, h + 1) for l, h in zip(lo, hi, strict=True)], indexing="ij"), -1
    )
    keys = grid.reshape(-1, 3)
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (keys * voxel - a) / d
        t1 = ((keys + 1) * voxel - a) / d
    tmin = np.where(d == 0, -np.inf, np.minimum(t0, t1))
    tmax = np.where(d == 0, np.inf, np.maximum(t0, t1))
    inside = (keys * voxel <= a) & (a <= (keys + 1) * voxel)
    ok_axis = (d != 0) | inside
    enter = np.maximum(tmin.max(axis=1), 0.0)
    leave = np.minimum(tmax.min(axis=1), 1.0)
    hit = ok_axis.all(axis=1) & ((leave - enter > 1e-9) if strict else (leave - enter >= -1e-9))
    return {tuple(k) for k in keys[hit]}


def reference_update(origin, points, voxel=0.1, max_range=6.0):
    """Exact reference: hits are endpoint voxels; free voxels are those crossed by one
    representative ray per endpoint voxel, as (strictly crossed, touched) bounds."""
    ends, hit_keys = {}, set()
    for p in points:
        d = p - origin
        dist = np.linalg.norm(d)
        end = p if dist <= max_range else origin + d * max_range / dist
        key = tuple(np.floor(end / voxel).astype(int))
        if dist <= max_range:
            hit_keys.add(key)
        ends.setdefault(key, end)
    strict, touched = set(), set()
    for key, end in ends.items():
        strict |= _crossed_voxels(origin, end, voxel, True) - {key}
        touched |= _crossed_voxels(origin, end, voxel, False) - {key}
    return hit_keys, strict - hit_keys, touched - hit_keys


def known_sets(m: OccupancyMap):
    state, lo = m.states()
    occ = {tuple(k + lo) for k in np.argwhere(state == OCCUPIED)}
    free = {tuple(k + lo) for k in np.argwhere(state == FREE)}
    return occ, free


def test_axis_aligned_rays_are_exact():
    m = OccupancyMap()
    origin = np.array([0.05, 0.05, 0.05])
    pts = origin + np.array([[1.0, 0, 0], [-0.5, 0, 0], [0, 0.3, 0], [0, 0, -0.2]])
    m.integrate_points(origin, pts)
    occ, free = known_sets(m)
    assert occ == {(10, 0, 0), (-5, 0, 0), (0, 3, 0), (0, 0, -2)}
    expected_free = {(i, 0, 0) for i in range(-4, 10)} | {(0, 1, 0), (0, 2, 0), (0, 0, -1)}
    assert free == expected_free


def test_box_room_from_known_pose_is_exact_and_never_marks_behind_surfaces():
    mesh = boxes_to_mesh(ROOM)
    cam = RGBDCamera(mesh, CameraConfig(width=48, height=40, hfov_deg=100, pitch_deg=-20))
    frame = cam.render(-1.23, 0.31, 0.2)
    assert (frame.depth > 0).all()
    m = OccupancyMap(MapConfig(hit_nudge=0.0))  # exact OctoMap binning for the reference
    m.integrate(frame)
    occ, free = known_sets(m)
    points, _ = frame.points()
    ref_occ, ref_free_strict, ref_free_touched = reference_update(frame.position, points)
    assert occ == ref_occ
    assert ref_free_strict <= free <= ref_free_touched
    gt = voxelize_boxes(ROOM)
    solid = {tuple(k) for k in np.argwhere(gt.occupancy) + np.round(gt.origin / 0.1).astype(int)}
    assert occ <= solid, "every hit lies on a surface voxel"
    # Free voxels must hold some air: inside the walls, and not wholly inside the table.
    interior = voxelize_boxes([Box((-1.95, -1.95, -0.05), (1.95, 1.95, 2.45))])
    air = {tuple(k) for k in np.argwhere(interior.occupancy) + np.round(interior.origin / 0.1)}
    table_core = {(i, j, k) for i in range(5, 9) for j in range(-5, 5) for k in range(0, 7)}
    assert free <= air - table_core, "free space is never marked behind a surface"


def test_hit_nudge_puts_boundary_surfaces_behind_their_face():
    floor = [Box((-5, -5, -0.1), (5, 5, 0.0), kind="floor")]
    cam = RGBDCamera(boxes_to_mesh(floor), CameraConfig(width=32, height=32, pitch_deg=-60))
    frame = cam.render(0.0, 0.0, 0.0)
    nudged, exact = OccupancyMap(), OccupancyMap(MapConfig(hit_nudge=0.0))
    nudged.integrate(frame)
    exact.integrate(frame)
    occ_layers = {k[2] for k in known_sets(nudged)[0]}
    assert occ_layers == {-1}, "floor hits land in the floor slab layer (z in [-0.1, 0))"
    assert len(known_sets(exact)[0]) > 0


def test_single_scan_updates_each_voxel_once():
    house = generate_house(2)
    cam = RGBDCamera(house.mesh, CameraConfig(width=64, height=64))
    m = OccupancyMap()
    m.integrate(cam.render(*house.start_pose))
    vals = m.logodds[~np.isnan(m.logodds)]
    l_hit, l_miss = np.log(0.85 / 0.15), np.log(0.4 / 0.6)
    assert np.all(np.isclose(vals, l_hit) | np.isclose(vals, l_miss))


def test_clamping_and_repeated_scans():
    m = OccupancyMap(MapConfig(clamp_max=0.9))
    origin = np.array([0.05, 0.05, 0.05])
    for _ in range(10):
        m.integrate_points(origin, origin[None] + [[0.5, 0, 0]])
    assert np.nanmax(m.logodds) == pytest.approx(np.log(9.0), rel=1e-6)


def test_max_range_marks_free_up_to_range_only():
    m = OccupancyMap(MapConfig(max_range=1.0))
    origin = np.array([0.05, 0.05, 0.05])
    m.integrate_points(origin, origin[None] + [[3.0, 0, 0]])
    occ, free = known_sets(m)
    assert not occ
    assert free == {(i, 0, 0) for i in range(10)}


def test_map_agrees_with_octomap_on_a_recorded_sequence():
    pyoctomap = pytest.importorskip("pyoctomap")
    house = generate_house(9)
    cam = RGBDCamera(house.mesh, CameraConfig(width=96, height=96))
    cfg = MapConfig()
    m = OccupancyMap(cfg)
    tree = pyoctomap.OcTree(cfg.voxel_size)
    tree.setProbHit(cfg.prob_hit)
    tree.setProbMiss(cfg.prob_miss)
    tree.setClampingThresMin(cfg.clamp_min)
    tree.setClampingThresMax(cfg.clamp_max)
    x, y, yaw = house.start_pose
    for step in range(6):
        frame = cam.render(x, y, yaw + step * np.pi / 3)
        m.integrate(frame)
        pts, _ = frame.points()
        tree.insertPointCloud(
            pts, frame.position, max_range=cfg.max_range, lazy_eval=False, discretize=False
        )
    state, lo = m.states()
    keys = np.argwhere(state >= 0)
    same = 0
    for key in keys:
        node = tree.search((key + lo + 0.5) * cfg.voxel_size)
        theirs = UNKNOWN if node is None else int(tree.isNodeOccupied(node))
        same += theirs == state[tuple(key)]
    assert same / len(keys) > 0.95


def test_crops_are_exact_copies_with_unknown_outside():
    m = OccupancyMap(MapConfig(grow_margin=0))
    origin = np.array([0.05, 0.05, 0.55])
    m.integrate_points(origin, origin[None] + [[0.6, 0, 0], [0, -0.4, 0]])
    crop = m.crop(np.array([0.05, 0.05]), shape=(40, 40, 23), z_min=-0.1)
    assert crop.shape == (40, 40, 23) and crop.dtype == np.int8
    # voxel key (kx, ky, kz) sits at crop index (kx + 20, ky + 20, kz + 1)
    assert crop[26, 20, 6] == OCCUPIED and crop[20, 16, 6] == OCCUPIED
    assert (crop[20:26, 20, 6] == FREE).all() and (crop[20, 17:21, 6] == FREE).all()
    assert (crop == OCCUPIED).sum() == 2 and (crop == FREE).sum() == 6 + 3
    np.testing.assert_allclose(m.crop_origin(np.array([0.05, 0.05])), [-2.0, -2.0, -0.1])
    # a crop reaching past the allocated block reports unknown there, exact inside
    edge = m.crop(np.array([1.05, 0.05]), shape=(10, 3, 1), z_min=0.55)
    assert edge[0, 1, 0] == FREE and edge[1, 1, 0] == OCCUPIED and (edge[2:] == UNKNOWN).all()
    far = m.crop(np.array([50.0, 50.0]))
    assert (far == UNKNOWN).all()


def test_map_grows_and_keeps_what_it_knew():
    m = OccupancyMap(MapConfig(grow_margin=2))
    o = np.array([0.05, 0.05, 0.05])
    m.integrate_points(o, o[None] + [[0.5, 0, 0]])
    before = m.state_at(o[None] + [[0.5, 0, 0], [0.2, 0, 0]])
    m.integrate_points(o + [20, -30, 1], (o + [20, -30, 1])[None] + [[0, 0.5, 0]])
    after = m.state_at(o[None] + [[0.5, 0, 0], [0.2, 0, 0]])
    np.testing.assert_array_equal(before, after)
    assert m.state_at((o + [20, -29.5, 1])[None])[0] == OCCUPIED


@given(
    st.lists(
        st.tuples(*[st.floats(-3, 3, allow_nan=False) for _ in range(3)]),
        min_size=1,
        max_size=40,
    )
)
def test_hits_are_exactly_the_endpoint_voxels_in_range(offsets):
    m = OccupancyMap(MapConfig(max_range=2.5, hit_nudge=0.0))
    origin = np.array([0.013, -0.021, 1.007])
    pts = origin + np.array(offsets)
    pts = pts[np.linalg.norm(pts - origin, axis=1) > 1e-3]
    m.integrate_points(origin, pts)
    occ, free = known_sets(m)
    in_range = np.linalg.norm(pts - origin, axis=1) <= 2.5
    assert occ == {tuple(k) for k in np.floor(pts[in_range] / 0.1).astype(int)}
    assert not occ & free


@given(
    origin=st.tuples(*[st.floats(0.01, 0.99) for _ in range(3)]),  # inside a voxel, in voxels
    offsets=st.lists(
        st.tuples(*[st.floats(-3, 3, allow_nan=False) for _ in range(3)]), min_size=1, max_size=12
    ),
)
def test_free_voxels_are_those_the_rays_cross(origin, offsets):
    """Traversal walks from the sensor voxel to each endpoint voxel, whatever the rounding."""
    origin = 0.1 * np.array(origin)
    pts = origin + np.array(offsets)
    pts = pts[np.linalg.norm(pts - origin, axis=1) > 1e-3]
    m = OccupancyMap(MapConfig(max_range=4.0, hit_nudge=0.0))
    m.integrate_points(origin, pts)
    occ, free = known_sets(m)
    ref_occ, strict, touched = reference_update(origin, pts, max_range=4.0)
    assert occ == ref_occ
    assert strict <= free <= touched


def open3d_reference(mesh, rays, max_range):
    """Depth and headlight-shaded colour of every face cast by Open3D, with Open3D's normals."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices.astype(np.float32)),
        o3d.core.Tensor(mesh.faces.astype(np.uint32)),
    )
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    t, face, normal = (hit[k].numpy() for k in ("t_hit", "primitive_ids", "primitive_normals"))
    seen = t <= max_range
    d = rays[:, 3:]
    cos = np.abs((normal * d).sum(axis=1)) / np.linalg.norm(d, axis=1)
    color = mesh.face_colors[np.where(seen, face, 0)] * ((0.3 + 0.7 * cos) * 255)[:, None]
    rgb = np.where(seen[:, None], np.minimum(255, color), 0).astype(np.uint8)
    return np.where(seen, t, 0), rgb


@given(
    seed=st.integers(0, 40),
    pitch=st.floats(-40, 30),
    cell=st.floats(0, 1),
    yaw=st.floats(-np.pi, np.pi),
)
@example(seed=38, pitch=0.0, cell=0.0, yaw=0.0)
@settings(max_examples=25, deadline=None)
def test_closed_form_floor_and_ceiling_render_as_open3d_does(seed, pitch, cell, yaw):
    house = generate_house(seed)
    cfg = CameraConfig(width=40, height=32, pitch_deg=pitch)
    cam = RGBDCamera(house.mesh, cfg)
    assert len(cam._planar) >= 4  # floor top and ceiling bottom, at least
    gt = house.ground_truth
    free = np.argwhere(gt.navigable(0.25, 1.0))  # where the robot's camera can be
    i, j = free[min(int(cell * len(free)), len(free) - 1)]
    frame = cam.render(gt.centers(0)[i], gt.centers(1)[j], yaw)
    depth, rgb = open3d_reference(house.mesh, cam._rays.copy(), cfg.max_range)
    np.testing.assert_allclose(frame.depth.ravel(), depth, atol=1e-5, rtol=1e-6)
    off = np.abs(frame.rgb.reshape(-1, 3).astype(int) - rgb).max(axis=-1) > 1
    # colours may differ only at ties, where two faces meet at the same depth (the depths
    # agree above): a view exactly along the house's axes (yaw 0, pitch 0: seed 38 in its
    # first free cell) puts a whole row of pixels on such an edge. A tie is a pixel whose
    # Open3D colour changes when its ray is tilted by 1e-4 rad.
    ties = np.zeros(len(rgb), dtype=bool)
    for axis in range(3):
        for tilt in (-1e-4, 1e-4):
            rays = cam._rays.copy()
            rays[:, 3 + axis] += tilt * np.linalg.norm(rays[:, 3:], axis=1)
            ties |= (open3d_reference(house.mesh, rays, cfg.max_range)[1] != rgb).any(axis=1)
    assert not (off & ~ties).any()


def _frame(house):
    cam = RGBDCamera(house.mesh, CameraConfig(width=32, height=32))
    return cam.render(*house.start_pose)


def test_nan_and_inf_depth_are_dropped_and_counted(house0):
    frame = _frame(house0)
    clean, dirty = OccupancyMap(), OccupancyMap()
    clean_depth = frame.depth.copy()
    clean_depth[0, :3] = 0.0
    clean.integrate_depth(clean_depth, frame.position, frame.rotation, frame.config)
    depth = frame.depth.copy()
    depth[0, :3] = [np.nan, np.inf, -np.inf]
    stats = dirty.integrate_depth(depth, frame.position, frame.rotation, frame.config)
    assert stats.dropped == 3
    np.testing.assert_array_equal(clean.states()[0], dirty.states()[0])


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda f: (f.depth * -1, f.position, f.rotation), "negative"),
        (lambda f: (f.depth[:, :10], f.position, f.rotation), "shape"),
        (lambda f: (f.depth, f.position * np.nan, f.rotation), "finite"),
        (lambda f: (f.depth, f.position, f.rotation * np.nan), "finite"),
        (lambda f: (f.depth.astype(int), f.position, f.rotation), "float"),
    ],
)
def test_bad_depth_input_raises_and_leaves_map_untouched(house0, change, message):
    frame = _frame(house0)
    m = OccupancyMap()
    m.integrate(frame)
    before = m.logodds.copy()
    with pytest.raises(ValueError, match=message):
        m.integrate_depth(*change(frame), frame.config)
    np.testing.assert_array_equal(before, m.logodds)


def test_camera_depth_is_z_depth_and_no_return_is_zero():
    wall = [Box((2.0, -10, -1), (2.2, 10, 10))]
    cam = RGBDCamera(boxes_to_mesh(wall), CameraConfig(width=64, height=48, mount_height=1.0))
    frame = cam.render(0.0, 0.0, 0.0)
    np.testing.assert_allclose(frame.depth, 2.0, atol=1e-5)
    assert frame.rgb.shape == (48, 64, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.dtype == np.float32
    away = cam.render(0.0, 0.0, np.pi)
    assert (away.depth == 0).all() and (away.rgb == 0).all()
    with pytest.raises(ValueError, match="finite"):
        cam.render(np.nan, 0.0, 0.0)


def test_camera_noise_is_seeded_and_off_by_default(house0):
    cfg = CameraConfig(width=32, height=32, depth_noise=0.02, dropout=0.1)
    cam = RGBDCamera(house0.mesh, cfg)
    a = cam.render(*house0.start_pose, rng=np.random.default_rng(3))
    b = cam.render(*house0.start_pose, rng=np.random.default_rng(3))
    clean = cam.render(*house0.start_pose)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert not np.array_equal(a.depth, clean.depth)
    assert (a.depth == 0).mean() > (clean.depth == 0).mean()
    with pytest.raises(ValueError):
        CameraConfig(dropout=1.5)


@given(yaw=st.floats(-10, 10), pitch=st.floats(-1.5, 1.5))
def test_camera_rotation_is_a_right_handed_frame_looking_along_yaw_and_pitch(yaw, pitch):
    rot = camera_rotation(yaw, pitch)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    right, down, forward = rot.T
    expected = [np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)]
    np.testing.assert_allclose(forward, expected, atol=1e-12)
    assert right[2] == 0.0 and down[2] <= 0.0  # level horizon; "down" never points up
    np.testing.assert_allclose(np.cross(forward, right), down, atol=1e-12)


def test_column_states_occupied_beats_free_beats_unknown():
    from scenesense_explore.mapping import column_states

    states = np.full((3, 1, 4), UNKNOWN, np.int8)
    states[0, 0, [1, 2]] = [FREE, OCCUPIED]
    states[1, 0, 3] = FREE
    np.testing.assert_array_equal(column_states(states)[:, 0], [OCCUPIED, FREE, UNKNOWN])


def test_a_mesh_of_only_spanning_planes_renders_without_open3d_faces():
    quad = TriangleMesh(
        np.array([[-5.0, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]]),
        np.array([[0, 1, 2], [0, 2, 3]]),
        np.full((2, 3), 0.5),
    )
    assert spanning_horizontal_faces(quad).all()
    cam = RGBDCamera(quad, CameraConfig(width=16, height=16, mount_height=1.0, pitch_deg=-90))
    frame = cam.render(0.3, -0.2, 0.4)
    np.testing.assert_allclose(frame.depth, 1.0, rtol=1e-6)  # z-depth straight down
    assert (frame.rgb > 0).all()


def test_small_floor_triangles_stay_with_open3d():
    tiles = [
        Box((x, y, -0.1), (x + 0.5, y + 0.5, 0.0), kind="floor")
        for x in np.arange(-2, 2, 0.5)
        for y in np.arange(-2, 2, 0.5)
    ]
    assert not spanning_horizontal_faces(boxes_to_mesh(tiles)).any()


@given(st.lists(st.tuples(*[st.integers(-3, 12) for _ in range(3)]), max_size=60))
def test_coverage_counts_each_observable_voxel_once(keys):
    gt = voxelize_boxes(ROOM)
    tracker = CoverageTracker(gt)
    lo = np.round(gt.origin / gt.voxel_size).astype(np.int64)
    keys = np.array(keys, dtype=np.int64).reshape(-1, 3) + lo
    first, again = tracker.update(keys[: len(keys) // 2]), tracker.update(keys)
    assert tracker.count == first + again == tracker.observed.sum()
    assert (tracker.observed <= tracker.observable).all()
    idx = {tuple(k) for k in keys - lo if all(0 <= k[a] < gt.occupancy.shape[a] for a in range(3))}
    expected = {k for k in idx if tracker.observable[k]}
    assert tracker.count == len(expected)
    floor = {k for k in expected if k[2] == gt.floor_layer and tracker.floor_cells[k[:2]]}
    assert tracker.floor_count == len(floor)


@given(
    st.lists(
        st.lists(st.tuples(*[st.floats(-4, 4) for _ in range(3)]), min_size=1, max_size=15),
        min_size=1,
        max_size=6,
    )
)
def test_cached_states_always_match_the_log_odds(scans):
    m = OccupancyMap(MapConfig(grow_margin=1))  # small margin: scans keep growing the block
    origin = np.array([0.013, -0.021, 1.007])
    for offsets in scans:
        m.integrate_points(origin, origin + np.array(offsets))
        thr = np.float32(np.log(0.5 / 0.5))
        expected = np.where(np.isnan(m.logodds), UNKNOWN, np.where(m.logodds > thr, OCCUPIED, FREE))
        np.testing.assert_array_equal(m.states()[0], expected)


def test_no_return_rays_are_free_only_when_asked():
    """Looking away from the only wall gives no returns: OctoMap semantics observe nothing;
    ``no_return_as_free`` marks free space out to the range and nothing occupied."""
    wall = [Box((2.0, -10, -1), (2.2, 10, 10))]
    cam = RGBDCamera(boxes_to_mesh(wall), CameraConfig(width=32, height=24, mount_height=1.0))
    away = cam.render(0.0, 0.0, np.pi)
    plain = OccupancyMap()
    assert plain.integrate(away).newly_observed == 0
    free = OccupancyMap(MapConfig(no_return_as_free=True))
    stats = free.integrate(away)
    assert stats.newly_observed > 0
    states, first_key = free.states()
    assert not (states == OCCUPIED).any()
    keys = np.argwhere(states == FREE) + first_key
    centers = (keys + 0.5) * free.voxel_size
    assert centers[:, 0].max() < 0.1  # all behind the camera, towards -x
    reach = np.linalg.norm(centers - [0.0, 0.0, 1.0], axis=1).max()
    assert 5.5 < reach <= MapConfig().max_range + free.voxel_size
