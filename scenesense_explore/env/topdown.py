"""Top-down pictures of an exploration: map states, robot, trajectory, frontiers, predictions."""

from __future__ import annotations

import itertools

import numpy as np

from scenesense_explore.mapping.occupancy import FREE, OCCUPIED, OccupancyMap, column_states

COLORS = {
    "unknown": (200, 200, 200),
    "free": (255, 255, 255),
    "occupied": (40, 40, 48),
    "predicted": (245, 150, 40),
    "frontier": (40, 110, 230),
    "trajectory": (220, 40, 40),
    "robot": (30, 160, 60),
    "goal": (170, 40, 200),
    "path": (200, 120, 230),
    "truth": (150, 150, 162),  # true obstacles not yet seen, drawn faintly
}


def map_picture(
    occ_map: OccupancyMap,
    bounds_xy: np.ndarray,
    band: tuple[float, float] = (0.0, 1.0),
    pixels_per_voxel: int = 4,
    trajectory: np.ndarray | None = None,
    pose: np.ndarray | None = None,
    robot_radius: float = 0.2,
    frontiers: np.ndarray | None = None,
    predicted: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    predicted_vote: np.ndarray | None = None,
    path: np.ndarray | None = None,
    truth: np.ndarray | None = None,
) -> np.ndarray:
    """(H, W, 3) uint8 picture of the map over ``bounds_xy`` ((2, 2): min and max x, y).

    A column is occupied if any voxel in the height ``band`` (metres) is occupied, free if
    any is free, unknown otherwise. ``frontiers``, ``predicted`` and ``truth`` (true
    obstacle columns, drawn faintly where the map is unknown) are (N, 2) world points;
    ``predicted_vote`` (N,) shades the predicted columns from unknown (0) to full (1); row 0
    is the largest y so the picture reads like a map.
    """
    v = occ_map.voxel_size
    k0 = np.floor(np.array([bounds_xy[0][0], bounds_xy[0][1], band[0]]) / v).astype(np.int64)
    k1 = np.floor(np.array([bounds_xy[1][0], bounds_xy[1][1], band[1]]) / v).astype(np.int64)
    states = occ_map.crop_keys(k0, tuple(int(n) for n in k1 - k0 + 1))
    columns = column_states(states)
    img = np.empty((*columns.shape, 3), dtype=np.uint8)
    img[:] = COLORS["unknown"]

    def cells(points):
        idx = np.floor(np.asarray(points)[:, :2] / v).astype(np.int64) - k0[:2]
        ok = np.all((idx >= 0) & (idx < columns.shape), axis=1)
        return idx[ok, 0], idx[ok, 1], ok

    if truth is not None and len(truth):
        i, j, _ = cells(truth)
        img[i, j] = COLORS["truth"]
    img[columns == FREE] = COLORS["free"]
    if predicted is not None and len(predicted):
        i, j, ok = cells(predicted)
        if predicted_vote is None:
            img[i, j] = COLORS["predicted"]
        else:
            vote = np.clip(np.asarray(predicted_vote, float)[ok], 0, 1)[:, None]
            shade = (1 - vote) * np.array(COLORS["unknown"]) + vote * np.array(COLORS["predicted"])
            img[i, j] = shade.astype(np.uint8)
    img[columns == OCCUPIED] = COLORS["occupied"]
    img = np.repeat(np.repeat(img, pixels_per_voxel, 0), pixels_per_voxel, 1)
    scale = pixels_per_voxel / v
    origin = k0[:2] * v

    def to_px(points):
        return (np.asarray(points)[..., :2] - origin) * scale

    def disk(center, radius_px, color):
        cx, cy = center
        r = int(np.ceil(radius_px))
        xs = np.arange(int(cx) - r, int(cx) + r + 1)
        ys = np.arange(int(cy) - r, int(cy) + r + 1)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        inside = ((gx - cx) ** 2 + (gy - cy) ** 2 <= radius_px**2) & (gx >= 0) & (gy >= 0)
        inside &= (gx < img.shape[0]) & (gy < img.shape[1])
        img[gx[inside], gy[inside]] = color

    def polyline(points, color):
        pts = to_px(points)
        for a, b in itertools.pairwise(pts):
            n = int(np.ceil(np.abs(b - a).max())) + 1
            line = np.rint(a + np.linspace(0, 1, n)[:, None] * (b - a)).astype(int)
            ok = np.all((line >= 0) & (line < img.shape[:2]), axis=1)
            img[line[ok, 0], line[ok, 1]] = color

    if frontiers is not None:
        for p in to_px(frontiers):
            disk(p, max(1.5, pixels_per_voxel / 2), COLORS["frontier"])
    if path is not None and len(path) > 1:
        polyline(path, COLORS["path"])
    if trajectory is not None and len(trajectory) > 1:
        polyline(trajectory, COLORS["trajectory"])
    if goal is not None:
        disk(to_px(goal), 2.5 * pixels_per_voxel / 2, COLORS["goal"])
    if pose is not None:
        center = to_px(pose)
        disk(center, robot_radius * scale, COLORS["robot"])
        tip = np.asarray(pose[:2]) + robot_radius * 1.6 * np.array(
            [np.cos(pose[2]), np.sin(pose[2])]
        )
        polyline(np.stack([pose[:2], tip]), COLORS["robot"])
    return np.ascontiguousarray(np.transpose(img, (1, 0, 2))[::-1])
