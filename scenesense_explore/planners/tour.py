"""A visiting order over frontiers, as FUEL orders its frontiers: the shortest open tour from
the robot through the best few viewpoints, so that what is near is finished before the robot
leaves it, instead of pockets left behind costing a long way back at the end.

The tour is exact (Held-Karp dynamic programming over subsets) for the handful of frontiers
it orders; costs are grid shortest-path lengths between viewpoints plus, for the first leg,
the turn the robot makes towards it.
"""

from __future__ import annotations

import numpy as np

from scenesense_explore.planners.frontiers import Frontier, path_lengths, turn_to

MAX_TOUR = 10  # Held-Karp holds 2^n x n costs: ten frontiers are 10,240


def open_tour(first_leg: np.ndarray, between: np.ndarray) -> list[int]:
    """The order of the n stops that minimises ``first_leg[order[0]]`` plus the sum of
    ``between[a, b]`` over consecutive stops (an open tour: it does not return). Infinite
    costs are allowed (unreachable pairs); n <= ``MAX_TOUR``."""
    first_leg = np.asarray(first_leg, float)
    between = np.asarray(between, float)
    n = len(first_leg)
    if between.shape != (n, n):
        raise ValueError(f"between must be ({n}, {n}), got {between.shape}")
    if n > MAX_TOUR:
        raise ValueError(f"a tour orders at most {MAX_TOUR} stops, got {n}")
    if n == 0:
        return []
    full = (1 << n) - 1
    cost = np.full((1 << n, n), np.inf)
    parent = np.full((1 << n, n), -1, dtype=np.int64)
    for i in range(n):
        cost[1 << i, i] = first_leg[i]
    for subset in range(1, 1 << n):
        for last in range(n):
            here = cost[subset, last]
            if not np.isfinite(here) or not subset & (1 << last):
                continue
            for nxt in range(n):
                if subset & (1 << nxt):
                    continue
                grown, value = subset | (1 << nxt), here + between[last, nxt]
                if value < cost[grown, nxt]:
                    cost[grown, nxt], parent[grown, nxt] = value, last
    last = int(np.argmin(cost[full]))
    if not np.isfinite(cost[full, last]):  # some stop is unreachable: order by first leg
        return [int(i) for i in np.argsort(first_leg, kind="stable")]
    order, subset = [], full
    while last >= 0:
        order.append(last)
        subset, last = subset & ~(1 << last), int(parent[subset, last])
    return order[::-1]


def tour_first(
    frontiers: list[Frontier],
    nav: np.ndarray,
    grid,
    robot_xy: np.ndarray,
    robot_yaw: float,
    turn_cost: float,
    size: int,
) -> list[Frontier]:
    """``frontiers`` (best utility first) with the first stop of the shortest tour through
    the best ``size`` of them moved to the front; the rest keep their order."""
    head = frontiers[: min(size, MAX_TOUR)]
    if len(head) < 2:
        return frontiers
    cells = [grid.column_index(f.viewpoint) for f in head]
    first_leg = np.array(
        [f.cost + turn_cost * turn_to(robot_xy, robot_yaw, f.viewpoint) for f in head]
    )
    between = np.array(
        [
            [lengths[c[0], c[1]] for c in cells]
            for lengths in (path_lengths(nav, c, grid.voxel_size) for c in cells)
        ]
    )
    first = head[open_tour(first_leg, between)[0]]
    return [first, *(f for f in frontiers if f is not first)]
