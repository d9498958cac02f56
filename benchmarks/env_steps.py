"""Env steps per second (RGB-D render + map update + physics) against Habitat-sim's figure.

Anchor: Habitat-sim's README reports 2,050 RGB-D frames/s at 128 x 128 in one process on a
GPU. We measure SceneSenseExplore-v0 on this CPU: one process at 128 and 256 px, and a
2-env AsyncVectorEnv at 128 px.
"""

from __future__ import annotations

import json
import time

import gymnasium as gym
import numpy as np

import scenesense_explore  # noqa: F401
from scenesense_explore.houses import seeds_for
from scenesense_explore.sensors import CameraConfig

HABITAT_FPS_128 = 2050.0
HOUSE = seeds_for("test", 1)[0]


def policy(t: int) -> np.ndarray:
    """A fixed wandering command: forward with a slowly varying turn."""
    return np.array([0.6, 0.8 * np.sin(t / 15)], np.float32)


def single(resolution: int, steps: int) -> float:
    env = gym.make("SceneSenseExplore-v0", house=HOUSE,
                   camera=CameraConfig(width=resolution, height=resolution)).unwrapped  # fmt: skip
    env.reset(seed=0)
    for t in range(20):
        env.step(policy(t))
    t0 = time.perf_counter()
    for t in range(steps):
        *_, terminated, truncated, _ = env.step(policy(t))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def make(rank: int):
    return lambda: gym.make("SceneSenseExplore-v0", house=HOUSE + 10 * rank,
                            camera=CameraConfig(width=128, height=128))  # fmt: skip


def vector(steps: int, n: int = 2) -> float:
    venv = gym.vector.AsyncVectorEnv([make(i) for i in range(n)], context="spawn")
    venv.reset(seed=0)
    for t in range(20):
        venv.step(np.stack([policy(t)] * n))
    t0 = time.perf_counter()
    for t in range(steps):
        venv.step(np.stack([policy(t)] * n))
    rate = steps * n / (time.perf_counter() - t0)
    venv.close()
    return rate


def main() -> dict:
    s128 = single(128, 1500)
    s256 = single(256, 500)
    vec = vector(750)
    result = {
        "benchmark": "env_steps",
        "steps_per_s_128": round(s128, 1),
        "steps_per_s_256": round(s256, 1),
        "vector_steps_per_s": round(vec, 1),
        "habitat_fps_128": HABITAT_FPS_128,
        "ratio_128_vs_habitat": round(s128 / HABITAT_FPS_128, 3),
        "target_steps_per_s_128": 500,
    }
    print(f"128 px: {s128:.0f} steps/s ({s128 / HABITAT_FPS_128:.2f}x Habitat-sim's GPU figure), "
          f"256 px: {s256:.0f} steps/s, 2-env async: {vec:.0f} steps/s")  # fmt: skip
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
