"""Geometric path planning with OMPL over the map's bounds (R² state space)."""

from __future__ import annotations

import itertools
import math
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


class SoftCost:
    """An extra cost per metre driven through each column of a grid (metres of path per metre:
    the soft-obstacle weight times the predicted occupancy), integrated along motions at a
    quarter of the grid's resolution, so that no segment slips through a soft wall between two
    samples. Column (i, j) spans ``origin + [i, i + 1) * resolution``; outside costs nothing.
    """

    def __init__(self, cost: np.ndarray, origin: np.ndarray, resolution: float) -> None:
        cost = np.nan_to_num(np.asarray(cost, dtype=np.float64), nan=0.0)
        if cost.ndim != 2 or (cost < 0).any():
            raise ValueError("soft cost must be a 2-D grid of values >= 0")
        self.shape = cost.shape
        self._flat = cost.ravel().tolist()  # plain floats: the callback runs ~10^4 times/s
        self.ox, self.oy = float(origin[0]), float(origin[1])
        self.resolution = float(resolution)
        self.step = self.resolution / 4

    def segment(self, ax: float, ay: float, bx: float, by: float) -> float:
        """Length of the segment plus its integrated extra cost (metres)."""
        length = math.hypot(bx - ax, by - ay)
        n = max(1, math.ceil(length / self.step))
        ds = length / n
        nx, ny, res, flat = self.shape[0], self.shape[1], self.resolution, self._flat
        total = 0.0
        for k in range(n):
            t = (k + 0.5) / n
            i = math.floor((ax + t * (bx - ax) - self.ox) / res)
            j = math.floor((ay + t * (by - ay) - self.oy) / res)
            if 0 <= i < nx and 0 <= j < ny:
                total += flat[i * ny + j]
        return length + total * ds

    def path(self, points: np.ndarray) -> float:
        """Cost of a polyline."""
        return sum(
            self.segment(float(a[0]), float(a[1]), float(b[0]), float(b[1]))
            for a, b in itertools.pairwise(np.asarray(points, float))
        )


class _SoftObjective(ob.OptimizationObjective):
    """Path length plus the soft cost along each motion. Path length is the motion-cost
    heuristic (admissible, since the soft cost only adds), which BIT* uses."""

    def __init__(self, info, soft: SoftCost) -> None:
        super().__init__(info)
        self.soft = soft

    def stateCost(self, state) -> ob.Cost:
        return ob.Cost(0.0)

    def motionCost(self, a, b) -> ob.Cost:
        return ob.Cost(self.soft.segment(a[0], a[1], b[0], b[1]))

    def motionCostHeuristic(self, a, b) -> ob.Cost:
        return ob.Cost(math.hypot(b[0] - a[0], b[1] - a[1]))


def plan_path(
    is_free: Callable[[float, float], bool],
    start: np.ndarray,
    goal: np.ndarray,
    bounds_xy: np.ndarray,
    config: OmplConfig,
    soft: SoftCost | None = None,
) -> np.ndarray | None:
    """A collision-free polyline (N, 2) from start to goal, or None if none was found within
    the budget (an approximate solution does not count). With ``soft``, an optimising planner
    minimises length plus the soft cost (``RRTConnect`` ignores objectives: refused)."""
    if soft is not None and config.planner == "RRTConnect":
        raise ValueError("RRTConnect ignores cost objectives: use RRTstar, BITstar or similar")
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
    objective = None
    if soft is not None:
        objective = _SoftObjective(info, soft)
        setup.setOptimizationObjective(objective)
    planner = PLANNERS[config.planner](info)
    setup.setPlanner(planner)
    budget = [0]

    def exhausted() -> bool:
        budget[0] += 1
        return budget[0] > config.iterations

    # BIT* warns, once per solve, that the soft objective has no cost-to-go heuristic (these
    # bindings cannot set one from Python); it uses the motion-cost heuristic, so that is noise
    with _ompl_log(ou.LogLevel.LOG_WARN if soft is None else ou.LogLevel.LOG_ERROR):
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
    if not config.simplify:
        return points
    return shortcut(points, is_free, config.check_step, soft)


def shortcut(
    path: np.ndarray,
    is_free: Callable[[float, float], bool],
    step: float,
    soft: SoftCost | None = None,
) -> np.ndarray:
    """Deterministic simplification: from each kept waypoint jump to the farthest later one
    reachable in a straight, collision-free line (with ``soft``, also no costlier than the
    stretch it replaces, so the path's cost never rises)."""

    def cheaper(i: int, j: int) -> bool:
        if soft is None:
            return True
        a, b = path[i], path[j]
        return soft.segment(a[0], a[1], b[0], b[1]) <= soft.path(path[i : j + 1]) + 1e-9

    out, i = [path[0]], 0
    while i < len(path) - 1:
        j = len(path) - 1
        while j > i + 1 and not (segment_clear(is_free, path[i], path[j], step) and cheaper(i, j)):
            j -= 1
        out.append(path[j])
        i = j
    return np.array(out)
