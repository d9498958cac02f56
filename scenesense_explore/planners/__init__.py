"""Planner plugins: the ``Planner`` interface, the frontier explorer (frontiers, OMPL path
planning, fcl collision checking), the clairvoyant reference, the path follower, and the
registry of plugins and methods. Nothing here imports the env, MuJoCo or torch."""

from scenesense_explore.planners.clairvoyant import ClairvoyantConfig, ClairvoyantPlanner
from scenesense_explore.planners.collision import POLICIES, FclCollisionChecker
from scenesense_explore.planners.explorer import GOAL_RULES, ExplorerConfig, FrontierExplorer
from scenesense_explore.planners.follower import (
    FollowerConfig,
    PathFollower,
    distance_to_polyline,
    heading_error,
    polyline_length,
    polyline_prefix,
    polyline_suffix,
    turning_arc,
)
from scenesense_explore.planners.frontiers import Frontier
from scenesense_explore.planners.interface import PLAN_STATUSES, Candidate, Plan, Planner
from scenesense_explore.planners.ompl_planner import (
    PLANNERS,
    OmplConfig,
    SoftCost,
    plan_path,
    seed_ompl,
)
from scenesense_explore.planners.predictive import PredictiveConfig, PredictiveExplorer
from scenesense_explore.planners.registry import (
    ENTRY_POINT_GROUP,
    METHODS,
    Method,
    make_method,
    make_planner,
    method_names,
    planner_names,
    register_method,
    register_planner,
    resolve_method,
)
from scenesense_explore.planners.trusted import TRUSTS, stop_speed, trusted_length

__all__ = [
    "ENTRY_POINT_GROUP",
    "GOAL_RULES",
    "METHODS",
    "PLANNERS",
    "PLAN_STATUSES",
    "POLICIES",
    "TRUSTS",
    "Candidate",
    "ClairvoyantConfig",
    "ClairvoyantPlanner",
    "ExplorerConfig",
    "FclCollisionChecker",
    "FollowerConfig",
    "Frontier",
    "FrontierExplorer",
    "Method",
    "OmplConfig",
    "PathFollower",
    "Plan",
    "Planner",
    "PredictiveConfig",
    "PredictiveExplorer",
    "SoftCost",
    "distance_to_polyline",
    "heading_error",
    "make_method",
    "make_planner",
    "method_names",
    "plan_path",
    "planner_names",
    "polyline_length",
    "polyline_prefix",
    "polyline_suffix",
    "register_method",
    "register_planner",
    "resolve_method",
    "seed_ompl",
    "stop_speed",
    "trusted_length",
    "turning_arc",
]
