"""The perfect-knowledge reference: a coverage route planned with the whole house known.

Every report can then show a method's time as a ratio to what knowing the house allows. The
planner reads the house's ground truth from its predicted layer (the ``oracle-map`` source:
the whole truth, delivered during the initial spin) together with the running map, and plans
once:

* **Views.** Candidate poses stand on the reachable floor (cells a ``candidate_spacing``
  apart, ``yaws`` headings each). What each sees is cast through the truth with the camera's
  field of view and range (rays with no return within range see nothing, as in the map), over
  a fixed random subset of the observable voxels (``samples``: the coverage's own definition
  of observable space). A greedy set cover picks views until ``target_share`` of what any
  candidate sees is seen, counting what the map has observed already.
* **Tour.** The views are ordered as an open tour from the robot, nearest neighbour then
  2-opt, over grid shortest-path lengths through the truth's navigable columns.

It runs in the same loop and follower as every method. Each cycle the views still planned
are pruned by the same greedy cover against what the map has observed since (what the robot
saw on the way makes some views unnecessary), the rest are ordered again from the robot, and
the first one is the goal: a grid shortest path, shortened where the navigable grid allows,
ending with a turn to face the view's heading. Once the planned views are spent, views
covering all that remains visible are planned the same way; with nothing left to see the
episode ends.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from scipy import ndimage

from scenesense_explore.houses.groundtruth import GroundTruth
from scenesense_explore.mapping import OCCUPIED, UNKNOWN, OccupancyMap, PredictedLayer
from scenesense_explore.metrics.coverage import observable_mask, reachable_cells
from scenesense_explore.planners.frontiers import path_lengths
from scenesense_explore.planners.interface import Candidate, Plan, escape_point, timed
from scenesense_explore.robots import RobotSpec


@dataclass(frozen=True)
class ClairvoyantConfig:
    """The robot, the camera it plans views for, and the cover. Metres and degrees.

    The camera fields default to the default camera (``sensors.CameraConfig``: square image,
    90 degrees, 6 m, 0.9 m up); set them for another sensor. ``target_share`` 0.9 and 12
    headings were chosen on validation houses (against 0.85 and 0.95, and 8 headings): the
    last views of a 95 % cover add a long way for little, and what is seen while driving
    covers more than the views alone.
    """

    robot_radius: float = 0.2
    robot_height: float = 1.0
    safety_margin: float = 0.08  # paths keep this much more clearance than the body
    floor_clearance: float = 0.05  # the body band starts this far above the floor
    observable_height: float = 2.3  # coverage counts space up to this height
    camera_height: float = 0.9
    hfov_deg: float = 90.0
    vfov_deg: float = 90.0
    sensor_range: float = 6.0  # z-depth, as the camera's max_range
    ray_step_deg: float = 2.5  # angle between the rays a view is cast with
    target_share: float = 0.9  # of the sampled voxels any candidate view sees
    candidate_spacing: float = 0.5  # between candidate positions
    yaws: int = 12  # candidate headings per position
    samples: int = 30000  # observable voxels the cover counts (a fixed random subset)
    look_radius: float = 0.3  # a view this close is faced by turning in place

    def __post_init__(self) -> None:
        if not 0.0 < self.target_share <= 1.0:
            raise ValueError(f"target_share must lie in (0, 1], got {self.target_share}")
        if not (0 < self.hfov_deg < 180 and 0 < self.vfov_deg < 180):
            raise ValueError("hfov_deg and vfov_deg must lie in (0, 180) degrees")
        if min(self.sensor_range, self.ray_step_deg, self.candidate_spacing) <= 0:
            raise ValueError("sensor_range, ray_step_deg and candidate_spacing must be > 0")
        if self.yaws < 1 or self.samples < 1:
            raise ValueError("yaws and samples must be >= 1")

    @property
    def check_radius(self) -> float:
        return self.robot_radius + self.safety_margin


def clairvoyant_robot_settings(robot: RobotSpec) -> dict[str, Any]:
    """The planner's settings for a platform: its body."""
    return {"robot_radius": robot.radius, "robot_height": robot.height}


# ---------------------------------------------------------------------------- kernels
@numba.njit(cache=True)
def _cast_view(occ, sample_id, cam, yaw, dirs, t_max, stamp, mark, out):  # pragma: no cover
    """Sample ids seen from camera position ``cam`` (voxel units) facing ``yaw``: each ray
    (camera-frame unit ``dirs``, x ahead) walks voxels (Amanatides-Woo) until an occupied one
    within ``t_max`` (voxel units); a ray with no return sees nothing. Writes ids not yet
    stamped ``mark`` to ``out``; returns how many."""
    nx, ny, nz = occ.shape
    c, s = np.cos(yaw), np.sin(yaw)
    buf = np.empty(4 * int(t_max.max()) + 8, np.int64)
    flat = sample_id.reshape(-1)
    count = 0
    inf = np.inf
    for r in range(dirs.shape[0]):
        dx = c * dirs[r, 0] - s * dirs[r, 1]
        dy = s * dirs[r, 0] + c * dirs[r, 1]
        dz = dirs[r, 2]
        i, j, k = int(np.floor(cam[0])), int(np.floor(cam[1])), int(np.floor(cam[2]))
        si = 1 if dx > 0 else -1
        sj = 1 if dy > 0 else -1
        sk = 1 if dz > 0 else -1
        tdi = abs(1.0 / dx) if dx != 0 else inf
        tdj = abs(1.0 / dy) if dy != 0 else inf
        tdk = abs(1.0 / dz) if dz != 0 else inf
        ti = ((i + 1 - cam[0]) if dx > 0 else (cam[0] - i)) * tdi if dx != 0 else inf
        tj = ((j + 1 - cam[1]) if dy > 0 else (cam[1] - j)) * tdj if dy != 0 else inf
        tk = ((k + 1 - cam[2]) if dz > 0 else (cam[2] - k)) * tdk if dz != 0 else inf
        n, hit, t = 0, False, 0.0
        while 0 <= i < nx and 0 <= j < ny and 0 <= k < nz and t <= t_max[r]:
            buf[n] = (i * ny + j) * nz + k
            n += 1
            if occ[i, j, k]:
                hit = True
                break
            if ti < tj and ti < tk:
                t, ti, i = ti, ti + tdi, i + si
            elif tj < tk:
                t, tj, j = tj, tj + tdj, j + sj
            else:
                t, tk, k = tk, tk + tdk, k + sk
        if not hit:
            continue
        for q in range(n):
            sid = flat[buf[q]]
            if sid >= 0 and stamp[sid] != mark:
                stamp[sid] = mark
                out[count] = sid
                count += 1
    return count


@numba.njit(cache=True)
def _greedy_cover(ptr, ids, views, covered, need):  # pragma: no cover - numba
    """Greedy set cover (lazy): from ``views`` (indices into the CSR sets ``ptr``/``ids``),
    pick the view that sees most uncovered samples until ``need`` more are covered or no view
    adds any; ``covered`` is updated. Returns the picks in the order taken (ties: the
    earliest view)."""
    m = len(views)
    bound = np.empty(m, np.int64)
    for a in range(m):
        v = views[a]
        bound[a] = ptr[v + 1] - ptr[v]
    picks = np.empty(m, np.int64)
    n_picks, gained = 0, 0
    while gained < need:
        best = np.argmax(bound)
        if bound[best] <= 0:
            break
        v = views[best]
        gain = 0
        for q in range(ptr[v], ptr[v + 1]):
            gain += not covered[ids[q]]
        bound[best] = gain
        if gain < bound.max():  # stale bound: another view may now be better
            continue
        if gain == 0:
            break
        for q in range(ptr[v], ptr[v + 1]):
            covered[ids[q]] = True
        gained += gain
        bound[best] = -1
        picks[n_picks] = best
        n_picks += 1
    return picks[:n_picks]


@numba.njit(cache=True)
def _nearest_neighbour(dist):  # pragma: no cover - numba
    """Open tour from node 0 through every node, always on to the nearest unvisited one."""
    n = dist.shape[0]
    order = np.empty(n, np.int64)
    seen = np.zeros(n, np.bool_)
    order[0], seen[0] = 0, True
    for step in range(1, n):
        last, best, best_d = order[step - 1], -1, np.inf
        for b in range(n):
            if not seen[b] and (best < 0 or dist[last, b] < best_d):
                best, best_d = b, dist[last, b]
        order[step], seen[best] = best, True
    return order


@numba.njit(cache=True)
def _two_opt(order, dist):  # pragma: no cover - numba
    """Improve an open tour that starts at ``order[0]`` by 2-opt moves (reverse a stretch)
    until none shortens it."""
    n = len(order)
    order = order.copy()
    improved = True
    while improved:
        improved = False
        for a in range(1, n - 1):
            for b in range(a + 1, n):
                before = dist[order[a - 1], order[a]]
                after = dist[order[a - 1], order[b]]
                if b + 1 < n:
                    before += dist[order[b], order[b + 1]]
                    after += dist[order[a], order[b + 1]]
                if after < before - 1e-9:
                    order[a : b + 1] = order[a : b + 1][::-1].copy()
                    improved = True
    return order


def open_tour(dist: np.ndarray) -> np.ndarray:
    """Order of the nodes of an open tour from node 0 (``dist``: (n, n) path lengths):
    nearest neighbour, then 2-opt."""
    dist = np.ascontiguousarray(dist, np.float64)
    if len(dist) < 3:
        return np.arange(len(dist))
    return _two_opt(_nearest_neighbour(dist), dist)


def tour_length(order: np.ndarray, dist: np.ndarray) -> float:
    """Length of the open tour visiting the nodes in ``order``."""
    order = np.asarray(order)
    return float(dist[order[:-1], order[1:]].sum())


@numba.njit(cache=True)
def _descend(lengths, nav, i, j, step):  # pragma: no cover - numba
    """Cells of a shortest grid path from (i, j) down ``lengths`` (a Dijkstra map) to its
    zero, with the Dijkstra's moves (no diagonal past a blocked side)."""
    nx, ny = lengths.shape
    cells = [(i, j)]
    diag = step * np.sqrt(2.0)
    while lengths[i, j] > 0:
        best, bi, bj = lengths[i, j], -1, -1
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di == 0 and dj == 0) or a < 0 or b < 0 or a >= nx or b >= ny:
                    continue
                if di != 0 and dj != 0 and not (nav[i + di, j] and nav[i, j + dj]):
                    continue
                through = lengths[a, b] + (diag if di != 0 and dj != 0 else step)
                if lengths[a, b] < lengths[i, j] and through < best + 1e-6 * step:
                    best, bi, bj = through, a, b
        if bi < 0:
            break
        i, j = bi, bj
        cells.append((i, j))
    return cells


@numba.njit(cache=True)
def _line_clear(nav, a, b):  # pragma: no cover - numba
    """Every cell a straight segment between cell centres ``a`` and ``b`` crosses (sampled
    every quarter cell) is navigable."""
    n = int(4 * max(abs(b[0] - a[0]), abs(b[1] - a[1]))) + 1
    for s in range(n + 1):
        f = s / n
        x = a[0] + f * (b[0] - a[0]) + 0.5
        y = a[1] + f * (b[1] - a[1]) + 0.5
        if not nav[int(np.floor(x)), int(np.floor(y))]:
            return False
    return True


@numba.njit(cache=True)
def _shorten(nav, cells):  # pragma: no cover - numba
    """The path's corners: from each kept cell, on to the furthest later cell in a straight
    clear line."""
    keep = [0]
    a, n = 0, len(cells)
    while a < n - 1:
        b = a + 1
        while b + 1 < n and _line_clear(nav, cells[a], cells[b + 1]):
            b += 1
        keep.append(b)
        a = b
    return np.array(keep, np.int64)


# ---------------------------------------------------------------------------- the planner
@dataclass(frozen=True)
class Truth:
    """The house's ground truth as the planner sees it, with what planning needs of it."""

    gt: GroundTruth
    key_lo: np.ndarray  # (3,) key of voxel (0, 0, 0)
    nav: np.ndarray  # (nx, ny) reachable columns the check cylinder clears, half a column spare
    sample_keys: np.ndarray  # (S, 3) keys of the observable voxels the cover counts


@dataclass(frozen=True)
class Views:
    """Candidate poses (x, y, yaw) and what each sees (CSR: ``ptr``, ``ids`` of samples)."""

    poses: np.ndarray  # (P, 3)
    cells: np.ndarray  # (P, 2) nav cells of the positions
    ptr: np.ndarray  # (P + 1,)
    ids: np.ndarray  # sample ids

    def seen_by_any(self, n_samples: int) -> np.ndarray:
        mask = np.zeros(n_samples, bool)
        mask[self.ids] = True
        return mask


class ClairvoyantPlanner:
    """Covers the house along a tour of views planned from its ground truth."""

    def __init__(self, config: ClairvoyantConfig | None = None) -> None:
        self.config = config or ClairvoyantConfig()
        self.truth: Truth | None = None
        self.views: Views | None = None
        self.visible: np.ndarray | None = None  # the samples some candidate view sees
        self.planned: list[int] = []  # candidate indices of the views still to visit
        self.goal_share = self.config.target_share
        self._lengths: dict[int, np.ndarray] = {}  # view -> grid path lengths from it
        self._layer: int | None = None  # id of the layer the truth was read from
        self.build_s = 0.0  # wall-clock seconds the route took to plan

    @classmethod
    def from_settings(cls, **settings: Any) -> ClairvoyantPlanner:
        names = {f.name for f in dataclasses.fields(ClairvoyantConfig)}
        unknown = set(settings) - names
        if unknown:
            raise ValueError(
                f"unknown ClairvoyantPlanner settings {sorted(unknown)}; valid: {sorted(names)}"
            )
        return cls(ClairvoyantConfig(**settings))

    # ------------------------------------------------------------------ planning once
    def know(self, occ_map: OccupancyMap, layer: PredictedLayer, pose: np.ndarray) -> None:
        """Read the truth (the layer where it holds the truth, the map where the map has
        observed), cast every candidate view, and plan the views that cover the target."""
        t0 = time.perf_counter()
        self.truth = self._read_truth(occ_map, layer, pose)
        self.views = self._cast_candidates()
        self.visible = self.views.seen_by_any(len(self.truth.sample_keys))
        self._lengths.clear()
        self.goal_share = self.config.target_share
        seen = self.seen(occ_map)
        everything = np.arange(len(self.views.poses), dtype=np.int64)
        self.planned = self._cover(everything, seen)
        self._layer = id(layer)
        self.build_s = time.perf_counter() - t0

    def _read_truth(self, occ_map: OccupancyMap, layer: PredictedLayer, pose: np.ndarray) -> Truth:
        cfg = self.config
        v = layer.voxel_size
        key_lo, shape = layer.lo.copy(), layer.shape
        prob = layer.probability
        observed = occ_map.crop_keys(key_lo, shape)
        occ = np.where(np.isfinite(prob), prob >= 0.5, observed == OCCUPIED)
        gt = GroundTruth(occ, key_lo * v, v)
        reachable = reachable_cells(gt, pose[:2], cfg.robot_radius, cfg.robot_height)
        observable, _ = observable_mask(gt, cfg.observable_height, reachable)
        flat = np.flatnonzero(observable)
        rng = np.random.default_rng(0)
        if len(flat) > cfg.samples:
            flat = np.sort(rng.choice(flat, cfg.samples, replace=False))
        sample_keys = np.column_stack(np.unravel_index(flat, shape)) + key_lo
        k0 = int(np.floor(cfg.floor_clearance / v)) - int(key_lo[2])
        k1 = int(np.ceil(cfg.robot_height / v)) - int(key_lo[2])
        band = occ[:, :, k0:k1]
        clearance = ndimage.distance_transform_edt(~band.any(axis=2)) * v
        nav = (clearance > cfg.check_radius + v / 2) & occ[:, :, gt.floor_layer]
        labels, _ = ndimage.label(nav)
        cell = self._nearest(np.argwhere(nav), gt.index_of(np.r_[pose[:2], 0.0])[:2])
        nav = labels == labels[cell[0], cell[1]] if cell is not None else nav
        return Truth(gt, key_lo, nav, sample_keys)

    @staticmethod
    def _nearest(cells: np.ndarray, ij: np.ndarray) -> np.ndarray | None:
        if not len(cells):
            return None
        return cells[np.argmin(np.hypot(*(cells - ij).T))]

    def _candidate_cells(self) -> np.ndarray:
        """Navigable cells no closer than ``candidate_spacing`` to each other, in raster
        order (so narrow passages get candidates too)."""
        nav = self.truth.nav
        r = int(np.ceil(self.config.candidate_spacing / self.truth.gt.voxel_size)) - 1
        taken = np.zeros_like(nav)
        keep = []
        for i, j in np.argwhere(nav):
            if taken[i, j]:
                continue
            keep.append((i, j))
            taken[max(i - r, 0) : i + r + 1, max(j - r, 0) : j + r + 1] = True
        return np.array(keep, np.int64).reshape(-1, 2)

    def _rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame unit ray directions of a pinhole with the configured field of view,
        and how far each may reach (voxel units) within the z-depth range."""
        cfg = self.config
        half_h, half_v = np.radians(cfg.hfov_deg) / 2, np.radians(cfg.vfov_deg) / 2
        step = np.radians(cfg.ray_step_deg)
        az = np.linspace(-half_h, half_h, int(np.ceil(2 * half_h / step)) + 1)
        el = np.linspace(-half_v, half_v, int(np.ceil(2 * half_v / step)) + 1)
        u, w = np.meshgrid(np.tan(az), np.tan(el), indexing="ij")
        d = np.stack([np.ones_like(u), u, w], axis=-1).reshape(-1, 3)
        norm = np.linalg.norm(d, axis=1)
        return d / norm[:, None], cfg.sensor_range * norm / self.truth.gt.voxel_size

    def _cast_candidates(self) -> Views:
        cfg, truth = self.config, self.truth
        gt = truth.gt
        v = gt.voxel_size
        cells = self._candidate_cells()
        sample_id = np.full(gt.shape, -1, np.int32)
        idx = truth.sample_keys - truth.key_lo
        sample_id[idx[:, 0], idx[:, 1], idx[:, 2]] = np.arange(len(idx), dtype=np.int32)
        dirs, t_max = self._rays()
        yaws = 2 * np.pi * np.arange(cfg.yaws) / cfg.yaws
        stamp = np.zeros(len(idx), np.int64)
        out = np.empty(len(idx), np.int64)
        cam_z = (cfg.camera_height - gt.origin[2]) / v
        poses, view_cells, sets = [], [], []
        for i, j in cells:
            cam = np.array([i + 0.5, j + 0.5, cam_z])
            for yaw in yaws:
                mark = len(poses) + 1
                n = _cast_view(gt.occupancy, sample_id, cam, yaw, dirs, t_max, stamp, mark, out)
                poses.append((gt.origin[0] + cam[0] * v, gt.origin[1] + cam[1] * v, yaw))
                view_cells.append((i, j))
                sets.append(out[:n].copy())
        ptr = np.zeros(len(sets) + 1, np.int64)
        ptr[1:] = np.cumsum([len(s) for s in sets])
        ids = np.concatenate(sets) if sets else np.zeros(0, np.int64)
        return Views(np.array(poses).reshape(-1, 3), np.array(view_cells).reshape(-1, 2), ptr, ids)

    # ------------------------------------------------------------------ each cycle
    def seen(self, occ_map: OccupancyMap) -> np.ndarray:
        """Which sampled voxels the map has observed."""
        return occ_map.state_of_keys(self.truth.sample_keys) != UNKNOWN

    def _cover(self, views: np.ndarray, seen: np.ndarray) -> list[int]:
        """The views (of ``views``) the greedy cover takes to see ``goal_share`` of what any
        candidate sees, given what is ``seen``."""
        visible = self.visible
        covered = seen | ~visible
        need = int(np.ceil(self.goal_share * visible.sum())) - int((seen & visible).sum())
        if need <= 0 or not len(views):
            return []
        picks = _greedy_cover(self.views.ptr, self.views.ids, views, covered, need)
        return [int(views[p]) for p in picks]

    def refresh(self, occ_map: OccupancyMap) -> None:
        """Drop the planned views that what the map has observed made unnecessary; once
        they are spent, plan views that cover all that any candidate still sees."""
        seen = self.seen(occ_map)
        self.planned = self._cover(np.array(self.planned, np.int64), seen)
        if not self.planned and self.goal_share < 1.0:
            self.goal_share = 1.0
            everything = np.arange(len(self.views.poses), dtype=np.int64)
            self.planned = self._cover(everything, seen)

    def lengths(self, view: int) -> np.ndarray:
        """Grid path lengths (m) from the view's position over the navigable columns."""
        if view not in self._lengths:
            cell = self.views.cells[view]
            self._lengths[view] = path_lengths(self.truth.nav, cell, self.truth.gt.voxel_size)
        return self._lengths[view]

    def robot_cell(self, xy: np.ndarray) -> np.ndarray | None:
        """The navigable cell the robot starts its path from: its own, or the nearest."""
        gt, nav = self.truth.gt, self.truth.nav
        ij = gt.index_of(np.r_[xy, 0.0])[:2]
        if 0 <= ij[0] < nav.shape[0] and 0 <= ij[1] < nav.shape[1] and nav[ij[0], ij[1]]:
            return ij
        return self._nearest(np.argwhere(nav), ij)

    def order(self, start: np.ndarray) -> list[int]:
        """The planned views as an open tour from the robot's cell ``start``."""
        views = self.planned
        dist = np.zeros((len(views) + 1, len(views) + 1))
        for a, view in enumerate(views, start=1):
            lengths = self.lengths(view)
            dist[a, 0] = dist[0, a] = lengths[start[0], start[1]]
            for b, other in enumerate(views, start=1):
                dist[b, a] = lengths[tuple(self.views.cells[other])]
        return [views[n - 1] for n in open_tour(dist)[1:]]

    def path_to(self, view: int, xy: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Polyline (m) from the robot to the view: the grid shortest path, shortened (from
        the robot's own cell centre where the straight start leaves the navigable grid)."""
        gt, nav = self.truth.gt, self.truth.nav
        cells = _descend(self.lengths(view), nav, int(start[0]), int(start[1]), gt.voxel_size)
        cells = np.array(cells, np.int64)
        corners = gt.origin[:2] + (cells[_shorten(nav, cells)] + 0.5) * gt.voxel_size
        path = np.vstack([xy, corners[1:]]) if len(corners) > 1 else np.vstack([xy, corners])
        return path if self.on_grid(path) else np.vstack([xy, corners])

    def on_grid(self, path: np.ndarray) -> bool:
        """Every point of the polyline (sampled every quarter column) lies over a navigable
        column: the check cylinder, with half a column to spare at column centres, is clear
        of the truth's obstacles."""
        gt, nav = self.truth.gt, self.truth.nav
        v = gt.voxel_size
        path = np.asarray(path, float).reshape(-1, 2)
        steps = np.maximum(np.ceil(np.hypot(*np.diff(path, axis=0).T) / (v / 4)), 1).astype(int)
        points = [path[:1]]
        for a, b, n in zip(path[:-1], path[1:], steps, strict=True):
            points.append(a + np.outer(np.arange(1, n + 1) / n, b - a))
        idx = np.floor((np.vstack(points) - gt.origin[:2]) / v).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < nav.shape), axis=1)
        return bool(inside.all() and nav[idx[:, 0], idx[:, 1]].all())

    def plan(self, occ_map: OccupancyMap, pose: np.ndarray, prior: Any = None) -> Plan:
        """The path to the first view of the tour through the views still needed. Until the
        layer holds the house (``prior``: the ``oracle-map`` layer), there is nothing to plan
        from: ``no_path``."""
        t0 = time.perf_counter()
        if isinstance(prior, PredictedLayer) and len(prior) and id(prior) != self._layer:
            self.know(occ_map, prior, pose)
        if self.truth is None:
            return timed(Plan("no_path"), t0)
        xy = np.asarray(pose[:2], float)
        if not self.on_grid(xy[None]):
            escape = escape_point(xy, lambda p: bool(self.on_grid(p[None])))
            if escape is None:
                return timed(Plan("start_in_collision"), t0)
            return timed(Plan("escape", np.stack([xy, escape])), t0)
        self.refresh(occ_map)
        start = self.robot_cell(xy)
        if not self.planned or start is None:
            return timed(Plan("no_frontiers"), t0)
        order = self.order(start)
        candidates = [Candidate(self.views.poses[w, :2], 1.0, self.face(w)) for w in order]
        view = order[0]
        goal = self.views.poses[view, :2]
        common = dict(face=self.face(view), utility=1.0, candidates=candidates, detail=view)
        if np.hypot(*(goal - xy)) <= self.config.look_radius:
            return timed(Plan("ok", xy[None], goal=xy, look_on_arrival=True, **common), t0)
        path = self.path_to(view, xy, start)
        return timed(Plan("ok", path, goal=goal, look_on_arrival=True, **common), t0)

    def face(self, view: int) -> np.ndarray:
        """The point a metre ahead of the view along its heading."""
        x, y, yaw = self.views.poses[view]
        return np.array([x + np.cos(yaw), y + np.sin(yaw)])

    def still_valid(self, occ_map: OccupancyMap, pose: np.ndarray, plan: Plan) -> bool:
        """The rest of the path stays over navigable columns of the truth (``on_grid``)."""
        if plan.path is None or len(plan.path) < 2 or self.truth is None:
            return True
        return self.on_grid(plan.path)

    def goal_still_open(self, occ_map: OccupancyMap, plan: Plan) -> bool:
        """The plan's view is still needed."""
        if plan.detail is None or self.truth is None:
            return True
        self.refresh(occ_map)
        return plan.detail in self.planned

    def arrived(self, plan: Plan, occ_map: OccupancyMap) -> None:
        """The robot faces the view: it is done."""
        if plan.detail in self.planned:
            self.planned.remove(plan.detail)
