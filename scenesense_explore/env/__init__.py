"""Env: the Gymnasium exploration environment, its MuJoCo robot and top-down pictures."""

from scenesense_explore.env.exploration import (
    ACTION_TYPES,
    DISCRETE_ACTIONS,
    OBSERVATION_KEYS,
    SceneSenseExploreEnv,
)
from scenesense_explore.env.robot import Robot, RobotConfig, boxes_from_voxels
from scenesense_explore.env.topdown import map_picture

__all__ = [
    "ACTION_TYPES",
    "DISCRETE_ACTIONS",
    "OBSERVATION_KEYS",
    "Robot",
    "RobotConfig",
    "SceneSenseExploreEnv",
    "boxes_from_voxels",
    "map_picture",
]
