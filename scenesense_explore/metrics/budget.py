"""Budget-limited coverage as exploration papers report it: coverage after fixed time and
path-length budgets (absolute, and per 100 m² of reachable floor) and the area under the
coverage-over-time curve.

Coverage between two recorded rows is the earlier row's value, and once the episode has
ended (target reached, time limit, stuck) it stays at its final value, so a budget the
episode did not use up reads the coverage it ended with. A time budget beyond the episode's
time limit was never measured and reads None, as does a per-100 m² budget of an episode that
knows no reachable floor.
"""

from __future__ import annotations

import numpy as np

# 3-D coverage level an episode run with ``coverage_target`` 0.99 is timed to (time_to_99_s)
COMPLETION_LEVEL = 0.99
BUDGET_TIMES_S = (30, 60, 120, 240)  # coverage after these simulated seconds
BUDGET_PATHS_M = (10, 20, 40, 80)  # coverage after these metres of path
# budgets scaled by the reachable floor: seconds and metres per 100 m² of it
BUDGET_TIMES_S_PER_100M2 = (30, 60)
BUDGET_PATHS_M_PER_100M2 = (10, 20)


def coverage_after(axis: np.ndarray, values: np.ndarray, budget: float) -> float:
    """The value of the last row whose ``axis`` (time in s or path length in m, not
    decreasing) is within ``budget``; the first row's when none is; 0.0 for no rows."""
    axis, values = np.asarray(axis, float), np.asarray(values, float)
    if len(values) == 0:
        return 0.0
    i = max(int(np.searchsorted(axis, budget, side="right")) - 1, 0)
    return float(values[i])


def coverage_auc(time_s: np.ndarray, values: np.ndarray, time_limit_s: float) -> float:
    """Area under coverage over [0, ``time_limit_s``] divided by ``time_limit_s``: 1 means
    everything seen at t = 0. Each row's value holds until the next row (the first row's from
    t = 0) and the last one until the limit; 0.0 for no rows."""
    t, c = np.asarray(time_s, float), np.asarray(values, float)
    if len(c) == 0:
        return 0.0
    starts = np.clip(np.concatenate([[0.0], t[1:]]), 0.0, time_limit_s)
    ends = np.clip(np.concatenate([t[1:], [time_limit_s]]), 0.0, time_limit_s)
    return float(np.clip(np.sum(c * (ends - starts)) / time_limit_s, 0.0, 1.0))


def budget_figures(
    time_s: np.ndarray,
    distance_m: np.ndarray,
    traces: dict[str, np.ndarray],
    reachable_floor_m2: float,
    time_limit_s: float | None,
) -> dict[str, float | None]:
    """The budget figures of one episode, per trace (``coverage``: 3-D, ``area_coverage``:
    floor area; rows as ``time_s`` and cumulative ``distance_m``):
    ``<trace>_at_<T>s``, ``<trace>_at_<L>m``, the same per 100 m² of reachable floor
    (``<trace>_at_<T>s_per_100m2``: after T s x floor / 100 m²) and ``<trace>_auc``
    (None without a time limit)."""
    scale = reachable_floor_m2 / 100.0 if reachable_floor_m2 > 0 else None
    limit = np.inf if time_limit_s is None else time_limit_s
    out: dict[str, float | None] = {}
    for name, values in traces.items():
        for b in BUDGET_TIMES_S:
            out[f"{name}_at_{b}s"] = _after(time_s, values, b, limit)
        for b in BUDGET_PATHS_M:
            out[f"{name}_at_{b}m"] = _after(distance_m, values, b, np.inf)
        for b in BUDGET_TIMES_S_PER_100M2:
            budget = None if scale is None else b * scale
            out[f"{name}_at_{b}s_per_100m2"] = _after(time_s, values, budget, limit)
        for b in BUDGET_PATHS_M_PER_100M2:
            budget = None if scale is None else b * scale
            out[f"{name}_at_{b}m_per_100m2"] = _after(distance_m, values, budget, np.inf)
        out[f"{name}_auc"] = (
            None if time_limit_s is None else coverage_auc(time_s, values, time_limit_s)
        )
    return out


def _after(axis: np.ndarray, values: np.ndarray, budget: float | None, cap: float) -> float | None:
    """``coverage_after``, or None for no budget or one beyond ``cap`` (the time limit)."""
    return None if budget is None or budget > cap else coverage_after(axis, values, budget)


def budget_keys(prefix: str = "coverage") -> tuple[str, ...]:
    """The coverage-after-budget keys of one trace, in report order (time, path, per 100 m²)."""
    return (
        *(f"{prefix}_at_{b}s" for b in BUDGET_TIMES_S),
        *(f"{prefix}_at_{b}m" for b in BUDGET_PATHS_M),
        *(f"{prefix}_at_{b}s_per_100m2" for b in BUDGET_TIMES_S_PER_100M2),
        *(f"{prefix}_at_{b}m_per_100m2" for b in BUDGET_PATHS_M_PER_100M2),
    )
