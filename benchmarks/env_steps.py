"""Env steps per second (RGB-D render + map update + physics) against Habitat-sim's figure.

Anchor: Habitat-sim's README reports 2,050 RGB-D frames/s at 128 x 128 in one process on a
GPU. We measure SceneSenseExplore-v0 on this CPU: one process at 128 px (the median of five
consecutive 600-step runs of one episode, since neighbours on this shared VM move single runs
by about 5 %) and 256 px, a 2-env AsyncVectorEnv at 128 px, two independent env processes,
and where a 128 px step spends its time; and ``SceneSensePredictExplore-v0``, the env with
the predicted window around the robot in its observation (diffusion K = 1, and the heuristic).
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


def single(resolution: int, steps: int, repeats: int = 1) -> list[float]:
    """Steps per second of one env in this process, for each of ``repeats`` consecutive timed
    runs of ``steps`` steps (one episode, after 20 warm-up steps)."""
    env = gym.make(
        "SceneSenseExplore-v0",
        house=HOUSE,
        camera=CameraConfig(width=resolution, height=resolution),
    ).unwrapped
    env.reset(seed=0)
    for t in range(20):
        env.step(policy(t))
    rates, t_step = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            *_, terminated, truncated, _ = env.step(policy(t_step))
            t_step += 1
            if terminated or truncated:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
    return rates


def breakdown(steps: int) -> dict[str, float]:
    """Milliseconds per 128 px step spent in each part, the env's own step order replayed.
    ``render`` is the whole RGB-D frame; ``ray_cast_alone`` times Open3D's ``cast_rays`` on
    the same rays again, for how much of ``render`` it is."""
    env = gym.make(
        "SceneSenseExplore-v0", house=HOUSE, camera=CameraConfig(width=128, height=128)
    ).unwrapped
    env.reset(seed=0)
    names = ("physics", "render", "ray_cast_alone", "map_update", "coverage", "crop")
    parts = dict.fromkeys(names, 0.0)
    cam = env.camera
    for t in range(steps):
        t0 = time.perf_counter()
        env._act(policy(t))
        t1 = time.perf_counter()
        x, y, yaw = env.robot.pose
        frame = cam.render(x, y, yaw)
        t2 = time.perf_counter()
        cam._scene.cast_rays(cam._rays_tensor)
        t3 = time.perf_counter()
        stats = env.map.integrate(frame)
        t4 = time.perf_counter()
        env.coverage.update(stats.new_keys)
        t5 = time.perf_counter()
        env.map.crop(env.robot.pose[:2], env.crop_shape)
        t6 = time.perf_counter()
        for key, dt in zip(
            names, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5), strict=True
        ):
            parts[key] += dt
    return {key: round(1e3 * v / steps, 3) for key, v in parts.items()}


def make(rank: int):
    return lambda: gym.make(
        "SceneSenseExplore-v0", house=HOUSE + 10 * rank, camera=CameraConfig(width=128, height=128)
    )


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


def _single_128(rank: int) -> float:
    return single(128, 1000)[0]


def processes(n: int = 2) -> float:
    """Total steps/s of ``n`` independent env processes (no vector env between them): the
    throughput left once the AsyncVectorEnv's per-step round trip is taken away."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(n) as pool:
        return float(sum(pool.map(_single_128, range(n))))


def with_predictions(source: str, steps: int = 300) -> float:
    """Steps per second of ``SceneSensePredictExplore-v0`` at 128 px: the env plus one
    window predicted around the robot every simulated second (10 steps)."""
    env = gym.make(
        "SceneSensePredictExplore-v0",
        house=HOUSE,
        camera=CameraConfig(width=128, height=128),
        source=source,
        period_s=1.0,
    )
    env.reset(seed=0)
    for t in range(20):
        env.step(policy(t))
    t0 = time.perf_counter()
    for t in range(steps):
        *_, terminated, truncated, _ = env.step(policy(t))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main() -> dict:
    # The headline is the median of five runs: on this shared VM single runs vary by ~5 %.
    runs_128 = single(128, 600, repeats=5)
    s128 = float(np.median(runs_128))
    s256 = float(np.median(single(256, 200, repeats=3)))
    vec = vector(750)
    procs = processes()
    parts = breakdown(500)
    predicted = {source: with_predictions(source) for source in ("scenesense", "heuristic")}
    result = {
        "benchmark": "env_steps",
        "steps_per_s_128": round(s128, 1),
        "steps_per_s_128_runs": [round(r, 1) for r in runs_128],
        "steps_per_s_256": round(s256, 1),
        "vector_steps_per_s": round(vec, 1),
        "two_processes_steps_per_s": round(procs, 1),
        "habitat_fps_128": HABITAT_FPS_128,
        "ratio_128_vs_habitat": round(s128 / HABITAT_FPS_128, 3),
        "target_steps_per_s_128": 500,
        "ratio_128_vs_target": round(s128 / 500, 3),
        "breakdown_128_ms": parts,
        "predict_env_steps_per_s_128": {k: round(v, 1) for k, v in predicted.items()},
    }
    print(
        f"128 px: {s128:.0f} steps/s (median of 5 runs, {min(runs_128):.0f}-{max(runs_128):.0f}; "
        f"{s128 / 500:.2f}x the 500 target, {s128 / HABITAT_FPS_128:.2f}x Habitat-sim's GPU "
        f"figure), "
        f"256 px: {s256:.0f} steps/s, 2-env async: {vec:.0f} steps/s, "
        f"2 independent processes: {procs:.0f} steps/s"
    )
    print("128 px step, ms per part: " + ", ".join(f"{k} {v:.2f}" for k, v in parts.items()))
    print(
        "SceneSensePredictExplore-v0 at 128 px, one window a simulated second: "
        + ", ".join(f"{k} {v:.0f} steps/s" for k, v in predicted.items())
    )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
