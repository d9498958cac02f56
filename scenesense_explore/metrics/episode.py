"""Episode metrics shared by every method: coverage over time and distance, coverage after
time and path-length budgets, pauses, stops, stop-and-go events, obstacle clearance,
collisions, path length, replans and planning time."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scenesense_explore.metrics.budget import COMPLETION_LEVEL, budget_figures
from scenesense_explore.metrics.clearance import body_clearance

COVERAGE_LEVELS = (0.5, 0.8, 0.9)


@dataclass
class EpisodeRecorder:
    """Collects one row per control step and one per planning call."""

    max_speed: float
    stop_fraction: float = 0.1  # below this share of max speed the robot counts as stopped
    time_s: list[float] = field(default_factory=list)
    coverage: list[float] = field(default_factory=list)
    floor_area_m2: list[float] = field(default_factory=list)
    area_coverage: list[float] = field(default_factory=list)  # explored floor share (2-D)
    reachable_floor_m2: float = 0.0
    speed: list[float] = field(default_factory=list)
    positions: list[tuple[float, float, float]] = field(default_factory=list)
    waiting: list[bool] = field(default_factory=list)
    collisions: int = 0
    collision_time_s: float = 0.0
    impact_speeds: tuple[float, ...] = ()  # m/s at the onset of each contact
    plans: list[dict] = field(default_factory=list)
    min_stop_s: float = 0.3  # shorter slow-downs are not stops (SceneSense-style pauses)
    time_limit_s: float | None = None  # the episode's limit (s): normalises coverage_auc
    spinning: list[bool] = field(default_factory=list)  # the initial spin-in-place at the start
    _obstacles: tuple[np.ndarray, np.ndarray, float, float] | None = field(
        default=None, init=False, repr=False, compare=False
    )

    def step(self, info: dict, speed: float, waiting: bool, spinning: bool = False) -> None:
        """Record one control step; ``speed`` is the linear speed in m/s and ``spinning`` marks
        the initial spin-in-place, which is never counted as a stop."""
        self.time_s.append(float(info["sim_time_s"]))
        self.coverage.append(float(info["coverage"]))
        self.floor_area_m2.append(float(info["floor_area_m2"]))
        self.area_coverage.append(float(info.get("area_coverage", 0.0)))
        self.reachable_floor_m2 = float(info.get("reachable_floor_m2", 0.0))
        self.speed.append(float(speed))
        self.positions.append(tuple(float(v) for v in info["pose"]))
        self.waiting.append(bool(waiting))
        self.spinning.append(bool(spinning))
        self.collisions = int(info["collisions"])
        self.collision_time_s = float(info["collision_time_s"])
        self.impact_speeds = tuple(info.get("impact_speeds", ()))

    def set_obstacles(
        self, box_lo: np.ndarray, box_hi: np.ndarray, radius: float, margin: float
    ) -> None:
        """Give the true obstacles so that ``summary()`` reports clearance.

        ``box_lo``/``box_hi`` are (N, 2) planar x/y min/max corners in metres of the obstacles
        overlapping the robot's height, ``radius`` the body radius and ``margin`` the safety
        margin, both in metres.
        """
        lo = np.asarray(box_lo, dtype=float).reshape(-1, 2)
        hi = np.asarray(box_hi, dtype=float).reshape(-1, 2)
        if lo.shape != hi.shape:
            raise ValueError(f"box_lo {lo.shape} and box_hi {hi.shape} must have the same shape")
        self._obstacles = (lo, hi, float(radius), float(margin))

    def plan(
        self,
        time_s: float,
        compute_s: float,
        charged_s: float,
        status: str,
        reason: str,
        adopted: bool = True,
    ) -> None:
        """One planning cycle: when it was requested, what it cost, why it ran, and whether
        the robot switched to its plan."""
        self.plans.append(
            {
                "time_s": time_s,
                "compute_s": compute_s,
                "charged_s": charged_s,
                "status": status,
                "reason": reason,
                "adopted": bool(adopted and status in ("ok", "escape")),
            }
        )

    def _dt(self) -> np.ndarray:
        """Seconds each row adds: the time since the previous row."""
        t = np.array(self.time_s)
        return np.diff(t, prepend=t[0]) if len(t) else t

    def _stops(self, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stops' row ranges and durations (see ``stop_runs``)."""
        threshold = self.stop_fraction * self.max_speed
        spinning = np.array(self.spinning, dtype=bool)
        return stop_runs(np.array(self.speed), dt, threshold, self.min_stop_s, spinning)

    def stopped(self) -> np.ndarray:
        """Per row: inside a stop (for pictures)."""
        mask = np.zeros(len(self.time_s), dtype=bool)
        for a, b in self._stops(self._dt())[0]:
            mask[a:b] = True
        return mask

    def summary(self) -> dict:
        """The episode's figures (seconds are simulated time)."""
        t = np.array(self.time_s)
        cov = np.array(self.coverage)
        xy = np.array(self.positions)[:, :2] if self.positions else np.zeros((0, 2))
        steps = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        distance = np.concatenate([[0.0], np.cumsum(steps)])
        dt = self._dt()
        out = {
            "coverage_final": float(cov[-1]) if len(cov) else 0.0,
            "floor_area_final_m2": self.floor_area_m2[-1] if self.floor_area_m2 else 0.0,
            "sim_time_s": float(t[-1]) if len(t) else 0.0,
            "path_length_m": float(distance[-1]),
        }
        area = np.array(self.area_coverage)
        out["area_coverage_final"] = float(area[-1]) if len(area) else 0.0
        out["reachable_floor_m2"] = self.reachable_floor_m2
        for level in (*COVERAGE_LEVELS, COMPLETION_LEVEL):
            hit = np.flatnonzero(cov >= level)
            pct = int(level * 100)
            out[f"time_to_{pct}_s"] = float(t[hit[0]]) if len(hit) else None
            out[f"distance_to_{pct}_m"] = float(distance[hit[0]]) if len(hit) else None
            hit = np.flatnonzero(area >= level)
            out[f"area_time_to_{pct}_s"] = float(t[hit[0]]) if len(hit) else None
        traces = {"coverage": cov, "area_coverage": area}
        out.update(budget_figures(t, distance, traces, self.reachable_floor_m2, self.time_limit_s))
        pauses = _runs(np.array(self.waiting, dtype=bool))
        durations = [float(dt[a:b].sum()) for a, b in pauses]
        out.update(
            {
                "pauses": len(pauses),
                "pause_time_s": float(sum(durations)),
                "longest_pause_s": float(max(durations, default=0.0)),
                **_stop_figures(self._stops(dt)[1]),
                **self._clearance(xy, dt),
                "stop_and_go": stop_and_go(
                    np.array(self.speed), self.stop_fraction * self.max_speed
                ),
                "collisions": self.collisions,
                "collision_time_s": self.collision_time_s,
                # the field's figures: speed at the onset of each contact, and whether the
                # episode had none (its mean over episodes is the collision-free share)
                "collision_free": self.collisions == 0,
                "impact_speed_max_mps": max(self.impact_speeds, default=None),
                "impact_speed_mean_mps": (
                    float(np.mean(self.impact_speeds)) if self.impact_speeds else None
                ),
            }
        )
        compute = np.array([p["compute_s"] for p in self.plans]) * 1e3
        adopted = [p for p in self.plans if p["adopted"]]
        reasons: dict[str, int] = {}
        for p in adopted[1:]:
            reasons[p["reason"]] = reasons.get(p["reason"], 0) + 1
        out.update(
            {
                "plans": len(self.plans),
                "plans_adopted": len(adopted),
                "replans": max(0, len(adopted) - 1),
                "replan_reasons": reasons,
                "plan_failures": sum(p["status"] != "ok" for p in self.plans),
                "planning_ms_mean": float(compute.mean()) if len(compute) else None,
                "planning_ms_median": float(np.median(compute)) if len(compute) else None,
                "planning_ms_p90": float(np.percentile(compute, 90)) if len(compute) else None,
                "planning_ms_max": float(compute.max()) if len(compute) else None,
            }
        )
        return out

    def _clearance(self, xy: np.ndarray, dt: np.ndarray) -> dict:
        """min_clearance_m and margin_time_s; None for both when no obstacles were set."""
        if self._obstacles is None:
            return {"min_clearance_m": None, "margin_time_s": None}
        lo, hi, radius, margin = self._obstacles
        if len(lo) == 0 or len(xy) == 0:
            return {"min_clearance_m": None, "margin_time_s": 0.0}
        gap = body_clearance(xy, lo, hi, radius)
        return {"min_clearance_m": float(gap.min()), "margin_time_s": float(dt[gap < margin].sum())}


def stop_runs(
    speed: np.ndarray,
    dt: np.ndarray,
    threshold: float,
    min_stop_s: float,
    exclude: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The stops as (K, 2) row ranges [start, end) and their durations in seconds: maximal
    runs of rows with linear speed below ``threshold`` (m/s), not in ``exclude``, whose summed
    ``dt`` (seconds per row) is at least ``min_stop_s`` (1e-9 s tolerance). Turning in place
    has low linear speed, so it is a stop; excluded rows (the initial spin) never count and
    split runs."""
    speed = np.asarray(speed, dtype=float)
    slow = speed < threshold
    if exclude is not None:
        slow &= ~np.asarray(exclude, dtype=bool)
    dt = np.asarray(dt, dtype=float)
    runs = np.array(_runs(slow), dtype=int).reshape(-1, 2)
    csum = np.concatenate([[0.0], np.cumsum(dt)])
    durations = csum[runs[:, 1]] - csum[runs[:, 0]]
    keep = durations >= min_stop_s - 1e-9
    return runs[keep], durations[keep]


def stop_durations(
    speed: np.ndarray,
    dt: np.ndarray,
    threshold: float,
    min_stop_s: float,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """Durations in seconds of the stops (see ``stop_runs``)."""
    return stop_runs(speed, dt, threshold, min_stop_s, exclude)[1]


def _stop_figures(durations: np.ndarray) -> dict:
    return {
        "stops": len(durations),
        "stop_time_s": float(durations.sum()),
        "longest_stop_s": float(durations.max(initial=0.0)),
    }


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) index pairs of the maximal runs of True."""
    if not mask.any():
        return []
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True))


def stop_and_go(speed: np.ndarray, threshold: float) -> int:
    """Times the speed falls below ``threshold`` after having been above it."""
    moving = speed >= threshold
    return int(np.sum(moving[:-1] & ~moving[1:])) if len(speed) > 1 else 0
