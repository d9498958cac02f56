import itertools

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from scenesense_explore.mapping import FREE, OCCUPIED, UNKNOWN
from scenesense_explore.planners import PLANNERS, FclCollisionChecker, OmplConfig, plan_path
from scenesense_explore.planners.collision import BandGrid, obstacle_voxels
from scenesense_explore.planners.explorer import ExplorerConfig, FrontierExplorer
from scenesense_explore.planners.frontiers import cluster_frontiers, frontier_mask, score_frontiers
from scenesense_explore.planners.tour import open_tour, tour_first

V = 0.1


def band_gaps(obstacles, key_lo, x, y, z0, z1):
    """Planar distances from (x, y) to every voxel box that overlaps heights z0..z1."""
    gaps = []
    for i, j, k in np.argwhere(obstacles):
        lo = (np.array([i, j, k]) + key_lo) * V
        hi = lo + V
        if hi[2] <= z0 or lo[2] >= z1:
            continue
        dx = max(lo[0] - x, 0.0, x - hi[0])
        dy = max(lo[1] - y, 0.0, y - hi[1])
        gaps.append(np.hypot(dx, dy))
    return np.array(gaps)


def exact_free(obstacles, key_lo, x, y, radius, z0, z1):
    """Exact: a vertical cylinder is clear iff no voxel box overlapping it in z comes closer
    than ``radius`` in the plane."""
    return bool(np.all(band_gaps(obstacles, key_lo, x, y, z0, z1) >= radius))


def nearest_gap(obstacles, key_lo, x, y, radius, z0, z1):
    gaps = np.abs(band_gaps(obstacles, key_lo, x, y, z0, z1) - radius)
    return float(gaps.min()) if len(gaps) else 1.0


@given(
    st.integers(0, 2**31 - 1),
    st.floats(0.0, 1.6),
    st.floats(0.0, 1.6),
    st.floats(0.1, 0.4),
)
def test_fcl_check_agrees_with_exact_geometry(seed, x, y, radius):
    rng = np.random.default_rng(seed)
    obstacles = rng.random((16, 16, 12)) < 0.03
    key_lo = np.array([0, 0, 0])
    z0, z1 = 0.05, rng.choice([0.5, 1.0])
    assume(nearest_gap(obstacles, key_lo, x, y, radius, z0, z1) > 1e-4)
    checker = FclCollisionChecker(obstacles, key_lo, V, radius, (z0, z1))
    assert checker.is_free(x, y) == exact_free(obstacles, key_lo, x, y, radius, z0, z1)


def test_robot_fits_under_a_table_only_if_low_enough():
    obstacles = np.zeros((20, 20, 12), bool)
    obstacles[5:15, 5:15, 7] = True  # a table top at 0.7-0.8 m
    key_lo = np.zeros(3, int)
    tall = FclCollisionChecker(obstacles, key_lo, V, 0.2, (0.05, 1.0))
    short = FclCollisionChecker(obstacles, key_lo, V, 0.2, (0.05, 0.6))
    assert not tall.is_free(1.0, 1.0)
    assert short.is_free(1.0, 1.0)


def grid_from(states):
    return BandGrid(np.asarray(states, np.int8), np.array([0, 0, 0]), V)


def test_frontiers_of_a_known_map():
    states = np.full((12, 10, 3), UNKNOWN, np.int8)
    states[2:7, 2:8] = FREE  # an observed free room, 5 x 6 columns
    states[2:7, 2, 1] = OCCUPIED  # its south edge holds a wall
    mask = frontier_mask(states)
    expected = np.zeros((12, 10), bool)
    expected[2, 3:8] = expected[6, 3:8] = True  # west and east edges
    expected[2:7, 7] = True  # north edge
    np.testing.assert_array_equal(mask, expected)
    clusters = cluster_frontiers(grid_from(states), states, min_size=3)
    assert len(clusters) == 1 and clusters[0].size == expected.sum()
    assert cluster_frontiers(grid_from(states), states, min_size=100) == []


def test_conservative_blocks_unknown_columns_optimistic_does_not():
    states = np.full((6, 6, 4), UNKNOWN, np.int8)
    states[:3] = FREE
    states[1, 1, 2] = OCCUPIED
    cons = obstacle_voxels(states, "conservative")
    opt = obstacle_voxels(states, "optimistic")
    assert cons[4:].all() and not cons[:3].any(axis=2)[0, 0]
    assert opt.sum() == 1 and opt[1, 1, 2]
    with pytest.raises(ValueError):
        obstacle_voxels(states, "reckless")


def wall_world():
    obstacles = np.zeros((60, 40, 10), bool)
    obstacles[28:32, 0:30] = True  # a wall with a gap at the top
    return obstacles, np.array([0, 0, 0])


@pytest.mark.parametrize("name", ["RRTConnect", "RRTstar", "InformedRRTstar", "BITstar", "PRMstar"])
def test_planned_paths_never_cross_an_occupied_voxel(name):
    obstacles, key_lo = wall_world()
    checker = FclCollisionChecker(obstacles, key_lo, V, 0.25, (0.05, 1.0))
    bounds = np.array([[0.0, 0.0], [6.0, 4.0]])
    path = plan_path(
        checker.is_free,
        np.array([1.0, 1.0]),
        np.array([5.0, 1.0]),
        bounds,
        OmplConfig(planner=name, iterations=3000),
    )
    assert path is not None
    np.testing.assert_allclose(path[0], [1, 1]) and np.testing.assert_allclose(path[-1], [5, 1])
    dense = np.concatenate([np.linspace(a, b, 60) for a, b in itertools.pairwise(path)])
    for x, y in dense:
        assert exact_free(obstacles, key_lo, x, y, 0.25 - 1e-3, 0.05, 1.0)
    assert max(p[1] for p in path) > 2.9, "the path goes round through the gap"


def test_unreachable_goal_gives_no_path():
    obstacles = np.zeros((60, 40, 10), bool)
    obstacles[28:32, :] = True  # a wall with no gap
    checker = FclCollisionChecker(obstacles, np.zeros(3, int), V, 0.25, (0.05, 1.0))
    bounds = np.array([[0.0, 0.0], [6.0, 4.0]])
    cfg = OmplConfig(iterations=500)
    assert (
        plan_path(checker.is_free, np.array([1.0, 1.0]), np.array([5.0, 1.0]), bounds, cfg) is None
    )


def test_unknown_planner_name_is_rejected():
    with pytest.raises(ValueError, match="unknown planner"):
        OmplConfig(planner="Dijkstra")
    assert {"RRTConnect", "RRTstar", "InformedRRTstar", "BITstar", "PRMstar"} <= set(PLANNERS)


def test_a_viewpoint_moves_past_its_frontier_only_into_columns_marked_beyond():
    states = np.full((40, 20, 3), UNKNOWN, np.int8)
    states[:15] = FREE  # known free up to x = 1.5 m, unknown past it
    grid = grid_from(states)
    frontiers = cluster_frontiers(grid, states, min_size=3)
    nav = np.ones((40, 20), bool)  # everything passable (as predicted-free space is)
    robot = np.array([0.5, 1.0])

    def best(frontiers, beyond=None):
        view = dict(sensor_range=1.0, length_scale=6.0, robot_yaw=0.0, turn_cost=0.5)
        deeper = dict(beyond=beyond, beyond_m=(0.5, 1.0, 1.5))
        return score_frontiers(frontiers, grid, nav, robot, **view, **deeper)[0]

    edge = best(frontiers)
    assert edge.viewpoint[0] < 1.5 and edge.face is None
    assert np.array_equal(edge.face_point, edge.centroid)
    past = best(cluster_frontiers(grid, states, 3), ~(states != UNKNOWN).any(axis=2))
    assert past.viewpoint[0] > 1.5 and past.utility > edge.utility
    assert past.face[0] > past.viewpoint[0]  # it looks on, away from the frontier
    same = best(
        cluster_frontiers(grid, states, 3), np.zeros((40, 20), bool)
    )  # nothing may hold a viewpoint past the frontier
    assert np.array_equal(same.viewpoint, edge.viewpoint) and same.utility == edge.utility


def _room_behind_a_wall():
    """A corridor (y 2-3 m) walled off from a room below it (y 0-1.9 m) except through a
    door at x 0.2-1.0 m; in the room a patch seen earlier (x 2-3.1 m, y 0.8-1.7 m), a
    frontier all round. Navigable: the corridor and the door."""
    states = np.full((40, 30, 3), UNKNOWN, np.int8)
    states[:, 20:] = FREE
    states[10:, 19] = OCCUPIED  # the wall, door at x columns 2-9
    states[2:10, 15:20] = FREE  # the door and a step into the room
    states[20:31, 8:17] = FREE  # the patch
    nav = np.zeros((40, 30), bool)
    nav[:, 21:29] = True
    nav[3:9, 15:21] = True
    return grid_from(states), states, nav


def _line_is_clear(grid, states, a, b):
    blocked = (states == OCCUPIED).any(axis=2)
    for t in np.linspace(0.0, 1.0, 200):
        i, j = grid.column_index(a + t * (b - a))
        if blocked[i, j]:
            return False
    return True


@pytest.mark.parametrize("in_sight", [True, False])
def test_a_viewpoint_sees_its_frontier_rather_than_stand_behind_a_wall(in_sight):
    grid, states, nav = _room_behind_a_wall()
    robot = grid.column_center(np.array([5, 25]))
    frontiers = cluster_frontiers(grid, states, min_size=3)
    view = dict(sensor_range=4.0, length_scale=6.0, in_sight=in_sight)
    scored = score_frontiers(frontiers, grid, nav, robot, **view)
    patch = next(f for f in scored if f.centroid[0] > 2.0)
    middle = patch.cells[np.argmin(np.hypot(*(grid.column_center(patch.cells) - patch.centroid).T))]
    sees = _line_is_clear(grid, states, patch.viewpoint, grid.column_center(middle))
    if in_sight:  # from the door, across the room
        assert patch.viewpoint[0] < 1.0 and patch.viewpoint[1] < 2.1 and sees
    else:  # the nearest navigable column: in the corridor, right behind the wall
        assert patch.viewpoint[1] > 2.0 and not sees
        assert abs(patch.viewpoint[0] - patch.centroid[0]) < 0.2


def test_a_frontier_with_no_viewpoint_in_sensor_range_is_not_a_goal():
    grid, states, nav = _room_behind_a_wall()
    robot = grid.column_center(np.array([5, 25]))
    for in_sight in (True, False):
        view = dict(sensor_range=0.6, length_scale=6.0, in_sight=in_sight)
        scored = score_frontiers(cluster_frontiers(grid, states, 3), grid, nav, robot, **view)
        assert scored and all(f.centroid[0] < 2.0 for f in scored)  # the patch is 0.9 m off
        assert all(np.hypot(*(f.viewpoint - f.centroid)) <= 0.6 for f in scored)


def test_the_relaxed_grid_passes_a_gap_the_strict_one_does_not():
    explorer = FrontierExplorer()  # check radius 0.28 m
    obstacles = np.zeros((20, 7, 3), bool)
    obstacles[:, (0, 6)] = True  # walls 0.5 m apart: the middle column 0.3 m from both
    explorer.obstacles = obstacles
    explorer.grid = grid_from(np.zeros((20, 7, 3), np.int8))
    assert not explorer.nav_grid().any()  # the middle is within 0.33 m of the walls
    relaxed = explorer.nav_grid(relaxed=True)
    assert relaxed[:, 3].all() and relaxed.sum() == 20  # only the middle column passes


def _explorer_on(grid, states, **settings):
    explorer = FrontierExplorer(ExplorerConfig(**settings))
    explorer.grid, explorer.band = grid, states
    explorer.swept = np.zeros(states.shape[:2], bool)
    return explorer


def test_a_given_up_frontier_is_tried_again_only_from_clearly_nearer():
    grid, states, nav = _room_behind_a_wall()
    explorer = _explorer_on(grid, states)
    robot = grid.column_center(np.array([5, 25]))
    view = dict(sensor_range=4.0, length_scale=6.0, in_sight=False)
    patch = next(
        f
        for f in score_frontiers(cluster_frontiers(grid, states, 3), grid, nav, robot, **view)
        if f.centroid[0] > 2.0
    )
    standoff = np.hypot(*(patch.viewpoint - patch.centroid))
    explorer.give_up(patch)
    left = cluster_frontiers(grid, states, 3, ignored=explorer.ignored)
    assert all(f.centroid[0] < 2.0 for f in left)  # no longer a frontier to target
    (retry,) = explorer.retries()
    assert np.allclose(retry.centroid, patch.centroid)
    assert retry.retry_within == pytest.approx(standoff - 0.5)
    retry.viewpoint = retry.centroid + np.array([0.0, standoff - 0.45])
    assert not retry.retry_allowed  # not nearer by 0.5 m: still given up
    retry.viewpoint = retry.centroid + np.array([0.0, standoff - 0.55])
    assert retry.retry_allowed
    explorer.give_up(retry)  # given up again from there: a retry needs 0.5 m nearer again,
    assert standoff - 0.55 < 0.5  # which no viewpoint can be
    assert explorer.retries() == []
    assert _explorer_on(grid, states, retry_nearer_m=np.inf).retries() == []
    with pytest.raises(ValueError, match="retry_nearer_m"):
        ExplorerConfig(retry_nearer_m=0.0)
    with pytest.raises(ValueError, match="viewpoint_rule"):
        ExplorerConfig(viewpoint_rule="closest")


def _tour_cost(order, first_leg, between):
    return first_leg[order[0]] + sum(between[a, b] for a, b in itertools.pairwise(order))


@given(st.integers(1, 6), st.integers(0, 10_000))
def test_the_tour_is_the_shortest_open_tour(n, seed):
    rng = np.random.default_rng(seed)
    first_leg = rng.uniform(0.0, 10.0, n)
    between = rng.uniform(0.0, 10.0, (n, n))  # asymmetric, as turning makes real costs
    order = open_tour(first_leg, between)
    assert sorted(order) == list(range(n))
    best = min(_tour_cost(p, first_leg, between) for p in itertools.permutations(range(n)))
    assert _tour_cost(order, first_leg, between) == pytest.approx(best)


def test_the_tour_finishes_what_is_near_before_leaving_it():
    stops = np.array([4.0, -1.0, 1.0, 2.0])  # on a line; the robot stands at 0
    order = open_tour(np.abs(stops), np.abs(stops[:, None] - stops[None]))
    assert order == [1, 2, 3, 0]  # the pocket behind first, then on to the far end
    with pytest.raises(ValueError, match="at most"):
        open_tour(np.zeros(11), np.zeros((11, 11)))
    with pytest.raises(ValueError, match="must be"):
        open_tour(np.zeros(3), np.zeros((3, 2)))
    unreachable = np.abs(stops[:, None] - stops[None])
    unreachable[:, 0] = np.inf  # nothing leads on to stop 0 (but the robot reaches it)
    assert open_tour(np.abs(stops), unreachable)[0] == 0


def test_the_tour_goal_rule_moves_the_tours_first_stop_to_the_front():
    states = np.full((60, 12, 3), UNKNOWN, np.int8)
    states[5:55, 3:9] = FREE  # a corridor along x, walled on both sides: open at its ends
    states[5:55, (3, 8), 1] = OCCUPIED
    grid = grid_from(states)
    nav = np.zeros((60, 12), bool)
    nav[5:55, 4:8] = True
    robot = grid.column_center(np.array([12, 6]))  # near the west end, facing east
    gain = np.where(np.arange(60)[:, None] > 50, 20.0, 3.0) * np.ones((60, 12))  # more east
    view = dict(sensor_range=2.0, length_scale=6.0, robot_yaw=0.0, turn_cost=0.5)
    frontiers = cluster_frontiers(grid, states, 3)
    scored = score_frontiers(frontiers, grid, nav, robot, **view, gain_voxels=gain)
    assert len(scored) == 2 and scored[0].viewpoint[0] > robot[0]  # utility: go east
    toured = tour_first(scored, nav, grid, robot, 0.0, 0.5, 6)
    assert sorted(id(f) for f in toured) == sorted(id(f) for f in scored)
    assert toured[0].viewpoint[0] < robot[0]  # the tour: the near west end first
    with pytest.raises(ValueError, match="tour_size"):
        ExplorerConfig(goal_rule="tour", tour_size=1)
