"""Planners: frontiers, OMPL path planning, fcl collision checking and the episode runner."""

from scenesense_explore.planners.collision import POLICIES, FclCollisionChecker
from scenesense_explore.planners.episode import (
    LATENCY_KINDS,
    EpisodeConfig,
    EpisodeResult,
    LatencyModel,
    run_episode,
)
from scenesense_explore.planners.explorer import GOAL_RULES, ExplorerConfig, FrontierExplorer, Plan
from scenesense_explore.planners.follower import FollowerConfig, PathFollower
from scenesense_explore.planners.frontiers import Frontier
from scenesense_explore.planners.ompl_planner import PLANNERS, OmplConfig, plan_path, seed_ompl

__all__ = [
    "GOAL_RULES",
    "LATENCY_KINDS",
    "PLANNERS",
    "POLICIES",
    "EpisodeConfig",
    "EpisodeResult",
    "ExplorerConfig",
    "FclCollisionChecker",
    "FollowerConfig",
    "Frontier",
    "FrontierExplorer",
    "LatencyModel",
    "OmplConfig",
    "PathFollower",
    "Plan",
    "plan_path",
    "run_episode",
    "seed_ompl",
]
