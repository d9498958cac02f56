"""A pinhole RGB-D camera over a house mesh, by Open3D ray casting on the CPU.

Floors and ceilings made of a few scene-spanning horizontal triangles are intersected in
closed form instead: in Open3D's BVH every ray would pay for them (0.2 of 0.9 ms per 128 px
frame of a procedural house), while the test against a plane costs a few nanoseconds."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from scenesense_explore.houses.geometry import TriangleMesh


@numba.njit(cache=True)
def _fill_rays(rays, dirs, rot, position):  # pragma: no cover - numba
    for r in range(dirs.shape[0]):
        cx, cy, cz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        rays[r, 0], rays[r, 1], rays[r, 2] = position[0], position[1], position[2]
        rays[r, 3] = rot[0, 0] * cx + rot[0, 1] * cy + rot[0, 2] * cz
        rays[r, 4] = rot[1, 0] * cx + rot[1, 1] * cy + rot[1, 2] * cz
        rays[r, 5] = rot[2, 0] * cx + rot[2, 1] * cy + rot[2, 2] * cz


@numba.njit(cache=True)
def _shade(t_hit, prim, rays, inv_norm, faces, planar, below, max_range):  # pragma: no cover
    """Depth (0 beyond range) and Lambert-shaded colour under a headlight.

    ``faces`` holds each face's unit normal and colour (F, 6): Open3D's faces first, then the
    ``planar`` horizontal triangles, which are intersected here in closed form: rows of (z,
    then three edge lines a, b, c with a x + b y + c >= 0 inside), sorted by z, of which the
    first ``below`` lie under the camera (all rays share its origin). Rows are tried nearest
    first, so the first hit, or the first plane beyond Open3D's hit, ends the search. (Only
    scalars in the loop: selecting or passing arrays there costs refcounts.)"""
    n = t_hit.shape[0]
    depth = np.empty(n, dtype=np.float32)
    rgb = np.empty((n, 3), dtype=np.uint8)
    ox, oy, oz = rays[0, 0], rays[0, 1], rays[0, 2]
    first_planar = faces.shape[0] - planar.shape[0]
    one, ambient, diffuse, white = np.float32(1), np.float32(0.3), np.float32(0.7), np.float32(255)
    for r in range(n):
        t = t_hit[r]
        f = prim[r]
        dx, dy, dz = rays[r, 3], rays[r, 4], rays[r, 5]
        if dz != 0:  # a level ray never meets a horizontal plane
            q, stop, step = (below - 1, -1, -1) if dz < 0 else (below, planar.shape[0], 1)
            inv_dz = one / dz
            while q != stop:
                tq = (planar[q, 0] - oz) * inv_dz
                if tq >= t:
                    break
                px, py = ox + tq * dx, oy + tq * dy
                if (
                    planar[q, 1] * px + planar[q, 2] * py + planar[q, 3] >= 0
                    and planar[q, 4] * px + planar[q, 5] * py + planar[q, 6] >= 0
                    and planar[q, 7] * px + planar[q, 8] * py + planar[q, 9] >= 0
                ):
                    t, f = tq, first_planar + q
                    break
                q += step
        if t <= max_range:
            depth[r] = t
            cos = abs(faces[f, 0] * dx + faces[f, 1] * dy + faces[f, 2] * dz) * inv_norm[r]
            shade = (ambient + diffuse * cos) * white
            rgb[r, 0] = np.uint8(min(white, faces[f, 3] * shade))
            rgb[r, 1] = np.uint8(min(white, faces[f, 4] * shade))
            rgb[r, 2] = np.uint8(min(white, faces[f, 5] * shade))
        else:
            depth[r] = 0
            rgb[r, 0] = rgb[r, 1] = rgb[r, 2] = 0
    return depth, rgb


def spanning_horizontal_faces(mesh: TriangleMesh, fraction: float = 0.25) -> np.ndarray:
    """Mask of the horizontal faces whose area is at least ``fraction`` of the mesh's xy
    bounding box: a floor or ceiling made of a few huge triangles. Their bounds overlap every
    node of a BVH, so each ray pays for them; a closed-form test is cheaper."""
    if len(mesh.faces) == 0:
        return np.zeros(0, dtype=bool)
    tri = mesh.vertices[mesh.faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area_xy = np.abs(cross[:, 2]) / 2
    flat = (np.abs(tri[:, :, 2] - tri[:, :1, 2]) == 0).all(axis=1)
    (x0, y0, _), (x1, y1, _) = mesh.bounds
    return flat & (area_xy > 0) & (area_xy >= fraction * (x1 - x0) * (y1 - y0))


def _planar_rows(tri: np.ndarray) -> np.ndarray:
    """(K, 10) rows for ``_shade``: each triangle's height and its three inward edge lines."""
    rows = np.empty((len(tri), 10))
    for q, (a, b, c) in enumerate(tri[:, :, :2]):
        sign = np.sign((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        rows[q, 0] = tri[q, 0, 2]
        for e, (p0, p1) in enumerate(((a, b), (b, c), (c, a))):
            # (p1 - p0) x (p - p0) >= 0 on the inner side of a counter-clockwise triangle
            rows[q, 1 + 3 * e : 4 + 3 * e] = sign * np.array(
                [-(p1[1] - p0[1]), p1[0] - p0[0], (p1[1] - p0[1]) * p0[0] - (p1[0] - p0[0]) * p0[1]]
            )
    return rows


@dataclass(frozen=True)
class CameraConfig:
    """Camera intrinsics and mounting. Lengths in metres, angles in degrees.

    The camera looks along the robot's heading, tilted by ``pitch_deg`` (positive up), from
    ``mount_height`` above the floor. Depth is z-depth along the optical axis; a pixel whose
    ray meets nothing within ``max_range`` (of z-depth) reads 0.0, the documented
    "no return" sentinel (never NaN).

    A surface nearer than ``min_range`` (z-depth; stereo cameras cannot match so close) reads
    0 as well, and the frame flags such pixels as failed (``Frame.failed``): a map never takes
    them for empty space.

    Noise models (off by default, seeded by the caller's generator): Gaussian z-depth noise of
    standard deviation sigma(z) = depth_noise * z + depth_noise_quadratic * z^2, the linear
    term for a share of the depth, the quadratic one (per metre) for stereo cameras, whose
    error grows with the square of the distance (z^2 / (focal x baseline) x disparity error);
    ``dropout`` is the probability that a pixel returns 0 (flagged failed, too).

    ``latency`` (seconds) runs from a frame's capture to its voxels being in the map (and so
    visible to planning and the path re-check): the sensor pipeline's delay, 0 for an ideal
    one. The env holds each frame that long (rounded up to its control steps).
    """

    width: int = 256
    height: int = 256
    hfov_deg: float = 90.0
    mount_height: float = 0.9
    pitch_deg: float = 0.0
    max_range: float = 6.0
    depth_noise: float = 0.0
    dropout: float = 0.0
    min_range: float = 0.0  # metres of z-depth
    depth_noise_quadratic: float = 0.0  # per metre: sigma = depth_noise_quadratic * z^2
    latency: float = 0.0  # seconds from capture to the map

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ValueError(f"camera resolution must be positive, got {self.width}x{self.height}")
        if not 1.0 <= self.hfov_deg <= 170.0:
            raise ValueError(f"hfov_deg must lie in 1..170 degrees, got {self.hfov_deg}")
        if not self.max_range > 0:
            raise ValueError(f"max_range must be positive, got {self.max_range}")
        if not 0 <= self.min_range < self.max_range:
            raise ValueError(
                f"min_range must lie in [0, max_range = {self.max_range}) metres, got "
                f"{self.min_range}: the range cannot be below the minimum range"
            )
        if self.depth_noise < 0 or self.depth_noise_quadratic < 0:
            raise ValueError(
                "depth_noise and depth_noise_quadratic must be >= 0, got "
                f"{self.depth_noise} and {self.depth_noise_quadratic}"
            )
        if not 0 <= self.dropout < 1:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout}")
        if not (math.isfinite(self.latency) and 0 <= self.latency <= 10):
            raise ValueError(f"latency must lie in [0, 10] seconds, got {self.latency}")

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view in degrees, from the pinhole model and the image aspect."""
        return math.degrees(2 * math.atan(self.height / 2 / self.focal))

    @property
    def noisy(self) -> bool:
        """Whether depth readings carry Gaussian noise."""
        return self.depth_noise > 0 or self.depth_noise_quadratic > 0

    def depth_sigma(self, z):
        """Standard deviation (metres) of a z-depth reading at true z-depth ``z`` (metres)."""
        return self.depth_noise * z + self.depth_noise_quadratic * z * z

    @property
    def focal(self) -> float:
        """Focal length in pixels (square pixels)."""
        return self.width / 2 / np.tan(np.radians(self.hfov_deg) / 2)

    def camera_directions(self) -> np.ndarray:
        """(H, W, 3) ray directions in the camera frame (x right, y down, z forward), with unit
        forward component so that the ray parameter of a hit is its z-depth."""
        u = np.arange(self.width) + 0.5 - self.width / 2
        v = np.arange(self.height) + 0.5 - self.height / 2
        uu, vv = np.meshgrid(u / self.focal, v / self.focal)
        return np.stack([uu, vv, np.ones_like(uu)], axis=-1)


@functools.cache
def pixel_directions(config: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame directions of every pixel, (H * W, 3) in row-major order with unit forward
    component, and their lengths (H * W,): computed once per camera configuration, for the
    camera that casts the rays and the maps that integrate its depth."""
    dirs = np.ascontiguousarray(config.camera_directions().reshape(-1, 3))
    norms = np.linalg.norm(dirs, axis=1)
    dirs.setflags(write=False)  # shared by every user of this configuration
    norms.setflags(write=False)
    return dirs, norms


def camera_rotation(yaw: float, pitch: float) -> np.ndarray:
    """World-from-camera rotation: columns are the camera's x (right), y (down), z (forward).

    Forward is (cos yaw cos pitch, sin yaw cos pitch, sin pitch), right is (sin yaw, -cos yaw, 0)
    and down is forward x right, written out (this runs once per frame)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    return np.array([[sy, sp * cy, cy * cp], [-cy, sp * sy, sy * cp], [0.0, -cp, sp]])


@dataclass
class Frame:
    """One RGB-D image and where it was taken from."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32 z-depth in metres; 0 = no return
    position: np.ndarray  # (3,) camera centre in the world, metres
    rotation: np.ndarray  # (3, 3) world-from-camera
    config: CameraConfig
    # (H, W) bool: pixels that read 0 because the sensor failed (a surface nearer than
    # min_range, a dropout, noise past the range), not because nothing lies within range; a
    # real driver cannot tell these apart, the simulation can. None: no such pixel.
    failed: np.ndarray | None = None

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """World coordinates (N, 3) of every pixel with a return, and their colours (N, 3)."""
        valid = self.depth > 0
        rays = pixel_directions(self.config)[0][valid.ravel()] * self.depth[valid][:, None]
        return rays @ self.rotation.T + self.position, self.rgb[valid].astype(np.float32) / 255


class RGBDCamera:
    """Renders RGB-D frames of one mesh. Build it inside each worker process: the Open3D
    scene it holds cannot be pickled."""

    def __init__(self, mesh: TriangleMesh, config: CameraConfig | None = None) -> None:
        import open3d as o3d

        self.config = config or CameraConfig()
        planar = spanning_horizontal_faces(mesh)
        faces = mesh.faces[~planar]
        self._scene = o3d.t.geometry.RaycastingScene()
        if len(faces):
            self._scene.add_triangles(
                o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                o3d.core.Tensor(faces.astype(np.uint32)),
            )
        tri = mesh.vertices[mesh.faces[planar]]
        order = np.argsort(tri[:, 0, 2], kind="stable")
        self._planar = _planar_rows(tri[order])
        self._below = int(np.searchsorted(self._planar[:, 0], self.config.mount_height))
        shading = np.hstack([mesh.face_normals(), mesh.face_colors]).astype(np.float32)
        self._faces = np.ascontiguousarray(np.vstack([shading[~planar], shading[planar][order]]))
        self._n_cast = len(faces)
        self._dirs, norms = pixel_directions(self.config)
        self._inv_norm = (1.0 / norms).astype(np.float32)
        self._rays = np.empty((len(self._dirs), 6), dtype=np.float32)
        self._rays_tensor = o3d.core.Tensor.from_numpy(self._rays)  # shares memory
        self._misses = np.full(len(self._dirs), np.inf, dtype=np.float32)

    def cast(self) -> tuple[np.ndarray, np.ndarray]:
        """Open3D's hits of the rays in ``self._rays``: distance and face index."""
        if not self._n_cast:
            return self._misses, self._misses.view(np.uint32)
        hit = self._scene.cast_rays(self._rays_tensor)
        return hit["t_hit"].numpy(), hit["primitive_ids"].numpy()

    def render(
        self, x: float, y: float, yaw: float, rng: np.random.Generator | None = None
    ) -> Frame:
        """The frame seen from robot pose (x, y, yaw); ``rng`` drives the noise models."""
        cfg = self.config
        if not all(map(math.isfinite, (x, y, yaw))):
            raise ValueError(f"camera pose must be finite, got {[x, y, yaw]}")
        position = np.array([x, y, cfg.mount_height])
        rotation = camera_rotation(yaw, math.radians(cfg.pitch_deg))
        _fill_rays(self._rays, self._dirs, rotation, position)
        depth, rgb = _shade(
            *self.cast(),
            self._rays,
            self._inv_norm,
            self._faces,
            self._planar,
            self._below,
            np.float32(cfg.max_range),
        )
        shape = (cfg.height, cfg.width)
        depth = depth.reshape(shape)
        failed = None
        if cfg.min_range > 0:
            failed = (depth > 0) & (depth < cfg.min_range)
            depth[failed] = 0.0
        if rng is not None and (cfg.noisy or cfg.dropout > 0):
            depth, failed = self._add_noise(depth, rng, failed)
        if failed is not None and not failed.any():
            failed = None
        return Frame(rgb.reshape(*shape, 3), depth, position, rotation, cfg, failed)

    def _add_noise(
        self, depth: np.ndarray, rng: np.random.Generator, failed: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Noisy depth and the failed pixels. Draws, in this order, one standard normal per
        pixel (when noisy) and one uniform per pixel (when dropping out) from ``rng``: the
        env passes its own seeded generator, so a seed fixes every frame."""
        cfg = self.config
        failed = np.zeros(depth.shape, dtype=bool) if failed is None else failed
        noisy = depth
        if cfg.noisy:
            n = rng.standard_normal(depth.shape, np.float32)
            if cfg.depth_noise_quadratic == 0:
                noisy = depth * (1 + cfg.depth_noise * n)
            else:
                noisy = depth * (1 + (cfg.depth_noise + cfg.depth_noise_quadratic * depth) * n)
            lost = (depth > 0) & ~((noisy >= cfg.min_range) & (noisy > 0))
            lost |= (depth > 0) & (noisy > cfg.max_range)
            noisy = np.where((depth > 0) & ~lost, noisy, 0.0)
            failed |= lost
        if cfg.dropout > 0:
            drop = rng.random(depth.shape) < cfg.dropout
            noisy = np.where(drop, 0.0, noisy)
            failed |= drop
        return noisy.astype(np.float32), failed
