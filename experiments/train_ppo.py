"""Train a small PPO agent (stable-baselines3) on SceneSenseExplore-v0 for a short budget.

The agent sees the local map flattened to a top-down 40 x 40 picture (per column: -1 unknown,
0 free, 1 occupied in the robot's height band) plus its pose, and takes discrete Habitat-style
actions. Install the extra first: ``pip install -e ".[rl]"``.

    python experiments/train_ppo.py --steps 20000 --envs 2
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import scenesense_explore  # noqa: F401  (registers the env)
from scenesense_explore.mapping import column_states
from scenesense_explore.sensors import CameraConfig


class TopDownObservation(gym.ObservationWrapper):
    """Dict(pose, local_map) -> one float vector: the column states of the crop and the pose."""

    def __init__(self, env: gym.Env, band: tuple[int, int] = (1, 11)) -> None:
        super().__init__(env)
        nx, ny, _ = env.observation_space["local_map"].shape
        self.band = band
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (nx * ny + 3,), np.float32)

    def observation(self, obs):
        crop = obs["local_map"][:, :, self.band[0] : self.band[1]]
        column = column_states(crop)
        x, y, yaw = obs["pose"]
        pose = np.array([np.tanh(x / 20), np.tanh(y / 20), yaw / np.pi], np.float32)
        return np.concatenate([column.ravel().astype(np.float32), pose])


def make_env(seed: int, split: str = "train"):
    def thunk():
        env = gym.make(
            "SceneSenseExplore-v0",
            house=None,
            split=split,
            action_type="discrete",
            observations=("pose", "local_map"),
            camera=CameraConfig(width=64, height=64),
            max_episode_steps=200,
        )
        env = TopDownObservation(env)
        env.reset(seed=seed)
        return env

    return thunk


def train(steps: int = 2048, envs: int = 1, seed: int = 0) -> dict:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    fns = [make_env(seed + i) for i in range(envs)]
    vec = VecMonitor(SubprocVecEnv(fns, start_method="spawn") if envs > 1 else DummyVecEnv(fns))
    model = PPO(
        "MlpPolicy",
        vec,
        n_steps=max(64, min(512, steps // envs)),
        batch_size=64,
        seed=seed,
        verbose=0,
        policy_kwargs={"net_arch": [128, 128]},
    )
    model.learn(total_timesteps=steps, progress_bar=False)
    returns = [ep["r"] for ep in model.ep_info_buffer]
    vec.close()
    return {
        "steps": int(model.num_timesteps),
        "episodes": len(returns),
        "mean_episode_return_m3": float(np.mean(returns)) if returns else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--envs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(json.dumps(train(args.steps, args.envs, args.seed)))


if __name__ == "__main__":
    main()
