"""Pure-pursuit path following: turns a polyline into linear and angular velocity commands."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FollowerConfig:
    """Metres, metres per second, radians per second."""

    lookahead: float = 0.5
    cruise_speed: float = 0.7
    max_turn_rate: float = 1.5
    turn_gain: float = 2.5
    arrival_tolerance: float = 0.25
    slow_down_distance: float = 0.6


class PathFollower:
    """Follows one path; ``done`` once within tolerance of its end."""

    def __init__(self, path: np.ndarray, config: FollowerConfig | None = None) -> None:
        self.path = np.asarray(path, dtype=float)
        self.config = config or FollowerConfig()
        self.progress = 0  # index of the segment being followed
        self.done = len(self.path) < 2

    def remaining(self, xy: np.ndarray) -> np.ndarray:
        """The rest of the path from the robot's position."""
        return np.vstack([xy[None, :2], self.path[self.progress + 1 :]])

    def command(self, pose: np.ndarray) -> tuple[float, float]:
        cfg = self.config
        xy = np.asarray(pose[:2], float)
        end = self.path[-1]
        to_end = float(np.hypot(*(end - xy)))
        if to_end < cfg.arrival_tolerance:
            self.done = True
            return 0.0, 0.0
        # advance past segments whose end is behind us or within the lookahead
        while self.progress < len(self.path) - 2:
            a, b = self.path[self.progress], self.path[self.progress + 1]
            seg = b - a
            t = np.dot(xy - a, seg) / max(np.dot(seg, seg), 1e-12)
            if t < 1.0 and np.hypot(*(b - xy)) > cfg.lookahead:
                break
            self.progress += 1
        target = self._lookahead_point(xy)
        err = heading_error(pose, target)
        angular = float(np.clip(cfg.turn_gain * err, -cfg.max_turn_rate, cfg.max_turn_rate))
        speed = cfg.cruise_speed * min(1.0, to_end / cfg.slow_down_distance + 0.3)
        linear = speed * max(0.0, np.cos(err)) ** 3
        return float(linear), angular

    def _lookahead_point(self, xy: np.ndarray) -> np.ndarray:
        for k in range(self.progress, len(self.path) - 1):
            a, b = self.path[k], self.path[k + 1]
            if np.hypot(*(b - xy)) >= self.config.lookahead:
                # first point on segment a-b at lookahead distance from xy
                d = b - a
                f = a - xy
                qa, qb = np.dot(d, d), 2 * np.dot(f, d)
                qc = np.dot(f, f) - self.config.lookahead**2
                disc = qb * qb - 4 * qa * qc
                if qa > 0 and disc >= 0:
                    t = (-qb + np.sqrt(disc)) / (2 * qa)
                    if 0.0 <= t <= 1.0:
                        return a + t * d
                return b
        return self.path[-1]


def heading_error(pose: np.ndarray, target_xy: np.ndarray) -> float:
    """Signed angle (radians) the robot must turn to face a point."""
    d = np.asarray(target_xy[:2], float) - np.asarray(pose[:2], float)
    return float((np.arctan2(d[1], d[0]) - pose[2] + np.pi) % (2 * np.pi) - np.pi)
