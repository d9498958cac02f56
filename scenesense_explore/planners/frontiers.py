"""Frontiers of the running 3D map: where known free space meets unknown space.

Frontier cells are columns of the robot's height band that hold observed free voxels and no
occupied one, next (4-neighbour) to a column with no observation at all. They are clustered
by 8-connectivity; each cluster gets a viewpoint (the reachable, collision-free column nearest
its centroid), an information gain (unknown volume, floor to the gain height, in the columns
visible from the viewpoint within sensor range, by 2-D ray casting) and a path cost
(grid shortest-path length from the robot).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy import ndimage

from scenesense_explore.mapping import OCCUPIED, UNKNOWN
from scenesense_explore.planners.collision import BandGrid, known_columns


@dataclass
class Frontier:
    """One frontier cluster. Positions in world metres."""

    cells: np.ndarray  # (N, 2) column indices into the grid
    centroid: np.ndarray  # (2,) x, y
    key_lo: np.ndarray = field(default_factory=lambda: np.zeros(2, np.int64))  # grid origin key
    viewpoint: np.ndarray | None = None  # (2,) x, y
    gain: float = 0.0  # m³ of unknown space visible from the viewpoint
    cost: float = np.inf  # metres of grid path from the robot
    utility: float = 0.0
    face: np.ndarray | None = None  # (2,) what to look at from the viewpoint (None: centroid)
    retry_within: float | None = None  # given up before: only targeted from this near (m)
    in_sight: bool = True  # the viewpoint sees the frontier's middle cell

    @property
    def face_point(self) -> np.ndarray:
        return self.centroid if self.face is None else self.face

    @property
    def size(self) -> int:
        return len(self.cells)

    @property
    def standoff(self) -> float:
        """Metres from the viewpoint to the centroid (inf before scoring)."""
        if self.viewpoint is None:
            return np.inf
        return float(np.hypot(*(self.viewpoint - self.centroid)))

    @property
    def retry_allowed(self) -> bool:
        """A frontier given up before may be targeted only from a viewpoint nearer to its
        centroid than ``retry_within``."""
        return self.retry_within is None or self.standoff < self.retry_within


def frontier_mask(band: np.ndarray, swept: np.ndarray | None = None) -> np.ndarray:
    """(nx, ny) free columns with a 4-neighbour column that has never been observed."""
    known = known_columns(band, swept)
    free = known & ~(band == OCCUPIED).any(axis=2)
    unknown = ~known
    near = np.zeros_like(unknown)
    near[1:] |= unknown[:-1]
    near[:-1] |= unknown[1:]
    near[:, 1:] |= unknown[:, :-1]
    near[:, :-1] |= unknown[:, 1:]
    return free & near


def cluster_frontiers(
    grid: BandGrid,
    band: np.ndarray,
    min_size: int,
    swept: np.ndarray | None = None,
    ignored: np.ndarray | None = None,
) -> list[Frontier]:
    """Connected frontier clusters of at least ``min_size`` columns, largest first;
    ``ignored`` columns are left out."""
    mask = frontier_mask(band, swept)
    if ignored is not None:
        mask &= ~ignored
    return clusters(grid, mask, min_size)


def clusters(grid: BandGrid, mask: np.ndarray, min_size: int) -> list[Frontier]:
    """The 8-connected clusters of ``mask`` columns with at least ``min_size`` of them, as
    frontiers, largest first."""
    labels, _ = ndimage.label(mask, structure=np.ones((3, 3)))
    out = []
    for lab, where in enumerate(ndimage.find_objects(labels), start=1):
        if where is None:
            continue
        local = np.argwhere(labels[where] == lab)
        if len(local) < min_size:
            continue
        cells = local + np.array([where[0].start, where[1].start])
        centroid = grid.column_center(cells.mean(axis=0))
        out.append(Frontier(cells, centroid, grid.key_lo[:2].copy()))
    out.sort(key=lambda f: -f.size)
    return out


@numba.njit(cache=True)
def _dijkstra(free, start_i, start_j, step):  # pragma: no cover - numba
    """8-connected shortest path lengths (metres) over free cells; inf where unreachable."""
    nx, ny = free.shape
    dist = np.full((nx, ny), np.inf)
    dist[start_i, start_j] = 0.0
    heap = [(0.0, start_i, start_j)]
    diag = step * np.sqrt(2.0)
    while heap:
        d, i, j = heapq.heappop(heap)
        if d > dist[i, j]:
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if di == 0 and dj == 0:
                    continue
                a, b = i + di, j + dj
                if a < 0 or b < 0 or a >= nx or b >= ny or not free[a, b]:
                    continue
                if di != 0 and dj != 0 and not (free[i + di, j] and free[i, j + dj]):
                    continue
                nd = d + (diag if di != 0 and dj != 0 else step)
                if nd < dist[a, b]:
                    dist[a, b] = nd
                    heapq.heappush(heap, (nd, a, b))
    return dist


def path_lengths(nav: np.ndarray, start: np.ndarray, voxel_size: float) -> np.ndarray:
    """Grid path length from a start cell (clamped to the nearest navigable cell)."""
    i, j = int(start[0]), int(start[1])
    if not (0 <= i < nav.shape[0] and 0 <= j < nav.shape[1]) or not nav[i, j]:
        cand = np.argwhere(nav)
        if len(cand) == 0:
            return np.full(nav.shape, np.inf)
        i, j = cand[np.argmin(np.hypot(cand[:, 0] - i, cand[:, 1] - j))]
    return _dijkstra(nav, int(i), int(j), float(voxel_size))


@numba.njit(cache=True)
def _visible_unknown(unknown_count, blocked, ci, cj, max_cells, n_rays):  # pragma: no cover
    """Unknown voxels in columns visible from (ci, cj): rays stop at blocked columns."""
    nx, ny = blocked.shape
    seen = np.zeros((nx, ny), dtype=np.bool_)
    total = 0.0
    for r in range(n_rays):
        ang = 2.0 * np.pi * r / n_rays
        dx, dy = np.cos(ang), np.sin(ang)
        for s in range(1, 2 * max_cells):
            t = 0.5 * s
            if t > max_cells:
                break
            i = int(np.floor(ci + 0.5 + dx * t))
            j = int(np.floor(cj + 0.5 + dy * t))
            if i < 0 or j < 0 or i >= nx or j >= ny or blocked[i, j]:
                break
            if not seen[i, j]:
                seen[i, j] = True
                total += unknown_count[i, j]
    return total


def turn_to(robot_xy: np.ndarray, robot_yaw: float, xy: np.ndarray) -> float:
    """Radians the robot must turn from its heading to face ``xy``."""
    bearing = np.arctan2(xy[1] - robot_xy[1], xy[0] - robot_xy[0])
    return float(abs((bearing - robot_yaw + np.pi) % (2 * np.pi) - np.pi))


_BEYOND_DIRECTIONS = 8  # headings around a frontier's centroid tried for deeper viewpoints
_FACE_AHEAD_M = 1.0  # a viewpoint past its frontier looks this far on, away from it


@dataclass(frozen=True)
class _Scorer:
    """What one viewpoint is worth: gain, path cost and utility, from shared grids."""

    grid: BandGrid
    dist: np.ndarray
    unknown_count: np.ndarray
    blocked: np.ndarray
    max_cells: int
    robot_xy: np.ndarray
    robot_yaw: float | None
    turn_cost: float
    length_scale: float

    def __call__(self, f: Frontier, i: int, j: int) -> None:
        """Put the viewpoint at column (i, j) and score it in place."""
        xy = self.grid.column_center(np.array([i, j]))
        seen = _visible_unknown(self.unknown_count, self.blocked, i, j, self.max_cells, 48)
        turn = 0.0
        if self.robot_yaw is not None and self.turn_cost > 0:
            turn = self.turn_cost * turn_to(self.robot_xy, self.robot_yaw, xy)
        f.viewpoint, f.cost = xy, float(self.dist[i, j])
        f.gain = float(seen) * self.grid.voxel_size**3
        f.utility = f.gain * float(np.exp(-(f.cost + turn) / self.length_scale))


def score_frontiers(
    frontiers: list[Frontier],
    grid: BandGrid,
    nav: np.ndarray,
    robot_xy: np.ndarray,
    sensor_range: float,
    length_scale: float,
    is_free=None,
    robot_yaw: float | None = None,
    turn_cost: float = 0.0,
    gain_voxels: np.ndarray | None = None,
    view_blocked: np.ndarray | None = None,
    beyond: np.ndarray | None = None,
    beyond_m: tuple[float, ...] = (),
    in_sight: bool = True,
) -> list[Frontier]:
    """Fill viewpoint, gain, cost and utility = gain * exp(-(cost + turn) / length_scale) in
    place, where turn is ``turn_cost`` metres per radian the robot must turn from
    ``robot_yaw`` to face the viewpoint (a goal behind costs the time to turn round).
    ``is_free(x, y)`` (the planner's collision check) vets viewpoints. ``gain_voxels`` (nx,
    ny) replaces the count of unknown voxels per column that a view gains, and
    ``view_blocked`` the columns where views stop (observed obstacles).

    ``beyond`` (nx, ny) marks unknown columns that may hold a viewpoint past the frontier
    (space predicted free with confidence): at each distance of ``beyond_m`` from the
    centroid, in 8 headings, such a reachable column competes with the viewpoint at the
    frontier's edge, and if it is worth more the frontier's viewpoint moves there, looking
    on away from the frontier. A viewpoint is the reachable column nearest the frontier's
    centroid that ``is_free``, and with ``in_sight`` one that sees the frontier's middle cell
    if any does within sensor range. Returns the frontiers with a reachable viewpoint, best
    utility first."""
    v = grid.voxel_size
    dist = path_lengths(nav, grid.column_index(robot_xy), v)
    reach = np.isfinite(dist)
    cells = np.argwhere(reach)
    if len(cells) == 0:
        return []
    if gain_voxels is None:
        gain_voxels = (grid.states == UNKNOWN).sum(axis=2)
    blocked = (grid.states == OCCUPIED).any(axis=2) if view_blocked is None else view_blocked
    score = _Scorer(
        grid,
        dist,
        np.asarray(gain_voxels, dtype=np.float64),
        blocked,
        int(sensor_range / v),
        np.asarray(robot_xy, float),
        robot_yaw,
        turn_cost,
        length_scale,
    )
    deeper = reach & beyond if beyond is not None and len(beyond_m) else None
    scored = []
    for f in frontiers:
        at = _viewpoint_column(f, cells, blocked, score.max_cells, grid, is_free, in_sight)
        if at is None:
            continue
        i, j, sees = at
        f.in_sight = sees or not in_sight  # with the plain rule no frontier is set back
        score(f, i, j)
        if deeper is not None:
            _move_beyond(f, deeper, beyond_m, score, is_free)
        scored.append(f)
    scored.sort(key=lambda f: -f.utility)
    return scored


_VIEWPOINT_TRIES = 25  # nearest reachable columns tried when none sees the frontier


@numba.njit(cache=True)
def _first_in_sight(blocked, ti, tj, cells, start):  # pragma: no cover - numba
    """Index (from ``start``) of the first of ``cells`` with a straight line to column (ti,
    tj) that crosses no blocked column; -1 if none has."""
    for n in range(start, len(cells)):
        i0, j0 = cells[n, 0], cells[n, 1]
        steps = 2 * max(abs(ti - i0), abs(tj - j0))
        clear = True
        for s in range(1, steps):
            t = s / steps
            i = int(np.floor(i0 + 0.5 + (ti - i0) * t))
            j = int(np.floor(j0 + 0.5 + (tj - j0) * t))
            if blocked[i, j]:
                clear = False
                break
        if clear:
            return n
    return -1


def _viewpoint_column(
    f: Frontier,
    cells: np.ndarray,
    blocked: np.ndarray,
    max_cells: int,
    grid: BandGrid,
    is_free,
    in_sight: bool,
) -> tuple[int, int, bool] | None:
    """The frontier's viewpoint column and whether it sees the frontier: the collision-free
    reachable column nearest its centroid that sees its middle cell (no observed obstacle on
    the straight line between), with ``in_sight``; if none does, the nearest collision-free
    one of the few nearest. Always within sensor range of the centroid (None if there is
    none: facing the frontier from farther shows nothing). Nearest alone can put the
    viewpoint behind a wall."""
    c = grid.column_index(f.centroid)
    ti, tj = f.cells[np.argmin(np.hypot(*(f.cells - c).T))].tolist()
    d = np.hypot(cells[:, 0] - c[0], cells[:, 1] - c[1])
    order = np.argsort(d)
    near = cells[order[d[order] <= max_cells]]

    def free(i: int, j: int) -> bool:
        return is_free is None or bool(is_free(*grid.column_center(np.array([i, j]))))

    n = _first_in_sight(blocked, ti, tj, near, 0) if in_sight else -1
    while n >= 0:
        if free(*near[n]):
            return int(near[n, 0]), int(near[n, 1]), True
        n = _first_in_sight(blocked, ti, tj, near, n + 1)
    for i, j in near[:_VIEWPOINT_TRIES].tolist():
        if free(i, j):
            return i, j, False
    return None


def _move_beyond(
    f: Frontier, deeper: np.ndarray, distances: tuple[float, ...], score: _Scorer, is_free
) -> None:
    """Move the frontier's viewpoint past it, to the column of ``deeper`` that is worth most,
    if one is worth more than the viewpoint at its edge."""
    grid = score.grid
    best = (f.utility, f.viewpoint, f.cost, f.gain)
    trial = Frontier(f.cells, f.centroid, f.key_lo)
    angles = 2 * np.pi * np.arange(_BEYOND_DIRECTIONS) / _BEYOND_DIRECTIONS
    for distance in distances:
        for angle in angles:
            xy = f.centroid + distance * np.array([np.cos(angle), np.sin(angle)])
            i, j = (int(k) for k in grid.column_index(xy))
            if not (0 <= i < deeper.shape[0] and 0 <= j < deeper.shape[1]) or not deeper[i, j]:
                continue
            if is_free is not None and not is_free(*grid.column_center(np.array([i, j]))):
                continue
            score(trial, i, j)
            if trial.utility > best[0]:
                best = (trial.utility, trial.viewpoint, trial.cost, trial.gain)
    if best[1] is f.viewpoint:
        return
    f.utility, f.viewpoint, f.cost, f.gain = best
    away = f.viewpoint - f.centroid
    f.face = f.viewpoint + _FACE_AHEAD_M * away / max(float(np.hypot(*away)), 1e-9)
