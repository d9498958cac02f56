"""A speed law bounded by trusted space: how far along its path a robot may count on being
able to stop, and the speed that lets it stop there.

What a method *plans* through and what it *trusts for stopping* are separate choices. A
method that plans through unknown space but trusts only observed free space for stopping
(``safe-optimistic``, as FASTER keeps a back-up trajectory in known free space) drives only
as fast as lets it brake, after its response time, before the first place along the rest of
its path where its body, in its height band, would meet space it does not trust. A
prediction method may trust, beyond observed free space, the never-observed columns its
predicted layer calls free: those whose highest predicted probability in the band lies below
a threshold (``"predicted"`` trust).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from scenesense_explore.mapping import OCCUPIED, UNKNOWN, Costmap2D, OccupancyMap
from scenesense_explore.robots import RobotSpec

# observed free only; observed free plus unobserved space its predicted layer calls free;
# observed free plus unknown
TRUSTS = ("observed", "predicted", "unknown")


def stop_speed(distance_m: float, robot: RobotSpec, delay_s: float = 0.0) -> float:
    """The highest speed (m/s) from which the robot stops within ``distance_m``: travelling
    ``response_time + delay_s`` at that speed, then braking at ``braking_decel``."""
    if distance_m <= 0:
        return 0.0
    t, a = robot.response_time + delay_s, robot.braking_decel
    return float(a * (math.sqrt(t * t + 2.0 * distance_m / a) - t))


@functools.lru_cache(maxsize=8)
def _disk_offsets(radius_cells: float) -> np.ndarray:
    """Cell offsets within ``radius_cells`` of a cell (one body's footprint, reused)."""
    n = math.ceil(radius_cells)
    i, j = np.mgrid[-n : n + 1, -n : n + 1]
    keep = np.hypot(i, j) <= radius_cells
    return np.column_stack([i[keep], j[keep]])


def trusted_length(
    occ_map: OccupancyMap,
    path: np.ndarray,
    robot: RobotSpec,
    trust: str,
    clearance: float,
    margin: float,
    horizon_m: float,
    predicted: Costmap2D | None = None,
    free_below: float = 0.5,
) -> float:
    """Metres along ``path`` (from its first point) before the robot's body (its radius plus
    ``margin``, from ``clearance`` to ``clearance + height`` above the floor) would first
    touch an observed occupied voxel or, under ``"observed"`` trust, a column of its band
    that has never been observed (the conservative policy's obstacle), or under
    ``"predicted"`` trust such a column unless ``predicted`` (the layer's band costmap) gives
    it a probability below ``free_below``; ``inf`` when nothing untrusted lies within
    ``horizon_m`` of path (where the path ends, the follower stops)."""
    if trust not in TRUSTS:
        raise ValueError(f"trust must be one of {TRUSTS}, got {trust!r}")
    if not 0.0 < free_below <= 1.0:
        raise ValueError(f"free_below must lie in (0, 1], got {free_below}")
    path = np.asarray(path, float).reshape(-1, 2)
    if horizon_m <= 0:
        return 0.0
    if len(path) < 2:
        path = np.vstack([path[:1], path[:1]])
    v = occ_map.voxel_size
    steps = np.hypot(*np.diff(path, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    end = min(float(arc[-1]), horizon_m)
    along = np.arange(0.0, end + 1e-9, v / 2)
    xy = np.column_stack([np.interp(along, arc, path[:, k]) for k in (0, 1)])
    reach = robot.radius + margin + v / 2
    pad = math.ceil(reach / v) + 1
    cells = np.floor(xy / v).astype(np.int64)
    lo = cells.min(axis=0) - pad
    k0 = math.floor(clearance / v)
    k1 = math.ceil((clearance + robot.height) / v)
    shape = (*(cells.max(axis=0) + pad - lo + 1), max(k1 - k0, 1))
    band = occ_map.crop_keys(np.array([lo[0], lo[1], k0]), tuple(int(d) for d in shape))
    blocked = (band == OCCUPIED).any(axis=2)
    if trust != "unknown":
        unobserved = (band == UNKNOWN).all(axis=2)
        if trust == "predicted" and predicted is not None:
            unobserved &= ~(predicted.window(lo, shape[:2]) < free_below)  # NaN: not free
        blocked |= unobserved
    disk = _disk_offsets(reach / v)
    idx = (cells - lo)[:, None, :] + disk[None, :, :]
    hit = blocked[idx[..., 0], idx[..., 1]].any(axis=1)
    if not hit.any():
        return math.inf
    return float(along[int(np.argmax(hit))])
