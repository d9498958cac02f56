"""Numba kernels of the occupancy map: voxel traversal (Amanatides-Woo) and log-odds updates.

One scan updates each voxel at most once, as OctoMap's ``insertPointCloud`` does: voxels that
hold an endpoint are hits, every other voxel a ray passes through is a miss. Rays are
de-duplicated by endpoint voxel first (one representative ray per voxel, the first in pixel
order), then traced. The kernels are single-threaded on purpose: an OpenMP pool would make
the map unsafe in forked worker processes, and on this project's 2-core machine a parallel
region within a step cost more than it saved (spinning workers took a core from Open3D's ray
cast; sleeping ones took about 0.1 ms to wake). Scaling out is done with processes.
"""

from __future__ import annotations

import numba
import numpy as np

MARK_HIT = np.uint8(1)  # an endpoint of a ray that met a surface
MARK_TRACED = np.uint8(2)  # a ray ending in this voxel has been chosen for tracing


@numba.njit(cache=True)
def select_rays(end_keys, is_hit, lo, marks, trace_idx):  # pragma: no cover - numba
    """Mark hit voxels and pick one ray per distinct endpoint voxel (keys (3, N), one row per
    axis). Returns the count.
    The endpoint voxel of a max-range ray is not marked (OctoMap leaves it untouched too)."""
    n_trace = 0
    sx, sy, sz = marks.shape
    for r in range(end_keys.shape[1]):
        i = end_keys[0, r] - lo[0]
        j = end_keys[1, r] - lo[1]
        k = end_keys[2, r] - lo[2]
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


@numba.njit(cache=True, inline="always")
def _most_steps_first(a, b):  # pragma: no cover - numba
    return (b, a) if b[0] > a[0] else (a, b)


@numba.njit(cache=True)
def trace_free(origin, ends, end_keys, trace_idx, n_trace, lo, voxel, free):  # pragma: no cover
    """Mark every voxel strictly before each ray's endpoint voxel as traversed.

    An axis whose last step towards the endpoint voxel is taken is closed (its next crossing
    set to infinity), so the walk takes exactly the L1 distance in steps, never leaves the
    box spanned by its two voxels, and ends in the endpoint voxel even where rounding would
    have stepped past it: no bounds or end tests in the inner loop. (Where a ray meets a voxel
    edge exactly, either neighbour is a voxel it touches.)"""
    sx, sy, sz = free.shape
    flat = free.reshape(-1)
    inf = np.inf
    ci0 = int(np.floor(origin[0] / voxel))
    cj0 = int(np.floor(origin[1] / voxel))
    ck0 = int(np.floor(origin[2] / voxel))
    start = ((ci0 - lo[0]) * sy + (cj0 - lo[1])) * sz + (ck0 - lo[2])
    for t in range(n_trace):
        r = trace_idx[t]
        d0 = ends[r, 0] - origin[0]
        d1 = ends[r, 1] - origin[1]
        d2 = ends[r, 2] - origin[2]
        ni = end_keys[0, r] - ci0
        nj = end_keys[1, r] - cj0
        nk = end_keys[2, r] - ck0
        si = sy * sz if ni > 0 else -sy * sz
        sj = sz if nj > 0 else -sz
        sk = 1 if nk > 0 else -1
        ni, nj, nk = abs(ni), abs(nj), abs(nk)
        tdi = abs(voxel / d0) if d0 != 0 else inf
        tdj = abs(voxel / d1) if d1 != 0 else inf
        tdk = abs(voxel / d2) if d2 != 0 else inf
        tmi = ((ci0 + (1 if d0 > 0 else 0)) * voxel - origin[0]) / d0 if ni else inf
        tmj = ((cj0 + (1 if d1 > 0 else 0)) * voxel - origin[1]) / d1 if nj else inf
        tmk = ((ck0 + (1 if d2 > 0 else 0)) * voxel - origin[2]) / d2 if nk else inf
        # the axis with most steps goes first, where the first test is the one that passes
        a, b, c = (ni, si, tdi, tmi), (nj, sj, tdj, tmj), (nk, sk, tdk, tmk)
        a, b = _most_steps_first(a, b)
        b, c = _most_steps_first(b, c)
        a, b = _most_steps_first(a, b)
        (ni, si, tdi, tmi), (nj, sj, tdj, tmj), (nk, sk, tdk, tmk) = a, b, c
        idx = start
        for _ in range(ni + nj + nk):
            flat[idx] = 1
            if tmi < tmj and tmi < tmk:
                idx += si
                ni -= 1
                tmi = tmi + tdi if ni else inf
            elif tmj < tmk:
                idx += sj
                nj -= 1
                tmj = tmj + tdj if nj else inf
            else:
                idx += sk
                nk -= 1
                tmk = tmk + tdk if nk else inf


@numba.njit(cache=True)
def apply_updates(logodds, state, marks, free, params, new_idx):  # pragma: no cover - numba
    """Log-odds update of every voxel marked in one scan's scratch ``marks`` and ``free``
    blocks (hits win over misses), and of its int8 state (1 above the threshold, else 0).
    ``params`` are the log-odds of a hit, of a miss, the clamps and the float32 threshold.
    Unknown voxels hold NaN and start from 0; the indices of those observed now are written
    to ``new_idx``. Returns (hits, misses, newly observed)."""
    l_hit, l_miss, l_min, l_max, threshold = params
    hits = misses = new = 0
    sx, sy, sz = marks.shape
    for i in range(sx):
        for j in range(sy):
            for k in range(sz):
                m = marks[i, j, k] & MARK_HIT
                f = free[i, j, k]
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
                stored = np.float32(v)
                logodds[i, j, k] = stored
                state[i, j, k] = 1 if stored > threshold else 0
    return hits, misses, new


@numba.njit(cache=True)
def insert_scan(  # pragma: no cover - numba
    origin, ends, end_keys, is_hit, kmin, kmax, voxel, logodds, state, lo, params
):
    """One scan into a log-odds block and its state block, whose first voxel has key ``lo``:
    select, trace, update (``params`` as for ``apply_updates``). Returns (rays traced, hits,
    misses, newly observed, their keys), or a trace count of -1, with the blocks untouched,
    when they do not hold keys kmin..kmax."""
    for a in range(3):
        if kmin[a] < lo[a] or kmax[a] >= lo[a] + logodds.shape[a]:
            return -1, 0, 0, 0, np.empty((0, 3), dtype=np.int64)  # the block must grow first
    shape = (kmax[0] - kmin[0] + 1, kmax[1] - kmin[1] + 1, kmax[2] - kmin[2] + 1)
    marks = np.zeros(shape, dtype=np.uint8)
    free = np.zeros(shape, dtype=np.uint8)
    trace_idx = np.empty(ends.shape[0], dtype=np.int64)
    n_trace = select_rays(end_keys, is_hit, kmin, marks, trace_idx)
    trace_free(origin, ends, end_keys, trace_idx, n_trace, kmin, voxel, free)
    o0, o1, o2 = kmin[0] - lo[0], kmin[1] - lo[1], kmin[2] - lo[2]
    e0, e1, e2 = o0 + shape[0], o1 + shape[1], o2 + shape[2]
    new_idx = np.empty((marks.size, 3), dtype=np.int64)  # untouched pages cost nothing
    hits, misses, new = apply_updates(
        logodds[o0:e0, o1:e1, o2:e2], state[o0:e0, o1:e1, o2:e2], marks, free, params, new_idx
    )
    return n_trace, hits, misses, new, new_idx[:new] + kmin


@numba.njit(cache=True, inline="always")
def _end_of(x, y, z, dist, origin, max_range, voxel, nudge):  # pragma: no cover - numba
    """Endpoint and endpoint key of a ray given as an offset (x, y, z) of length ``dist`` from
    the sensor: truncated at max_range, or a hit moved ``nudge`` metres into its surface."""
    hit = dist <= max_range
    if not hit:
        s = max_range / dist
    elif nudge > 0.0 and dist > 0.0:
        s = 1.0 + nudge / dist
    else:
        s = 1.0
    x, y, z = x * s + origin[0], y * s + origin[1], z * s + origin[2]
    kx = int(np.floor(x / voxel))
    ky = int(np.floor(y / voxel))
    kz = int(np.floor(z / voxel))
    return x, y, z, kx, ky, kz, hit


@numba.njit(cache=True)
def _ray_arrays(n):  # pragma: no cover - numba
    """Empty endpoint (n, 3), key (3, n: one contiguous row per axis) and hit arrays."""
    return np.empty((n, 3)), np.empty((3, n), np.int64), np.empty(n, np.bool_)


@numba.njit(cache=True, inline="always")
def _store(r, ray, ends, keys, is_hit):  # pragma: no cover - numba
    x, y, z, kx, ky, kz, hit = ray
    ends[r, 0], ends[r, 1], ends[r, 2] = x, y, z
    keys[0, r], keys[1, r], keys[2, r] = kx, ky, kz
    is_hit[r] = hit


@numba.njit(cache=True)
def _rays(ends, keys, is_hit, r, origin, voxel):  # pragma: no cover - numba
    """The first r rays, and the key box holding their endpoints and the sensor (one min and
    max per contiguous key row: they vectorise, where a running box in the loop did not)."""
    kmin = np.floor(origin / voxel).astype(np.int64)
    kmax = kmin.copy()
    if r:
        for a in range(3):
            row = keys[a, :r]
            kmin[a], kmax[a] = min(kmin[a], row.min()), max(kmax[a], row.max())
    return ends[:r], keys[:, :r], is_hit[:r], kmin, kmax


_DROPPED, _NEGATIVE, _SKIP, _READING, _NO_RETURN = 0, 1, 2, 3, 4  # what a pixel reads


@numba.njit(cache=True, inline="always")
def _pixel(d, p, norms, max_range, voxel, miss_free, failed):  # pragma: no cover - numba
    """(what pixel ``p`` of z-depth ``d`` reads, the depth its ray goes to): NaN/inf pixels
    are dropped, negative ones counted, zero is "no return" (skipped, or with ``miss_free`` a
    ray of free space past the range, except where ``failed`` flags a sensor failure)."""
    if d != d or d == np.inf or d == -np.inf:
        return _DROPPED, d
    if d < 0:
        return _NEGATIVE, d
    if d == 0:
        if not miss_free or (failed is not None and failed[p]):
            return _SKIP, d
        return _NO_RETURN, (max_range + voxel) / norms[p]  # past the range: free up to it
    return _READING, d


@numba.njit(cache=True)
def depth_to_rays(
    depth, dirs, norms, rot, origin, max_range, voxel, nudge, miss_free=False, failed=None
):  # pragma: no cover
    """Rays of the returns of a z-depth image: endpoints (truncated at max_range; hits moved
    ``nudge`` metres into their surface), endpoint keys, hit flags, the key box (sensor
    included), and the numbers of NaN/inf pixels (dropped) and of negative ones. ``dirs`` are
    the camera-frame pixel directions and ``norms`` their lengths. Zero depth is "no return":
    skipped, or with ``miss_free`` a ray of free space out to ``max_range``, except where the
    flat bool array ``failed`` (if given) flags the pixel as a sensor failure."""
    flat = depth.reshape(-1)
    ends, keys, is_hit = _ray_arrays(flat.size)
    r = dropped = negative = 0
    for p in range(flat.size):
        what, d = _pixel(flat[p], p, norms, max_range, voxel, miss_free, failed)
        dropped += what == _DROPPED
        negative += what == _NEGATIVE
        if what < _READING:
            continue
        cx, cy, cz = dirs[p, 0] * d, dirs[p, 1] * d, dirs[p, 2] * d
        x = rot[0, 0] * cx + rot[0, 1] * cy + rot[0, 2] * cz
        y = rot[1, 0] * cx + rot[1, 1] * cy + rot[1, 2] * cz
        z = rot[2, 0] * cx + rot[2, 1] * cy + rot[2, 2] * cz
        ray = _end_of(x, y, z, d * norms[p], origin, max_range, voxel, nudge)
        _store(r, ray, ends, keys, is_hit)
        r += 1
    return (*_rays(ends, keys, is_hit, r, origin, voxel), dropped, negative)


@numba.njit(cache=True, inline="always")
def _at(x, y, z, voxel, hit):  # pragma: no cover - numba
    """A ray endpoint at world (x, y, z) with its key and hit flag, as ``_end_of`` gives."""
    return (
        x,
        y,
        z,
        int(np.floor(x / voxel)),
        int(np.floor(y / voxel)),
        int(np.floor(z / voxel)),
        hit,
    )


@numba.njit(cache=True)
def noisy_depth_to_rays(
    depth, dirs, norms, rot, origin, max_range, voxel, nudge, miss_free, failed, noise
):  # pragma: no cover - numba
    """As ``depth_to_rays`` for a camera whose z-depth reading z has standard deviation
    sigma(z) = lin z + quad z^2; ``noise`` = (lin, quad, max_hit_sigma, free_sigmas, floor_z,
    floor_sigmas, snap_sigmas), lengths in metres.

    * A return whose sigma exceeds ``max_hit_sigma`` is too uncertain to place a surface: it
      marks free space only, up to ``free_sigmas`` sigmas short of the reading (OctoMap's
      max-range truncation, with the range set by the noise).
    * A return within ``floor_sigmas`` sigmas (of its height, sigma times the ray's vertical
      slope) of the known floor plane ``floor_z`` is floor: it is moved straight down into
      the floor slab, so noise never lifts the floor into the first layer of air.
    * Other returns move ``snap_sigmas`` sigmas further along their ray (beyond ``nudge``),
      so that short readings rarely land in the free voxel in front of a surface."""
    lin, quad, max_hit_sigma, free_sigmas, floor_z, floor_sigmas, snap_sigmas = noise
    flat = depth.reshape(-1)
    ends, keys, is_hit = _ray_arrays(flat.size)
    r = dropped = negative = 0
    for p in range(flat.size):
        what, d = _pixel(flat[p], p, norms, max_range, voxel, miss_free, failed)
        dropped += what == _DROPPED
        negative += what == _NEGATIVE
        if what < _READING:
            continue
        reading = what == _READING
        sigma = lin * d + quad * d * d if reading else 0.0
        cx, cy, cz = dirs[p, 0], dirs[p, 1], dirs[p, 2]
        ux = rot[0, 0] * cx + rot[0, 1] * cy + rot[0, 2] * cz  # world offset per metre of depth
        uy = rot[1, 0] * cx + rot[1, 1] * cy + rot[1, 2] * cz
        uz = rot[2, 0] * cx + rot[2, 1] * cy + rot[2, 2] * cz
        if reading and sigma > max_hit_sigma:
            d = d - free_sigmas * sigma  # the part of the ray surely in front of the surface
            if d <= 0:
                continue
            x, y, z = ux * d + origin[0], uy * d + origin[1], uz * d + origin[2]
            ray = _at(x, y, z, voxel, False)
            if d * norms[p] > max_range:
                ray = _end_of(ux * d, uy * d, uz * d, d * norms[p], origin, max_range, voxel, 0.0)
            _store(r, ray, ends, keys, is_hit)
            r += 1
            continue
        height = origin[2] + uz * d
        if (
            reading
            and d * norms[p] <= max_range
            and height - floor_z < floor_sigmas * sigma * abs(uz)
        ):
            x, y, z = ux * d + origin[0], uy * d + origin[1], floor_z - nudge
            ray = _at(x, y, z, voxel, True)
            _store(r, ray, ends, keys, is_hit)
            r += 1
            continue
        dist = d * norms[p]
        extra = nudge + snap_sigmas * sigma * norms[p]  # metres along the ray
        ray = _end_of(ux * d, uy * d, uz * d, dist, origin, max_range, voxel, 0.0)
        if dist <= max_range and extra > 0.0:
            s = 1.0 + extra / dist
            x, y, z = ux * d * s + origin[0], uy * d * s + origin[1], uz * d * s + origin[2]
            ray = _at(x, y, z, voxel, True)
        _store(r, ray, ends, keys, is_hit)
        r += 1
    return (*_rays(ends, keys, is_hit, r, origin, voxel), dropped, negative)


@numba.njit(cache=True)
def points_to_rays(points, origin, max_range, voxel, nudge):  # pragma: no cover - numba
    """As ``depth_to_rays`` for world points (N, 3); non-finite points are dropped."""
    ends, keys, is_hit = _ray_arrays(points.shape[0])
    r = dropped = 0
    for i in range(points.shape[0]):
        x, y, z = points[i, 0] - origin[0], points[i, 1] - origin[1], points[i, 2] - origin[2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            dropped += 1
            continue
        ray = _end_of(x, y, z, np.sqrt(x * x + y * y + z * z), origin, max_range, voxel, nudge)
        _store(r, ray, ends, keys, is_hit)
        r += 1
    return (*_rays(ends, keys, is_hit, r, origin, voxel), dropped, 0)
