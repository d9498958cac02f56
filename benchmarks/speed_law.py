"""Cost of the speed law bounded by trusted space, per control step, against the env step it
rides on (camera, map update and physics), both timed in the same episode.

safe-optimistic on test house 9 with the cmu-fast robot and the d435 camera (receding
horizon, zero latency): every control step computes how far along the rest of the path the
robot's body stays in observed space and caps the follower's speed. Target: under 1 ms at the
median. Ends with one JSON line.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from scenesense_explore.env import SceneSenseExploreEnv
from scenesense_explore.predictor.hardware import cpu_facts
from scenesense_explore.runners import EpisodeConfig, LatencyModel, LoopConfig
from scenesense_explore.runners import episode as episodes
from scenesense_explore.sensors import camera_preset

TARGET_MS = 1.0


def timed(calls: list[float], function):
    def wrapper(*args, **kwargs):
        t0 = time.perf_counter()
        out = function(*args, **kwargs)
        calls.append(time.perf_counter() - t0)
        return out

    return wrapper


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=40.0, help="simulated seconds")
    args = parser.parse_args()
    caps: list[float] = []
    steps: list[float] = []
    episodes.EpisodeRunner.cap_speed = timed(caps, episodes.EpisodeRunner.cap_speed)
    SceneSenseExploreEnv.step = timed(steps, SceneSenseExploreEnv.step)
    config = EpisodeConfig(
        method="safe-optimistic",
        robot="cmu-fast",
        camera=camera_preset("d435"),
        loop=LoopConfig(kind="receding_horizon"),
        latency=LatencyModel("zero"),
        time_limit_s=args.time_limit,
    )
    t0 = time.perf_counter()
    metrics = episodes.run_episode(9, config).metrics
    cap_ms, step_ms = np.median(caps) * 1e3, np.median(steps) * 1e3
    out = {
        "benchmark": "speed_law",
        "cap_calls": len(caps),
        "cap_median_ms": round(float(cap_ms), 3),
        "cap_p90_ms": round(float(np.percentile(caps, 90) * 1e3), 3),
        "env_step_median_ms": round(float(step_ms), 3),
        "cap_share_of_env_step": round(float(cap_ms / step_ms), 3),
        "cap_ratio_to_1ms_target": round(float(cap_ms / TARGET_MS), 3),
        "speed_capped_steps": metrics["speed_capped_steps"],
        "episode_wall_s": round(time.perf_counter() - t0, 1),
        "cpu": cpu_facts().to_dict(),
    }
    print(
        f"speed law: median {out['cap_median_ms']} ms per control step (p90 "
        f"{out['cap_p90_ms']} ms) over {len(caps)} steps, {out['cap_share_of_env_step']}x the "
        f"env step ({out['env_step_median_ms']} ms); target {TARGET_MS} ms"
    )
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
