"""Ground-truth occupancy at a fixed voxel size, computed the same way for boxes and for meshes.

A voxel is occupied when solid geometry overlaps it by more than ``TOUCH_EPS`` (0.1 mm): the
surface voxels of every triangle plus the interior of closed parts. Houses are normalised so
that the walkable floor surface lies at z = 0; the floor slab fills the layer just below it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from scipy import ndimage

from scenesense_explore.houses.geometry import Box, TriangleMesh

TOUCH_EPS = 1e-4  # metres: overlaps thinner than this do not occupy a voxel
_JITTER = np.array([1.2345e-5, 2.3456e-5])  # keeps column rays off exact triangle edges


@numba.njit(cache=True)
def copy_window(block, lo, first_key, out):  # pragma: no cover - numba
    """Copy the voxels of a 3-D ``block`` (first key ``lo``) with keys first_key ..
    first_key + out.shape into ``out``; voxels outside the block are left as they are. One
    windowed copy for every keyed grid: ground truth here, the occupancy map downstream."""
    d0, d1, d2 = first_key[0] - lo[0], first_key[1] - lo[1], first_key[2] - lo[2]
    u0, u1, u2 = max(0, -d0), max(0, -d1), max(0, -d2)  # out's window
    v0 = min(out.shape[0], block.shape[0] - d0)
    v1 = min(out.shape[1], block.shape[1] - d1)
    v2 = min(out.shape[2], block.shape[2] - d2)
    # Flat unsigned indices: numba then skips its negative-index fix-up and LLVM turns each
    # row into a block copy (6 us instead of 33 us for the 40 x 40 x 23 crop).
    src, dst = block.reshape(-1), out.reshape(-1)
    s1, s2, o1, o2 = block.shape[1], block.shape[2], out.shape[1], out.shape[2]
    for i in range(u0, v0):
        for j in range(u1, v1):
            a = np.uint64(((i + d0) * s1 + j + d1) * s2 + d2)
            b = np.uint64((i * o1 + j) * o2)
            for k in range(np.uint64(u2), np.uint64(v2)):
                dst[b + k] = src[a + k]


@dataclass
class GroundTruth:
    """Dense occupancy: voxel (i, j, k) spans origin + [i, i+1) * voxel_size along each axis."""

    occupancy: np.ndarray  # (nx, ny, nz) bool
    origin: np.ndarray  # (3,) metres, corner of voxel (0, 0, 0)
    voxel_size: float  # metres

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.occupancy.shape)

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """Integer voxel indices of world points (may lie outside the grid)."""
        return np.floor((np.asarray(points) - self.origin) / self.voxel_size).astype(np.int64)

    def centers(self, axis: int) -> np.ndarray:
        """World coordinates of voxel centres along one axis."""
        return self.origin[axis] + (np.arange(self.shape[axis]) + 0.5) * self.voxel_size

    @property
    def floor_layer(self) -> int:
        """Index of the voxel layer just below z = 0 (the floor slab)."""
        return int(np.floor((-TOUCH_EPS - self.origin[2]) / self.voxel_size))

    def navigable(self, robot_radius: float, robot_height: float) -> np.ndarray:
        """(nx, ny) cells where a vertical cylinder of this radius and height stands clear.

        A cell is navigable when the floor slab under it is occupied and no occupied voxel in
        the height band (0, robot_height) lies within robot_radius of the cell centre (voxels
        treated as squares along the axes).
        """
        k0 = self.floor_layer + 1
        k1 = int(np.ceil((robot_height - self.origin[2]) / self.voxel_size - 1e-6))
        obstacle = self.occupancy[:, :, k0 : max(k1, k0 + 1)].any(axis=2)
        clearance = ndimage.distance_transform_edt(~obstacle) * self.voxel_size
        supported = self.occupancy[:, :, self.floor_layer]
        return supported & (clearance > robot_radius + self.voxel_size / 2)

    def crop_keys(self, first_key: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
        """Occupancy of the world voxel keys first_key .. first_key + shape (key = floor(p /
        voxel_size), the mapping lattice); outside the grid is empty."""
        key_lo = np.round(self.origin / self.voxel_size).astype(np.int64)
        out = np.zeros(shape, dtype=bool)
        copy_window(self.occupancy, key_lo, np.asarray(first_key, dtype=np.int64).reshape(3), out)
        return out

    def save(self, path: str | Path) -> None:
        np.savez_compressed(
            path, occupancy=self.occupancy, origin=self.origin, voxel_size=self.voxel_size
        )

    @staticmethod
    def load(path: str | Path) -> GroundTruth:
        with np.load(path, allow_pickle=False) as data:
            return GroundTruth(
                data["occupancy"].astype(bool), data["origin"], float(data["voxel_size"])
            )


def grid_for_bounds(bounds: np.ndarray, voxel_size: float) -> tuple[np.ndarray, tuple[int, ...]]:
    """Origin (snapped to the voxel lattice, one voxel of margin in x and y) and shape."""
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    idx_lo = np.floor((lo + TOUCH_EPS) / voxel_size) - np.array([1, 1, 0])
    idx_hi = np.floor((hi - TOUCH_EPS) / voxel_size) + np.array([2, 2, 1])
    origin = idx_lo * voxel_size
    return origin, tuple(int(n) for n in idx_hi - idx_lo)


def voxelize_boxes(boxes: list[Box], voxel_size: float = 0.1) -> GroundTruth:
    """Exact occupancy of a union of solid axis-aligned boxes."""
    lo = np.array([b.lo for b in boxes], float)
    hi = np.array([b.hi for b in boxes], float)
    origin, shape = grid_for_bounds(np.stack([lo.min(0), hi.max(0)]), voxel_size)
    occ = np.zeros(shape, dtype=bool)
    i0 = np.floor((lo - origin + TOUCH_EPS) / voxel_size).astype(int)
    i1 = np.floor((hi - origin - TOUCH_EPS) / voxel_size).astype(int) + 1
    for a, b in zip(i0, i1, strict=True):
        occ[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = True
    return GroundTruth(occ, origin, voxel_size)


def _surface_points(mesh: TriangleMesh, spacing: float) -> np.ndarray:
    """Points on every triangle on a barycentric lattice no coarser than ``spacing``, nudged
    TOUCH_EPS against the face normal and towards the triangle's centroid, so that points on
    a face's boundary fall into the voxel on the solid side, as ``voxelize_boxes`` counts."""
    tri = mesh.vertices[mesh.faces]
    normals = mesh.face_normals()
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    divisions = np.maximum(1, np.ceil(edge / spacing)).astype(int)
    chunks = []
    for n in np.unique(divisions):
        sel = divisions == n
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        bary = np.stack([i[keep], j[keep]], axis=1) / n  # weights of vertices 1 and 2
        t = tri[sel]
        pts = (
            t[:, None, 0]
            + bary[None, :, :1] * (t[:, None, 1] - t[:, None, 0])
            + bary[None, :, 1:] * (t[:, None, 2] - t[:, None, 0])
        )
        to_center = t.mean(axis=1)[:, None, :] - pts
        dist = np.linalg.norm(to_center, axis=2, keepdims=True)
        inward = np.divide(to_center, dist, out=np.zeros_like(to_center), where=dist > 1e-9)
        pts = pts + TOUCH_EPS * (inward - normals[sel][:, None, :])
        chunks.append(pts.reshape(-1, 3))
    return np.concatenate(chunks) if chunks else np.zeros((0, 3))


@numba.njit(cache=True)
def _winding_deltas(tri, origin, voxel_size, shape, jitter):  # pragma: no cover - numba
    """Signed crossings of vertical column rays with triangles, binned to voxel layers."""
    nx, ny, nz = shape
    delta = np.zeros((nx, ny, nz + 1), dtype=np.int32)
    for t in range(tri.shape[0]):
        a, b, c = tri[t, 0], tri[t, 1], tri[t, 2]
        nzc = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
        if nzc == 0.0:
            continue
        sign = 1 if nzc < 0 else -1  # downward-facing face: entering the solid going up
        xmin, xmax = min(a[0], b[0], c[0]), max(a[0], b[0], c[0])
        ymin, ymax = min(a[1], b[1], c[1]), max(a[1], b[1], c[1])
        i0 = max(0, int(np.floor((xmin - origin[0]) / voxel_size - 0.5)))
        i1 = min(nx - 1, int(np.ceil((xmax - origin[0]) / voxel_size - 0.5)))
        j0 = max(0, int(np.floor((ymin - origin[1]) / voxel_size - 0.5)))
        j1 = min(ny - 1, int(np.ceil((ymax - origin[1]) / voxel_size - 0.5)))
        for i in range(i0, i1 + 1):
            px = origin[0] + (i + 0.5) * voxel_size + jitter[0]
            for j in range(j0, j1 + 1):
                py = origin[1] + (j + 0.5) * voxel_size + jitter[1]
                w0 = (b[0] - px) * (c[1] - py) - (b[1] - py) * (c[0] - px)
                w1 = (c[0] - px) * (a[1] - py) - (c[1] - py) * (a[0] - px)
                w2 = (a[0] - px) * (b[1] - py) - (a[1] - py) * (b[0] - px)
                if (w0 >= 0 and w1 >= 0 and w2 >= 0) or (w0 <= 0 and w1 <= 0 and w2 <= 0):
                    z = (w0 * a[2] + w1 * b[2] + w2 * c[2]) / (w0 + w1 + w2)
                    k = int(np.ceil((z - origin[2]) / voxel_size - 0.5))
                    k = min(max(k, 0), nz)
                    delta[i, j, k] += sign
    return delta


def voxelize_mesh(
    mesh: TriangleMesh, voxel_size: float = 0.1, fill_interior: bool = True
) -> GroundTruth:
    """Occupancy of a mesh: surface voxels, plus (optionally) voxels whose centre has a
    positive winding number along a vertical ray, i.e. the inside of closed parts. Open
    surfaces such as scanned rooms wind to zero or below and are left hollow."""
    origin, shape = grid_for_bounds(mesh.bounds, voxel_size)
    occ = np.zeros(shape, dtype=bool)
    idx = np.floor((_surface_points(mesh, voxel_size / 3) - origin) / voxel_size).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.array(shape)), axis=1)
    idx = idx[inside]
    occ[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    if fill_interior:
        tri = np.ascontiguousarray(mesh.vertices[mesh.faces], dtype=np.float64)
        delta = _winding_deltas(tri, origin, float(voxel_size), shape, _JITTER)
        occ |= np.cumsum(delta, axis=2)[:, :, :-1] > 0
    return GroundTruth(occ, origin, voxel_size)


@numba.njit(cache=True)
def greedy_boxes(occ):  # pragma: no cover - numba
    """Cover the True voxels with few disjoint boxes, growing along x, then y, then z.
    Returns (i0, j0, k0, i1, j1, k1) index ranges, end exclusive."""
    nx, ny, nz = occ.shape
    used = np.zeros_like(occ)
    out = []
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                if not occ[i, j, k] or used[i, j, k]:
                    continue
                i1 = i
                while i1 + 1 < nx and occ[i1 + 1, j, k] and not used[i1 + 1, j, k]:
                    i1 += 1
                j1 = j
                grow = True
                while grow and j1 + 1 < ny:
                    for a in range(i, i1 + 1):
                        if not occ[a, j1 + 1, k] or used[a, j1 + 1, k]:
                            grow = False
                            break
                    if grow:
                        j1 += 1
                k1 = k
                grow = True
                while grow and k1 + 1 < nz:
                    for a in range(i, i1 + 1):
                        for b in range(j, j1 + 1):
                            if not occ[a, b, k1 + 1] or used[a, b, k1 + 1]:
                                grow = False
                                break
                        if not grow:
                            break
                    if grow:
                        k1 += 1
                used[i : i1 + 1, j : j1 + 1, k : k1 + 1] = True
                out.append((i, j, k, i1 + 1, j1 + 1, k1 + 1))
    return out
