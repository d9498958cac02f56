"""Runners: episodes (a planner plugin drives the env's robot), predictor data generation and
episode reports. The room above the env, the predictor and the planners."""

from scenesense_explore.runners.episode import (
    LATENCY_KINDS,
    LOOPS,
    EpisodeConfig,
    EpisodeResult,
    EpisodeRunner,
    LatencyModel,
    LoopConfig,
    run_episode,
)

__all__ = [
    "LATENCY_KINDS",
    "LOOPS",
    "EpisodeConfig",
    "EpisodeResult",
    "EpisodeRunner",
    "LatencyModel",
    "LoopConfig",
    "run_episode",
]
