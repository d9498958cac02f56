"""A growing 3D log-odds occupancy map with OctoMap's update semantics.

Voxel keys are integer indices on the world lattice, key = floor(p / voxel_size), the same
lattice as the houses' ground truth, so crops and ground truth line up voxel for voxel.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from scenesense_explore.houses.groundtruth import copy_window
from scenesense_explore.mapping.raycast import (
    depth_to_rays,
    insert_scan,
    noisy_depth_to_rays,
    points_to_rays,
)
from scenesense_explore.sensors.camera import CameraConfig, Frame, pixel_directions

UNKNOWN, FREE, OCCUPIED = -1, 0, 1
PAPER_CROP_SHAPE = (40, 40, 23)  # 4 m x 4 m x 2.3 m at 0.1 m, as SceneSense


def column_states(states: np.ndarray) -> np.ndarray:
    """Project (nx, ny, nz) voxel states to (nx, ny) int8 columns: occupied if any voxel is,
    else free if any voxel is, else unknown (the top-down view planners and pictures use)."""
    occupied = (states == OCCUPIED).any(axis=2)
    free = (states == FREE).any(axis=2)
    return np.where(occupied, OCCUPIED, np.where(free, FREE, UNKNOWN)).astype(np.int8)


def _logit(p: float) -> float:
    return float(np.log(p / (1 - p)))


@dataclass(frozen=True)
class NoiseHandling:
    """How the map integrates a noisy depth camera (probabilities in (0, 1), metres).

    Used only when the map's sensor model (``MapConfig.depth_noise`` and
    ``depth_noise_quadratic``, which ``MapConfig.for_camera`` copies from the camera) has
    noise; a noiseless camera keeps OctoMap's single-scan semantics exactly.

    * Evidence over several scans: a hit counts ``prob_hit`` (OctoMap's default 0.7 rather
      than the running map's 0.85) and a voxel is occupied only above ``occupied_threshold``
      (OctoMap's ``setOccupancyThres``): 0.75 needs two hits from unknown, so one stray return
      never blocks a path on its own, while the camera's 10 scans a second confirm a real
      surface within 0.2 s. Clamping stays MapConfig's (0.1 / 0.9), so a voxel seen free many
      times needs four hits to turn occupied.
    * A known floor: returns within ``floor_sigmas`` height sigmas of the plane ``floor_z``
      are floor (every house here stands on z = 0).
    * Uncertain returns place no surface: where sigma exceeds ``max_hit_sigma`` (half a
      0.1 m voxel: 2.2 m for the D435 preset), a return marks free space only, up to
      ``free_sigmas`` sigmas short of its reading.
    * ``snap_sigmas``: hits move that many sigmas further along their ray, into the surface.
    """

    prob_hit: float = 0.7
    prob_miss: float = 0.4
    occupied_threshold: float = 0.75
    floor_z: float = 0.0  # metres
    floor_sigmas: float = 3.0
    max_hit_sigma: float = 0.05  # metres
    free_sigmas: float = 3.0
    snap_sigmas: float = 2.0

    def __post_init__(self) -> None:
        probs = (self.prob_hit, self.prob_miss, self.occupied_threshold)
        if not all(0 < p < 1 for p in probs):
            raise ValueError(f"noise-handling probabilities must lie in (0, 1), got {probs}")
        if not self.prob_miss < 0.5 < self.prob_hit:
            raise ValueError("noise handling needs prob_miss < 0.5 < prob_hit")
        sigmas = (self.floor_sigmas, self.free_sigmas, self.snap_sigmas)
        if min(sigmas) < 0 or not self.max_hit_sigma > 0:
            raise ValueError(
                f"floor/free/snap sigmas must be >= 0 and max_hit_sigma > 0 metres, got "
                f"{sigmas} and {self.max_hit_sigma}"
            )


@dataclass(frozen=True)
class MapConfig:
    """Sensor model and bounds of the map (probabilities in (0, 1), lengths in metres).

    Defaults are SceneSense's running map: hit 0.85, miss 0.4, clamping 0.1 / 0.9 (OctoMap's
    own defaults are 0.7 / 0.4 / 0.1192 / 0.971). A voxel is occupied above
    ``occupied_threshold``, free at or below it, unknown if never touched by a ray. Returns
    farther than ``max_range`` from the sensor mark free space up to the range only.

    ``hit_nudge`` moves each return that far further along its ray, into the surface it hit,
    before it is binned: a floor or wall lying exactly on a voxel boundary (z = 0 for every
    house here) then marks the voxel behind its surface, never the free voxel in front of it
    by a rounding error. Set it to 0 for OctoMap's exact binning.
    """

    voxel_size: float = 0.1
    prob_hit: float = 0.85
    prob_miss: float = 0.4
    clamp_min: float = 0.1
    clamp_max: float = 0.9
    occupied_threshold: float = 0.5
    max_range: float = 6.0
    hit_nudge: float = 0.005  # metres
    # camera rays with no return (depth 0) mark free space up to max_range, as volumetric
    # mappers such as voxblox can; off: they observe nothing (OctoMap semantics)
    no_return_as_free: bool = False
    grow_margin: int = 32  # voxels added on each side when the map grows
    # the depth sensor's noise model, sigma(z) = depth_noise z + depth_noise_quadratic z^2
    # (metres; quadratic per metre), as ``for_camera`` copies it from the camera
    depth_noise: float = 0.0
    depth_noise_quadratic: float = 0.0
    # how a noisy sensor is integrated; None: as a noiseless one (OctoMap semantics)
    noise_handling: NoiseHandling | None = NoiseHandling()

    def for_camera(self, camera: CameraConfig) -> MapConfig:
        """This config with the camera's depth-noise model: the map then asks for evidence
        (``noise_handling``) where the camera is noisy, and stays as it is where it is not."""
        return dataclasses.replace(
            self,
            depth_noise=camera.depth_noise,
            depth_noise_quadratic=camera.depth_noise_quadratic,
        )

    @property
    def handles_noise(self) -> bool:
        """Whether depth images are integrated with ``noise_handling``."""
        noisy = self.depth_noise > 0 or self.depth_noise_quadratic > 0
        return noisy and self.noise_handling is not None

    def sensor_model(self) -> tuple[float, float, float]:
        """The (hit, miss, occupied threshold) probabilities in effect."""
        if self.handles_noise:
            h = self.noise_handling
            return h.prob_hit, h.prob_miss, h.occupied_threshold
        return self.prob_hit, self.prob_miss, self.occupied_threshold

    def __post_init__(self) -> None:
        probs = (self.prob_hit, self.prob_miss, self.clamp_min, self.clamp_max)
        if not all(0 < p < 1 for p in probs):
            raise ValueError(f"probabilities must lie in (0, 1), got {probs}")
        if not (self.prob_miss < 0.5 < self.prob_hit and self.clamp_min < self.clamp_max):
            raise ValueError("need prob_miss < 0.5 < prob_hit and clamp_min < clamp_max")
        if not (self.voxel_size > 0 and self.max_range > 0):
            raise ValueError("voxel_size and max_range must be positive")
        if not 0 <= self.hit_nudge < self.voxel_size / 2:
            raise ValueError("hit_nudge must lie in [0, voxel_size / 2)")
        if self.depth_noise < 0 or self.depth_noise_quadratic < 0:
            raise ValueError(
                "depth_noise and depth_noise_quadratic must be >= 0, got "
                f"{self.depth_noise} and {self.depth_noise_quadratic}"
            )
        h = self.noise_handling
        if h is not None and not self.clamp_min < h.occupied_threshold < self.clamp_max:
            raise ValueError(
                f"noise_handling.occupied_threshold must lie between the clamps "
                f"({self.clamp_min}, {self.clamp_max}), got {h.occupied_threshold}"
            )


@dataclass(frozen=True)
class IntegrationStats:
    """What one scan did to the map."""

    rays: int  # valid rays integrated
    dropped: int  # NaN or infinite depth values skipped
    traced: int  # rays traced after de-duplication by endpoint voxel
    hits: int  # voxels updated as occupied
    misses: int  # voxels updated as free
    newly_observed: int  # voxels that were unknown before this scan
    new_keys: np.ndarray  # (newly_observed, 3) keys of those voxels

    @classmethod
    def combined(cls, scans: list[IntegrationStats]) -> IntegrationStats:
        """What several scans did together (none: nothing), e.g. the frames a delayed
        perception pipeline delivers in one control step."""
        if len(scans) == 1:
            return scans[0]
        keys = [s.new_keys for s in scans] or [np.zeros((0, 3), np.int64)]
        return cls(
            rays=sum(s.rays for s in scans),
            dropped=sum(s.dropped for s in scans),
            traced=sum(s.traced for s in scans),
            hits=sum(s.hits for s in scans),
            misses=sum(s.misses for s in scans),
            newly_observed=sum(s.newly_observed for s in scans),
            new_keys=np.concatenate(keys, axis=0),
        )


class OccupancyMap:
    """Log-odds voxels (float32, NaN = unknown) in a dense block that grows on demand."""

    def __init__(self, config: MapConfig | None = None) -> None:
        self.config = config or MapConfig()
        c = self.config
        hit, miss, threshold = c.sensor_model()
        # log-odds of a hit, of a miss, the clamps and the occupied threshold, for the kernels
        self._params = (
            _logit(hit),
            _logit(miss),
            _logit(c.clamp_min),
            _logit(c.clamp_max),
            np.float32(_logit(threshold)),
        )
        self.logodds = np.full((0, 0, 0), np.nan, dtype=np.float32)
        self.state = np.full((0, 0, 0), UNKNOWN, dtype=np.int8)  # kept in step with logodds
        self.lo = np.zeros(3, dtype=np.int64)  # key of logodds[0, 0, 0]
        self.scans = 0  # scans integrated so far: a version number for caches of the map

    # ------------------------------------------------------------------ geometry
    @property
    def voxel_size(self) -> float:
        return self.config.voxel_size

    def keys_of(self, points: np.ndarray) -> np.ndarray:
        """Integer voxel keys of world points."""
        return np.floor(np.asarray(points, dtype=np.float64) / self.voxel_size).astype(np.int64)

    @property
    def bounds_keys(self) -> tuple[np.ndarray, np.ndarray]:
        """Inclusive lowest and exclusive highest key currently allocated."""
        return self.lo.copy(), self.lo + np.array(self.logodds.shape)

    def _ensure(self, kmin: np.ndarray, kmax: np.ndarray) -> None:
        """Grow the block so keys kmin..kmax (inclusive) are allocated."""
        lo, hi = self.bounds_keys
        if self.logodds.size and np.all(kmin >= lo) and np.all(kmax < hi):
            return
        m = self.config.grow_margin
        new_lo = np.minimum(lo, kmin - m) if self.logodds.size else kmin - m
        new_hi = np.maximum(hi, kmax + 1 + m) if self.logodds.size else kmax + 1 + m
        grown = np.full(tuple(new_hi - new_lo), np.nan, dtype=np.float32)
        grown_state = np.full(grown.shape, UNKNOWN, dtype=np.int8)
        if self.logodds.size:
            o = lo - new_lo
            window = tuple(slice(a, a + n) for a, n in zip(o, self.logodds.shape, strict=True))
            grown[window], grown_state[window] = self.logodds, self.state
        self.logodds, self.state, self.lo = grown, grown_state, new_lo

    # ------------------------------------------------------------------ updates
    def integrate_points(
        self, origin: np.ndarray, points: np.ndarray, max_range: float | None = None
    ) -> IntegrationStats:
        """Insert one scan: a sensor origin (3,) and surface points (N, 3) in world metres.
        Non-finite points are dropped and counted."""
        origin = self._check_origin(origin)
        points = np.ascontiguousarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {points.shape}")
        max_range = self.config.max_range if max_range is None else float(max_range)
        rays = points_to_rays(points, origin, max_range, self.voxel_size, self.config.hit_nudge)
        return self._insert(origin, *rays)

    def integrate_depth(
        self,
        depth: np.ndarray,
        position: np.ndarray,
        rotation: np.ndarray,
        camera: CameraConfig,
        failed: np.ndarray | None = None,
    ) -> IntegrationStats:
        """Insert a z-depth image. Zeros are "no return": skipped, or free space out to the
        range with ``no_return_as_free``, except the pixels ``failed`` (H, W) flags as sensor
        failures (nearer than the minimum range, dropouts), which never mark free space; NaN
        and infinite values are dropped and counted; negative depths and a wrong image shape
        raise ValueError (and leave the map untouched). With a noisy sensor model the
        returns go through ``noise_handling`` (see NoiseHandling)."""
        depth = np.asarray(depth)
        if depth.shape != (camera.height, camera.width):
            raise ValueError(
                f"depth image has shape {depth.shape}, camera expects "
                f"{(camera.height, camera.width)}"
            )
        if not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(f"depth must be a float image in metres, got dtype {depth.dtype}")
        rotation = np.ascontiguousarray(rotation, dtype=np.float64)
        if rotation.shape != (3, 3) or not np.isfinite(rotation).all():
            raise ValueError("rotation must be a finite 3 x 3 matrix")
        origin = self._check_origin(position)
        c = self.config
        if failed is not None:
            failed = np.asarray(failed, dtype=bool)
            if failed.shape != depth.shape:
                raise ValueError(f"failed mask has shape {failed.shape}, expected {depth.shape}")
            failed = failed.reshape(-1) if failed.any() else None
        common = (
            np.ascontiguousarray(depth),
            *pixel_directions(camera),
            rotation,
            origin,
            c.max_range,
            self.voxel_size,
            c.hit_nudge,
            c.no_return_as_free,
            failed,
        )
        if c.handles_noise:
            h = c.noise_handling
            noise = (
                float(c.depth_noise),
                float(c.depth_noise_quadratic),
                float(h.max_hit_sigma),
                float(h.free_sigmas),
                float(h.floor_z),
                float(h.floor_sigmas),
                float(h.snap_sigmas),
            )
            rays = noisy_depth_to_rays(*common, noise)
        else:
            rays = depth_to_rays(*common)
        if rays[-1]:
            raise ValueError(f"depth image has {rays[-1]} negative values; expected metres >= 0")
        return self._insert(origin, *rays)

    @staticmethod
    def _check_origin(origin: np.ndarray) -> np.ndarray:
        origin = np.asarray(origin, dtype=np.float64).reshape(3)
        if not np.isfinite(origin).all():
            raise ValueError(f"sensor origin must be finite, got {origin.tolist()}")
        return origin

    def _insert(
        self, origin, ends, end_keys, is_hit, kmin, kmax, dropped, _neg
    ) -> IntegrationStats:
        if len(ends) == 0:
            return IntegrationStats(0, dropped, 0, 0, 0, 0, np.zeros((0, 3), np.int64))
        scan = (origin, ends, end_keys, is_hit, kmin, kmax, self.voxel_size)
        traced, hits, misses, new, new_keys = insert_scan(
            *scan, self.logodds, self.state, self.lo, self._params
        )
        if traced < 0:  # the scan reaches beyond the block: grow it, then insert
            self._ensure(kmin, kmax)
            traced, hits, misses, new, new_keys = insert_scan(
                *scan, self.logodds, self.state, self.lo, self._params
            )
        self.scans += 1
        return IntegrationStats(len(ends), dropped, traced, hits, misses, new, new_keys)

    def integrate(self, frame: Frame) -> IntegrationStats:
        """Insert a camera frame (its failed pixels never mark free space)."""
        return self.integrate_depth(
            frame.depth, frame.position, frame.rotation, frame.config, frame.failed
        )

    # ------------------------------------------------------------------ queries
    def states(self) -> tuple[np.ndarray, np.ndarray]:
        """The whole allocated block as int8 states (-1 unknown, 0 free, 1 occupied) and the
        key of its first voxel."""
        return self.state.copy(), self.lo.copy()

    def state_of_keys(self, keys: np.ndarray) -> np.ndarray:
        """States of voxel keys (N, 3); keys outside the block are unknown."""
        keys = np.asarray(keys, dtype=np.int64).reshape(-1, 3)
        idx = keys - self.lo
        inside = np.all((idx >= 0) & (idx < np.array(self.state.shape)), axis=1)
        out = np.full(len(keys), UNKNOWN, dtype=np.int8)
        sel = idx[inside]
        out[inside] = self.state[sel[:, 0], sel[:, 1], sel[:, 2]]
        return out

    def state_at(self, points: np.ndarray) -> np.ndarray:
        """States of the voxels holding world points (N, 3)."""
        return self.state_of_keys(self.keys_of(points))

    def crop_keys(self, first_key: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
        """Exact copy of the states of keys first_key .. first_key + shape; outside is unknown."""
        out = np.full(shape, UNKNOWN, dtype=np.int8)
        copy_window(self.state, self.lo, np.asarray(first_key, dtype=np.int64).reshape(3), out)
        return out

    def crop_first_key(
        self, center: np.ndarray, shape: tuple[int, int, int] = PAPER_CROP_SHAPE, z_min=-0.1
    ) -> np.ndarray:
        """Key of the first voxel of the crop that ``crop`` returns."""
        c = self.keys_of(np.array([center[0], center[1], z_min]))
        return np.array([c[0] - shape[0] // 2, c[1] - shape[1] // 2, c[2]])

    def crop(
        self,
        center: np.ndarray,
        shape: tuple[int, int, int] = PAPER_CROP_SHAPE,
        z_min: float = -0.1,
    ) -> np.ndarray:
        """Local grid around a position, axis-aligned with the world: ``shape`` voxels in x, y
        (centred on the voxel holding ``center``) and z (starting at the layer holding
        ``z_min``; the default starts with the floor slab and spans floor to 2.2 m)."""
        return self.crop_keys(self.crop_first_key(center, shape, z_min), shape)

    def crop_origin(
        self, center: np.ndarray, shape: tuple[int, int, int] = PAPER_CROP_SHAPE, z_min=-0.1
    ) -> np.ndarray:
        """World coordinates of the corner of the crop returned by ``crop``."""
        return self.crop_first_key(center, shape, z_min) * self.voxel_size
