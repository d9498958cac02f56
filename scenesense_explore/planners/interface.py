"""The narrow interface between the exploration loop and a planner plugin.

A planner turns the running map and the robot's pose (and, optionally, a predicted layer of
the unknown space) into a ``Plan``: a path to follow, the goal it ends at and the point to
face there. The loop in ``scenesense_explore.runners`` calls ``plan`` once per replanning
cycle and ``still_valid`` to ask whether the path it is following may still be followed; it
knows nothing else about the planner, so every method runs in the same loop.

Two hooks are optional: ``record_pose(pose, voxel_size)`` after every control step (the
frontier explorer marks the footprint the robot has swept as known free), and
``arrived(plan, occ_map)`` when the robot has reached a goal and faced it in the
stop-and-plan loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

PLAN_STATUSES = (
    "ok",  # a path to follow (a single point: turn in place to face ``face``)
    "escape",  # inside the safety margin: a short path out, to follow precisely
    "no_frontiers",  # nothing left to explore: the episode ends
    "no_reachable_frontier",
    "no_path",
    "start_in_collision",
)


@dataclass
class Candidate:
    """A goal the planner scored this cycle: where, and how much it is worth."""

    goal: np.ndarray  # (2,) x, y in metres
    utility: float
    face: np.ndarray | None = None  # (2,) what the goal looks at (a frontier's centre)


@dataclass
class Plan:
    """The outcome of one planning cycle.

    ``utility`` is the planner's own score of the goal (higher is better); ``candidates`` are
    the goals it scored this cycle, so the loop can tell whether the goal it is heading for
    is still wanted and how it compares. ``look_on_arrival`` asks the loop to turn in place
    until ``face`` is ahead once the path's end is reached.
    """

    status: str
    path: np.ndarray | None = None  # (N, 2) polyline in metres, starting at the robot
    goal: np.ndarray | None = None  # (2,) where the path ends
    face: np.ndarray | None = None  # (2,) the point to look at from the goal
    utility: float = 0.0
    look_on_arrival: bool = False
    candidates: list[Candidate] = field(default_factory=list)
    overlays: dict[str, np.ndarray] = field(default_factory=dict)  # for pictures
    compute_s: float = 0.0  # wall-clock seconds the planner took
    detail: Any = None  # planner-specific (the frontier explorer keeps its Frontier here)

    def __post_init__(self) -> None:
        if self.status not in PLAN_STATUSES:
            raise ValueError(f"plan status must be one of {PLAN_STATUSES}, got {self.status!r}")
        if self.status in ("ok", "escape"):
            if self.path is None or np.ndim(self.path) != 2 or np.shape(self.path)[1] != 2:
                raise ValueError(f"a {self.status!r} plan needs an (N, 2) path")
            if self.goal is None:
                self.goal = np.asarray(self.path[-1], float)

    @property
    def followable(self) -> bool:
        return self.status in ("ok", "escape")


@runtime_checkable
class Planner(Protocol):
    """What the exploration loop needs of a planner plugin."""

    def plan(self, occ_map: Any, pose: np.ndarray, prior: Any = None) -> Plan:
        """Plan from the running map (an ``OccupancyMap``) and the pose (x, y, yaw);
        ``prior`` is a predicted layer of the unknown space, or None."""
        ...

    def still_valid(self, occ_map: Any, pose: np.ndarray, plan: Plan) -> bool:
        """May the robot keep following the rest of ``plan`` from ``pose``?"""
        ...


def timed(plan: Plan, started_s: float) -> Plan:
    """``plan`` with its ``compute_s`` set: the seconds since ``started_s``
    (``time.perf_counter``)."""
    plan.compute_s = time.perf_counter() - started_s
    return plan


def escape_point(
    xy: np.ndarray, is_free: Callable[[np.ndarray], bool], max_distance: float = 0.6
) -> np.ndarray | None:
    """The nearest point ``is_free`` accepts on rings around ``xy`` (5 cm apart, 24 headings
    each), for a robot that has drifted inside its safety margin; None within
    ``max_distance`` metres."""
    for radius in np.arange(0.05, max_distance + 1e-9, 0.05):
        for angle in np.linspace(0, 2 * np.pi, 24, endpoint=False):
            p = xy + radius * np.array([np.cos(angle), np.sin(angle)])
            if is_free(p):
                return p
    return None
