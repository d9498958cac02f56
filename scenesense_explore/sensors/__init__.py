"""Sensors: an RGB-D camera rendered by ray casting over house meshes."""

from scenesense_explore.sensors.camera import CameraConfig, Frame, RGBDCamera, camera_rotation

__all__ = ["CameraConfig", "Frame", "RGBDCamera", "camera_rotation"]
