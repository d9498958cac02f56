"""Sensors: an RGB-D camera rendered by ray casting over house meshes, and named presets."""

from scenesense_explore.sensors.camera import CameraConfig, Frame, RGBDCamera, camera_rotation
from scenesense_explore.sensors.presets import CAMERA_PRESETS, camera_preset, height_for_vfov

__all__ = [
    "CAMERA_PRESETS",
    "CameraConfig",
    "Frame",
    "RGBDCamera",
    "camera_preset",
    "camera_rotation",
    "height_for_vfov",
]
