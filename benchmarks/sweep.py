"""Sweep throughput: episodes per minute on the local and Ray backends with 1 and 2 workers,
the Ray backend's overhead against the local one, and what a video costs an episode.

Anchor: the local backend with one worker, measured in the same run. The sweep is 6 short
episodes (test house 9, seeds 0-5, ``conservative``, 8 simulated seconds, zero latency), so
process start-up (imports, OMPL, the house) weighs as it does in a real sweep's short tail.
The video figure is one episode of ``optimistic`` on house 9 (150 s limit) with ``--video``
(a frame every 0.5 simulated seconds) and the share of its wall time spent on frames.

    python benchmarks/sweep.py
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from scenesense_explore.runners import EpisodeConfig, LatencyModel, run_episode
from scenesense_explore.runners.sweep import BACKENDS, SweepConfig, run_sweep
from scenesense_explore.runners.video import EpisodeVideo

SWEEP = {
    "time_limit_s": 8.0,
    "seeds": 6,
    "houses": {"seeds": [9]},
    "latency": [{"name": "zero", "kind": "zero"}],
    "methods": [{"name": "conservative"}],
}


def sweep_rate(backend: str, workers: int) -> float:
    """Episodes per minute of the whole sweep, start-up of the backend included."""
    config = SweepConfig.from_dict(SWEEP)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        outcome = run_sweep(config, out, backend=backend, workers=workers, progress=False)
        wall = time.perf_counter() - t0
    assert outcome.failed == 0, "a benchmark episode failed"
    return 60.0 * len(outcome.rows) / wall


def video_cost() -> dict:
    """Wall time of one episode with ``--video``, and the part spent drawing and encoding
    frames (timed around the video callback in the same run: two runs in one process are two
    different episodes, since OMPL seeds once per process)."""
    config = EpisodeConfig(method="optimistic", time_limit_s=150.0, latency=LatencyModel("zero"))
    run_episode(9, EpisodeConfig(time_limit_s=5.0, latency=LatencyModel("zero")))  # warm up
    spent = [0.0]
    with tempfile.TemporaryDirectory() as out:
        video = EpisodeVideo(Path(out) / "video.mp4", config.time_limit_s)

        def timed(env) -> None:
            t = time.perf_counter()
            video(env)
            spent[0] += time.perf_counter() - t

        t0 = time.perf_counter()
        result = run_episode(9, config, on_step=timed)
        t = time.perf_counter()
        video.close()
        spent[0] += time.perf_counter() - t
        wall = time.perf_counter() - t0
    return {
        "video_episode_sim_s": round(result.metrics["sim_time_s"], 1),
        "video_frames": video.writer.frames,
        "episode_with_video_wall_s": round(wall, 2),
        "video_s": round(spent[0], 2),
        "video_ms_per_frame": round(1000 * spent[0] / video.writer.frames, 1),
        # the episode's wall time with the video over its time without the video's share
        "video_overhead_ratio": round(wall / (wall - spent[0]), 3),
    }


def main() -> None:
    rates = {
        f"{backend}_{workers}": sweep_rate(backend, workers)
        for backend in BACKENDS
        for workers in (1, 2)
    }
    anchor = rates["local_1"]
    figures = {f"{k}_episodes_per_min": round(v, 2) for k, v in rates.items()}
    figures.update(
        {
            "anchor": "local backend, 1 worker",
            "local_2_over_local_1": round(rates["local_2"] / anchor, 3),
            "ray_2_over_local_1": round(rates["ray_2"] / anchor, 3),
            # wall time of the Ray backend over the local one, same workers
            "ray_overhead_1_worker": round(anchor / rates["ray_1"], 3),
            "ray_overhead_2_workers": round(rates["local_2"] / rates["ray_2"], 3),
            **video_cost(),
        }
    )
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
