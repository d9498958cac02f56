"""Geometric path planning with OMPL over the map's bounds (R² state space)."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou

from scenesense_explore.planners.collision import segment_clear

PLANNERS: dict[str, Callable] = {
    "RRTConnect": og.RRTConnect,
    "RRTstar": og.RRTstar,
    "InformedRRTstar": og.InformedRRTstar,
    "BITstar": og.BITstar,
    "PRMstar": og.PRMstar,
}
# PRM* checks for solutions in a second thread. A Python termination condition called from
# that thread would wait for the GIL that solve() holds, so these planners get OMPL's own
# timed condition instead: bounded by time, hence not bit-deterministic.
TIMED_PLANNERS = frozenset({"PRMstar"})

_SEEDED: list[int] = []


def seed_ompl(seed: int) -> bool:
    """Seed OMPL's global random stream. OMPL accepts this only before its first random
    number in the process; after that its stream simply continues, so bit-identical reruns
    of an episode need a fresh process (the CLI and the experiment runner start one per
    episode). Returns whether the seed took effect."""
    if _SEEDED:
        return _SEEDED[0] == seed
    with _ompl_log(ou.LogLevel.LOG_NONE):
        ou.RNG.setSeed(int(seed) % (2**31 - 2) + 1)
    _SEEDED.append(seed)
    return True


@contextmanager
def _ompl_log(level):
    """OMPL's global log level set for a block and restored after it: OMPL logs every
    planner's progress at its default level, which would flood an episode's output."""
    previous = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


@dataclass(frozen=True)
class OmplConfig:
    """Planner choice and budget. ``iterations`` bounds the planner's termination checks,
    which makes runs deterministic for a seed; planners in ``TIMED_PLANNERS`` use
    ``time_budget_s`` instead. ``check_step`` is the motion-check spacing."""

    planner: str = "RRTConnect"
    iterations: int = 4000
    time_budget_s: float = 0.1
    check_step: float = 0.05  # metres
    simplify: bool = True

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"unknown planner {self.planner!r}; choose from {sorted(PLANNERS)}")
        if self.iterations < 1:
            raise ValueError("iterations must be >= 1")


def plan_path(
    is_free: Callable[[float, float], bool],
    start: np.ndarray,
    goal: np.ndarray,
    bounds_xy: np.ndarray,
    config: OmplConfig,
) -> np.ndarray | None:
    """A collision-free polyline (N, 2) from start to goal, or None if none was found within
    the budget (an approximate solution does not count)."""
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    for axis in range(2):
        bounds.setLow(axis, float(bounds_xy[0][axis]))
        bounds.setHigh(axis, float(bounds_xy[1][axis]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(lambda s: is_free(s[0], s[1]))
    info = setup.getSpaceInformation()
    # OMPL spaces motion checks at this fraction of the space's maximum extent (its diagonal)
    extent = space.getMaximumExtent()
    info.setStateValidityCheckingResolution(min(0.5, config.check_step / max(extent, 1e-6)))
    s, g = space.allocState(), space.allocState()
    s[0], s[1] = float(start[0]), float(start[1])
    g[0], g[1] = float(goal[0]), float(goal[1])
    setup.setStartAndGoalStates(s, g)
    planner = PLANNERS[config.planner](info)
    setup.setPlanner(planner)
    budget = [0]

    def exhausted() -> bool:
        budget[0] += 1
        return budget[0] > config.iterations

    with _ompl_log(ou.LogLevel.LOG_WARN):
        if config.planner in TIMED_PLANNERS:
            setup.solve(ob.timedPlannerTerminationCondition(config.time_budget_s))
        else:
            setup.solve(ob.PlannerTerminationCondition(exhausted))
    if not setup.haveExactSolutionPath():
        return None
    path = setup.getSolutionPath()
    points = np.array(
        [[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())]
    )
    return shortcut(points, is_free, config.check_step) if config.simplify else points


def shortcut(path: np.ndarray, is_free: Callable[[float, float], bool], step: float) -> np.ndarray:
    """Deterministic simplification: from each kept waypoint jump to the farthest later one
    reachable in a straight, collision-free line."""

    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not segment_clear(is_free, path[i], path[j], step):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)
