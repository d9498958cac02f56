"""Runners: episodes (a planner plugin drives the env's robot), predictor data generation and
episode reports. The room above the env, the predictor and the planners."""

from scenesense_explore.runners.episode import (
    LOOPS,
    EpisodeConfig,
    EpisodeResult,
    EpisodeRunner,
    LoopConfig,
    Mode,
    RunnerState,
    run_episode,
)
from scenesense_explore.runners.latency import LATENCY_KINDS, LatencyModel

__all__ = [
    "LATENCY_KINDS",
    "LOOPS",
    "EpisodeConfig",
    "EpisodeResult",
    "EpisodeRunner",
    "LatencyModel",
    "LoopConfig",
    "Mode",
    "RunnerState",
    "run_episode",
]
