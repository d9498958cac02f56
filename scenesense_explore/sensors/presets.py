"""Named camera presets: the ideal camera of today's experiments and two realistic ones.

=========  ======  =========  ========  =====  =====================  =======  =======
preset     pixels  HFOV/VFOV  range     min    sigma(z)               dropout  latency
=========  ======  =========  ========  =====  =====================  =======  =======
ideal      256^2   90 / 90    6.0 m     0      0                      0        0
d435       128x75  87 / 58.2  4.0 m     0.28   0.01 z^2 (4 cm @ 2 m)  5 %      0.1 s
short      128^2   90 / 90    3.2 m     0      0.0019 z^2             0        0
=========  ======  =========  ========  =====  =====================  =======  =======

Sources. ``d435``: Intel RealSense D400 series product family datasheet (D435): depth field
of view 87 deg x 58 deg, minimum depth (Min-Z) about 0.28 m at the full 1280 x 720
resolution, depth accuracy better than 2 % at 2 m; the 2 % is taken as one standard
deviation (sigma(2 m) = 0.04 m, so 0.01 / m x z^2), a pessimistic reading: Intel's depth-
tuning white paper gives an RMS error of z^2 x 0.08 px / (focal px x 0.05 m baseline),
0.0036 / m x z^2 at 848 px. Usable range indoors about 3-4 m (Intel quotes an ideal 0.3-3
m). The 5 % dropout is a chosen share, not a measured one: the datasheet's fill rate (99 %)
is for a flat textured target, while rooms lose pixels on dark, shiny and edge surfaces.
The 128 px width matches the env's default; the height follows the 58 deg vertical field of
view through the pinhole model (``height_for_vfov``). Its 0.1 s perception latency (capture
to map) is a chosen figure, one control period: a 30 fps frame is at least 33 ms old when
it arrives, USB cameras' visual latency is "in the order of tens-hundreds of milliseconds"
(Intel's rs-latency-tool notes), and depth still has to be turned into voxels. ``short``:
the 3.2 m mapped range and 90 deg HFOV of Habitat exploration work (Occupancy Anticipation,
ECCV 2020) with a Kinect-class quadratic noise term (Nguyen, Izadi and Lovell, 3DIMPVT
2012: sigma_z ~ 0.0012 + 0.0019 (z - 0.4)^2 m; the quadratic term kept). ``ideal`` is
``CameraConfig()`` exactly (256 x 256); the env and episodes default to its 128 x 128
version.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

from scenesense_explore.sensors.camera import CameraConfig

D435_HFOV_DEG = 87.0  # Intel D435 datasheet, depth field of view (H)
D435_VFOV_DEG = 58.0  # Intel D435 datasheet, depth field of view (V)
D435_MIN_Z_M = 0.28  # Intel D435 datasheet, Min-Z at 1280 x 720
D435_SIGMA_PER_M = 0.01  # 2 % at 2 m as one sigma: 0.04 m = 0.01 / m x (2 m)^2
D435_LATENCY_S = 0.1  # capture to map: a chosen figure (see above), one control period
KINECT_SIGMA_PER_M = 0.0019  # Nguyen et al. 2012, quadratic term of the axial noise


def height_for_vfov(width: int, hfov_deg: float, vfov_deg: float) -> int:
    """Image height (pixels) that gives a pinhole camera of this width and horizontal field
    of view the vertical field of view ``vfov_deg`` (square pixels)."""
    ratio = math.tan(math.radians(vfov_deg) / 2) / math.tan(math.radians(hfov_deg) / 2)
    return max(1, round(width * ratio))


# vertical fields of view that presets keep when only their width is overridden
_PRESET_VFOV_DEG = {"d435": D435_VFOV_DEG}

CAMERA_PRESETS: MappingProxyType[str, CameraConfig] = MappingProxyType(
    {
        "ideal": CameraConfig(),
        "d435": CameraConfig(
            width=128,
            height=height_for_vfov(128, D435_HFOV_DEG, D435_VFOV_DEG),
            hfov_deg=D435_HFOV_DEG,
            max_range=4.0,
            min_range=D435_MIN_Z_M,
            depth_noise_quadratic=D435_SIGMA_PER_M,
            dropout=0.05,
            latency=D435_LATENCY_S,
        ),
        "short": CameraConfig(
            width=128,
            height=128,
            hfov_deg=90.0,
            max_range=3.2,
            depth_noise_quadratic=KINECT_SIGMA_PER_M,
        ),
    }
)


def camera_preset(name_or_config: str | CameraConfig, **overrides) -> CameraConfig:
    """A preset by name (``CAMERA_PRESETS``), or a given config, with fields overridden.

    Overriding only ``width`` of a preset with a vertical field of view (``d435``) recomputes
    the height to keep it. Unknown names and fields raise ValueError naming the allowed ones;
    out-of-range values raise CameraConfig's errors."""
    fields = {f.name for f in dataclasses.fields(CameraConfig)}
    unknown = set(overrides) - fields
    if unknown:
        raise ValueError(
            f"unknown camera setting(s) {sorted(unknown)}; allowed: {', '.join(sorted(fields))}"
        )
    if isinstance(name_or_config, CameraConfig):
        return dataclasses.replace(name_or_config, **overrides)
    if name_or_config not in CAMERA_PRESETS:
        raise ValueError(
            f"unknown camera preset {name_or_config!r}; choose one of: {', '.join(CAMERA_PRESETS)}"
        )
    base = CAMERA_PRESETS[name_or_config]
    vfov = _PRESET_VFOV_DEG.get(name_or_config)
    if (
        vfov is not None
        and "height" not in overrides
        and ("width" in overrides or "hfov_deg" in overrides)
    ):
        overrides["height"] = height_for_vfov(
            overrides.get("width", base.width), overrides.get("hfov_deg", base.hfov_deg), vfov
        )
    return dataclasses.replace(base, **overrides)
