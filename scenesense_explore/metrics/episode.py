"""Episode metrics shared by every method: coverage over time and distance, pauses,
stop-and-go events, collisions, path length, replans and planning time."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

COVERAGE_LEVELS = (0.5, 0.8, 0.9)


@dataclass
class EpisodeRecorder:
    """Collects one row per control step and one per planning call."""

    max_speed: float
    stop_fraction: float = 0.1  # below this share of max speed the robot counts as stopped
    time_s: list[float] = field(default_factory=list)
    coverage: list[float] = field(default_factory=list)
    floor_area_m2: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    positions: list[tuple[float, float, float]] = field(default_factory=list)
    waiting: list[bool] = field(default_factory=list)
    collisions: int = 0
    collision_time_s: float = 0.0
    plans: list[dict] = field(default_factory=list)

    def step(self, info: dict, speed: float, waiting: bool) -> None:
        self.time_s.append(float(info["sim_time_s"]))
        self.coverage.append(float(info["coverage"]))
        self.floor_area_m2.append(float(info["floor_area_m2"]))
        self.speed.append(float(speed))
        self.positions.append(tuple(float(v) for v in info["pose"]))
        self.waiting.append(bool(waiting))
        self.collisions = int(info["collisions"])
        self.collision_time_s = float(info["collision_time_s"])

    def plan(
        self, time_s: float, compute_s: float, charged_s: float, status: str, reason: str
    ) -> None:
        self.plans.append(
            {
                "time_s": time_s,
                "compute_s": compute_s,
                "charged_s": charged_s,
                "status": status,
                "reason": reason,
            }
        )

    def summary(self) -> dict:
        """The episode's figures (seconds are simulated time)."""
        t = np.array(self.time_s)
        cov = np.array(self.coverage)
        xy = np.array(self.positions)[:, :2] if self.positions else np.zeros((0, 2))
        steps = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        distance = np.concatenate([[0.0], np.cumsum(steps)])
        dt = np.diff(t, prepend=t[0]) if len(t) else t
        out = {
            "coverage_final": float(cov[-1]) if len(cov) else 0.0,
            "floor_area_final_m2": self.floor_area_m2[-1] if self.floor_area_m2 else 0.0,
            "sim_time_s": float(t[-1]) if len(t) else 0.0,
            "path_length_m": float(distance[-1]),
        }
        for level in COVERAGE_LEVELS:
            hit = np.flatnonzero(cov >= level)
            pct = int(level * 100)
            out[f"time_to_{pct}_s"] = float(t[hit[0]]) if len(hit) else None
            out[f"distance_to_{pct}_m"] = float(distance[hit[0]]) if len(hit) else None
        pauses = _runs(np.array(self.waiting, dtype=bool))
        durations = [float(dt[a:b].sum()) for a, b in pauses]
        out.update(
            {
                "pauses": len(pauses),
                "pause_time_s": float(sum(durations)),
                "longest_pause_s": float(max(durations, default=0.0)),
                "stop_and_go": stop_and_go(
                    np.array(self.speed), self.stop_fraction * self.max_speed
                ),
                "collisions": self.collisions,
                "collision_time_s": self.collision_time_s,
            }
        )
        compute = np.array([p["compute_s"] for p in self.plans]) * 1e3
        reasons: dict[str, int] = {}
        for p in self.plans[1:]:
            reasons[p["reason"]] = reasons.get(p["reason"], 0) + 1
        out.update(
            {
                "plans": len(self.plans),
                "replans": max(0, len(self.plans) - 1),
                "replan_reasons": reasons,
                "plan_failures": sum(p["status"] != "ok" for p in self.plans),
                "planning_ms_mean": float(compute.mean()) if len(compute) else None,
                "planning_ms_median": float(np.median(compute)) if len(compute) else None,
                "planning_ms_p90": float(np.percentile(compute, 90)) if len(compute) else None,
                "planning_ms_max": float(compute.max()) if len(compute) else None,
            }
        )
        return out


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
