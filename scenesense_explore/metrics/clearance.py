"""Body clearance: how close the robot's disc came to the true obstacles, in metres."""

from __future__ import annotations

import numpy as np

_CHUNK_ELEMENTS = 250_000  # position-box pairs per block: small enough to stay in cache (~2 MB)


def body_clearance(
    xy: np.ndarray, box_lo: np.ndarray, box_hi: np.ndarray, radius: float
) -> np.ndarray:
    """(T,) gap in metres between a disc of ``radius`` metres at each of the (T, 2) positions
    ``xy`` and the nearest of the axis-aligned boxes with (N, 2) min/max corners ``box_lo`` and
    ``box_hi``.

    The gap is the planar point-to-box distance (0 inside a box) minus ``radius``, so it is
    negative when the body overlaps a box and ``-radius`` when its centre is inside one. With no
    boxes every gap is ``inf``. Work is done in blocks of at most ``_CHUNK_ELEMENTS`` position-box
    pairs so that long episodes in cluttered houses stay cheap in memory.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    lo = np.asarray(box_lo, dtype=float).reshape(-1, 2)
    hi = np.asarray(box_hi, dtype=float).reshape(-1, 2)
    if lo.shape != hi.shape:
        raise ValueError(f"box_lo {lo.shape} and box_hi {hi.shape} must have the same shape")
    if np.any(lo > hi):
        raise ValueError("every box needs box_lo <= box_hi on both axes")
    n_pos, n_box = len(xy), len(lo)
    best = np.full(n_pos, np.inf)  # squared planar distance to the nearest box so far
    if n_pos == 0 or n_box == 0:
        return best - radius
    box_step = min(n_box, _CHUNK_ELEMENTS)
    pos_step = max(1, _CHUNK_ELEMENTS // box_step)
    for b0 in range(0, n_box, box_step):
        blo, bhi = lo[b0 : b0 + box_step], hi[b0 : b0 + box_step]
        for p0 in range(0, n_pos, pos_step):
            x, y = xy[p0 : p0 + pos_step, :1], xy[p0 : p0 + pos_step, 1:]  # (c, 1) against (b,)
            dx = np.maximum(np.maximum(blo[:, 0] - x, x - bhi[:, 0]), 0.0)  # 0 inside the span
            dy = np.maximum(np.maximum(blo[:, 1] - y, y - bhi[:, 1]), 0.0)
            d2 = (dx * dx + dy * dy).min(axis=1)
            np.minimum(best[p0 : p0 + pos_step], d2, out=best[p0 : p0 + pos_step])
    return np.sqrt(best) - radius
