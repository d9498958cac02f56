"""An RL observation with predictions: the env's observations plus the predicted layer around
the robot, for agents that learn with predicted occupancy.

``PredictedLayerObservation`` wraps a ``SceneSenseExploreEnv``; every ``period_s`` of
simulated time it predicts the window centred at the robot (through the same worker, sources
and layer as the planners use) and adds ``predicted``: float32 (40, 40, 23), the occupancy
probability of each voxel of the window around the robot: 1 or 0 where the map has observed
it, the fused prediction where it has not, ``unknown_value`` where nothing predicts it.
Registered as ``SceneSensePredictExplore-v0``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from scenesense_explore.env import SceneSenseExploreEnv
from scenesense_explore.mapping import OCCUPIED, UNKNOWN, PredictedLayer
from scenesense_explore.runners.latency import LatencyModel
from scenesense_explore.runners.prediction import (
    GROUND_TRUTH_SOURCES,
    WINDOW_SHAPE,
    PredictionConfig,
    PredictionWorker,
    make_source,
)


class PredictedLayerObservation(gym.Wrapper):
    """Adds the ``predicted`` window around the robot to a Dict observation."""

    def __init__(
        self,
        env: SceneSenseExploreEnv,
        source: str = "scenesense",
        k: int = 1,
        period_s: float = 1.0,
        latency: LatencyModel | None = None,
        unknown_value: float = 0.5,
    ) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, spaces.Dict):
            raise TypeError("PredictedLayerObservation needs a Dict observation space")
        if not 0.0 <= unknown_value <= 1.0:
            raise ValueError("unknown_value must be a probability in [0, 1]")
        self.config = PredictionConfig(source=source, k=k, windows=1, period_s=period_s)
        self.latency = latency or LatencyModel("zero")
        self.unknown_value = float(unknown_value)
        self.observation_space = spaces.Dict(
            {
                **env.observation_space.spaces,
                "predicted": spaces.Box(0.0, 1.0, WINDOW_SHAPE, np.float32),
            }
        )
        self._source = None
        self.worker: PredictionWorker | None = None
        self.layer: PredictedLayer | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        base = self.env.unwrapped
        if self._source is None or self.config.source in GROUND_TRUTH_SOURCES:
            self._source = make_source(self.config, base.house.ground_truth)
        self.layer = PredictedLayer(base.map.voxel_size, self.config.newest_weight)
        worker_seed = int(base.np_random.integers(2**31 - 1))
        self.worker = PredictionWorker(
            self._source, self.config, self.layer, self.latency, worker_seed
        )
        return self._with_prediction(obs), info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._with_prediction(obs), reward, terminated, truncated, info

    def _with_prediction(self, obs: dict) -> dict:
        base = self.env.unwrapped
        pose = base.robot.pose
        self.layer.forget_keys(base.last_scan.new_keys)
        self.worker.step(base.map, base.sim_time, [pose[:2]])
        key = base.map.crop_first_key(pose[:2], WINDOW_SHAPE)
        state = base.map.crop_keys(key, WINDOW_SHAPE)
        predicted = self.layer.window(key, WINDOW_SHAPE)
        window = np.where(np.isfinite(predicted), predicted, self.unknown_value)
        window = np.where(state == UNKNOWN, window, (state == OCCUPIED).astype(np.float32))
        return {**obs, "predicted": window.astype(np.float32)}


def make_predict_env(
    source: str = "scenesense",
    k: int = 1,
    period_s: float = 1.0,
    unknown_value: float = 0.5,
    **env_kwargs: Any,
) -> PredictedLayerObservation:
    """The registered ``SceneSensePredictExplore-v0``: the exploration env (``env_kwargs``)
    wrapped with the predicted window around the robot."""
    env_kwargs.setdefault("observations", ("pose", "local_map"))
    return PredictedLayerObservation(
        SceneSenseExploreEnv(**env_kwargs), source, k, period_s, unknown_value=unknown_value
    )
