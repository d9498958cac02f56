"""Numba kernels of the occupancy map: voxel traversal (Amanatides-Woo) and log-odds updates.

One scan updates each voxel at most once, as OctoMap's ``insertPointCloud`` does: voxels that
hold an endpoint are hits, every other voxel a ray passes through is a miss. Rays are
de-duplicated by endpoint voxel first (one representative ray per voxel, the first in pixel
order), then traced. The kernels are single-threaded on purpose: an OpenMP pool would make
the map unsafe in forked worker processes, and scaling out is done with processes.
"""

from __future__ import annotations

import numba
import numpy as np

MARK_HIT = np.uint8(1)  # an endpoint of a ray that met a surface
MARK_TRACED = np.uint8(2)  # a ray ending in this voxel has been chosen for tracing


@numba.njit(cache=True)
def select_rays(end_keys, is_hit, lo, marks, trace_idx):  # pragma: no cover - numba
    """Mark hit voxels and pick one ray per distinct endpoint voxel. Returns the count.
    The endpoint voxel of a max-range ray is not marked (OctoMap leaves it untouched too)."""
    n_trace = 0
    sx, sy, sz = marks.shape
    for r in range(end_keys.shape[0]):
        i = end_keys[r, 0] - lo[0]
        j = end_keys[r, 1] - lo[1]
        k = end_keys[r, 2] - lo[2]
        if i < 0 or j < 0 or k < 0 or i >= sx or j >= sy or k >= sz:
            continue
        m = marks[i, j, k]
        if is_hit[r]:
            m |= MARK_HIT
        if not (m & MARK_TRACED):
            m |= MARK_TRACED
            trace_idx[n_trace] = r
            n_trace += 1
        marks[i, j, k] = m
    return n_trace


@numba.njit(cache=True)
def trace_free(origin, ends, end_keys, trace_idx, n_trace, lo, voxel, free):  # pragma: no cover
    """Mark every voxel strictly before each ray's endpoint voxel as traversed."""
    sx, sy, sz = free.shape
    for t in range(n_trace):
        r = trace_idx[t]
        d0 = ends[r, 0] - origin[0]
        d1 = ends[r, 1] - origin[1]
        d2 = ends[r, 2] - origin[2]
        ci = int(np.floor(origin[0] / voxel))
        cj = int(np.floor(origin[1] / voxel))
        ck = int(np.floor(origin[2] / voxel))
        ei, ej, ek = end_keys[r, 0], end_keys[r, 1], end_keys[r, 2]
        si = 1 if d0 > 0 else -1
        sj = 1 if d1 > 0 else -1
        sk = 1 if d2 > 0 else -1
        inf = 1e30
        tdi = abs(voxel / d0) if d0 != 0 else inf
        tdj = abs(voxel / d1) if d1 != 0 else inf
        tdk = abs(voxel / d2) if d2 != 0 else inf
        bi = (ci + (1 if si > 0 else 0)) * voxel
        bj = (cj + (1 if sj > 0 else 0)) * voxel
        bk = (ck + (1 if sk > 0 else 0)) * voxel
        tmi = (bi - origin[0]) / d0 if d0 != 0 else inf
        tmj = (bj - origin[1]) / d1 if d1 != 0 else inf
        tmk = (bk - origin[2]) / d2 if d2 != 0 else inf
        steps = abs(ei - ci) + abs(ej - cj) + abs(ek - ck)
        for _ in range(steps + 1):
            if ci == ei and cj == ej and ck == ek:
                break
            i, j, k = ci - lo[0], cj - lo[1], ck - lo[2]
            if 0 <= i < sx and 0 <= j < sy and 0 <= k < sz:
                free[i, j, k] = 1
            if tmi < tmj and tmi < tmk:
                ci += si
                tmi += tdi
            elif tmj < tmk:
                cj += sj
                tmj += tdj
            else:
                ck += sk
                tmk += tdk


@numba.njit(cache=True)
def apply_updates(logodds, marks, free, l_hit, l_miss, l_min, l_max, new_idx):  # pragma: no cover
    """Log-odds update of every marked voxel (hits win over misses); clears the marks.
    Unknown voxels hold NaN and start from 0; the indices of those observed now are written
    to ``new_idx``. Returns (hits, misses, newly observed)."""
    hits = misses = new = 0
    sx, sy, sz = marks.shape
    for i in range(sx):
        for j in range(sy):
            for k in range(sz):
                m = marks[i, j, k] & MARK_HIT
                f = free[i, j, k]
                marks[i, j, k] = 0
                if m == 0 and f == 0:
                    continue
                v = logodds[i, j, k]
                if np.isnan(v):
                    v = 0.0
                    new_idx[new, 0], new_idx[new, 1], new_idx[new, 2] = i, j, k
                    new += 1
                if m & MARK_HIT:
                    v = min(v + l_hit, l_max)
                    hits += 1
                else:
                    v = max(v + l_miss, l_min)
                    misses += 1
                logodds[i, j, k] = v
                free[i, j, k] = 0
    return hits, misses, new


@numba.njit(cache=True)
def _rays_from_offsets(offsets, valid, origin, max_range, voxel, nudge):  # pragma: no cover
    """Endpoints (truncated at max_range; hits moved ``nudge`` metres further along the ray),
    endpoint keys, hit flags and the key bounding box (sensor included) of rays given as
    offsets from the sensor origin."""
    n = offsets.shape[0]
    ends = np.empty((n, 3))
    keys = np.empty((n, 3), dtype=np.int64)
    is_hit = np.empty(n, dtype=np.bool_)
    ox, oy, oz = origin[0], origin[1], origin[2]
    lo0 = hi0 = int(np.floor(ox / voxel))
    lo1 = hi1 = int(np.floor(oy / voxel))
    lo2 = hi2 = int(np.floor(oz / voxel))
    r = 0
    for i in range(n):
        if not valid[i]:
            continue
        x, y, z = offsets[i, 0], offsets[i, 1], offsets[i, 2]
        dist2 = x * x + y * y + z * z
        hit = dist2 <= max_range * max_range
        if not hit:
            s = max_range / np.sqrt(dist2)
            x, y, z = x * s, y * s, z * s
        elif nudge > 0.0 and dist2 > 0.0:
            s = 1.0 + nudge / np.sqrt(dist2)
            x, y, z = x * s, y * s, z * s
        x, y, z = x + ox, y + oy, z + oz
        ends[r, 0], ends[r, 1], ends[r, 2] = x, y, z
        k0 = int(np.floor(x / voxel))
        k1 = int(np.floor(y / voxel))
        k2 = int(np.floor(z / voxel))
        keys[r, 0], keys[r, 1], keys[r, 2] = k0, k1, k2
        lo0, hi0 = min(lo0, k0), max(hi0, k0)
        lo1, hi1 = min(lo1, k1), max(hi1, k1)
        lo2, hi2 = min(lo2, k2), max(hi2, k2)
        is_hit[r] = hit
        r += 1
    kmin = np.array([lo0, lo1, lo2], dtype=np.int64)
    kmax = np.array([hi0, hi1, hi2], dtype=np.int64)
    return ends[:r], keys[:r], is_hit[:r], kmin, kmax


@numba.njit(cache=True)
def _depth_offsets(depth, dirs, rot):  # pragma: no cover - numba
    """Sensor-frame-to-world offsets of every pixel with a positive finite depth."""
    h, w = depth.shape
    offsets = np.empty((h * w, 3))
    valid = np.zeros(h * w, dtype=np.bool_)
    dropped = 0
    negative = 0
    for v in range(h):
        for u in range(w):
            d = depth[v, u]
            if d != d or d == np.inf or d == -np.inf:
                dropped += 1
                continue
            if d <= 0:
                negative += d < 0
                continue
            p = v * w + u
            cx, cy, cz = dirs[p, 0] * d, dirs[p, 1] * d, dirs[p, 2] * d
            offsets[p, 0] = rot[0, 0] * cx + rot[0, 1] * cy + rot[0, 2] * cz
            offsets[p, 1] = rot[1, 0] * cx + rot[1, 1] * cy + rot[1, 2] * cz
            offsets[p, 2] = rot[2, 0] * cx + rot[2, 1] * cy + rot[2, 2] * cz
            valid[p] = True
    return offsets, valid, dropped, negative


@numba.njit(cache=True)
def depth_to_rays(depth, dirs, rot, origin, max_range, voxel, nudge):  # pragma: no cover
    """Rays of the returns of a z-depth image (see ``_rays_from_offsets``), plus the number of
    NaN/inf pixels (dropped) and of negative ones."""
    offsets, valid, dropped, negative = _depth_offsets(depth, dirs, rot)
    ends, keys, is_hit, kmin, kmax = _rays_from_offsets(
        offsets, valid, origin, max_range, voxel, nudge
    )
    return ends, keys, is_hit, kmin, kmax, dropped, negative


@numba.njit(cache=True)
def points_to_rays(points, origin, max_range, voxel, nudge):  # pragma: no cover - numba
    """As ``depth_to_rays`` for world points (N, 3); non-finite points are dropped."""
    n = points.shape[0]
    offsets = np.empty((n, 3))
    valid = np.zeros(n, dtype=np.bool_)
    dropped = 0
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            dropped += 1
            continue
        offsets[i, 0], offsets[i, 1], offsets[i, 2] = x - origin[0], y - origin[1], z - origin[2]
        valid[i] = True
    ends, keys, is_hit, kmin, kmax = _rays_from_offsets(
        offsets, valid, origin, max_range, voxel, nudge
    )
    return ends, keys, is_hit, kmin, kmax, dropped, 0


@numba.njit(cache=True)
def classify(logodds, threshold):  # pragma: no cover - numba
    """int8 states of log-odds voxels: -1 unknown (NaN), 1 above threshold, else 0."""
    flat = logodds.ravel()
    out = np.empty(flat.size, dtype=np.int8)
    for i in range(flat.size):
        v = flat[i]
        out[i] = -1 if v != v else (1 if v > threshold else 0)
    return out.reshape(logodds.shape)
