"""Pure-pursuit path following: turns a polyline into linear and angular velocity commands.

The planner checks the path with a safety margin around the robot's body, so the follower
keeps the robot's centre within ``max_deviation`` of the polyline: the lookahead point waits
at each sharp vertex until the robot is close to it (pure pursuit would otherwise cut the
corner, as it did beside a wardrobe when a 0.38 m first leg was shorter than the lookahead),
it is pulled back along the path while the straight line to it would leave the margin (a
curve of shallow vertices), and the speed is capped so that the robot can always brake to a
stop inside the margin, both before each sharp vertex and along its current heading.

Turning in place counts as a stop, so in a turn the follower keeps the robot rolling at
``roll_speed`` (a turning radius of ``roll_speed / max_turn_rate``, 0.1 m at 0.15 m/s)
instead of letting the speed fall to nothing, wherever a rollout of its own commands on a
model of the robot says that it keeps rolling inside the margin until the turn is over: at
0.15 m/s through vertices of up to about 135°. Elsewhere it slows down and turns in place as
before, also at first on a path that leaves a robot at rest more than about 60° off its
heading (rolling at once would end too far off the path's first leg).
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from scenesense_explore.robots import DEFAULT_ROBOT, RobotSpec

_SUBSTEPS = 5  # integration steps per control period in the rolling rollout
_SETTLE_STEPS = 5  # control periods without the floor after which a rolling turn is over
_ALIGNED = 0.1  # rad: a heading error this small ends a rolling turn too


@dataclass(frozen=True)
class FollowerConfig:
    """How the follower drives the robot ``robot`` (its speed, acceleration, braking and
    turn limits and its response time come from the platform, never from here). Metres,
    metres per second, radians per second, angles in degrees."""

    lookahead: float = 0.5
    turn_gain: float = 2.5
    arrival_tolerance: float = 0.25
    slow_down_distance: float = 0.6
    # Speed falls as cos(heading error) to this power: 3 nearly turns in place first; lower
    # values drive while turning (the braking caps still keep the robot inside the margin).
    heading_exponent: float = 3.0
    # An interior vertex whose heading change exceeds this (degrees) is sharp.
    corner_angle_deg: float = 15.0
    # The lookahead point moves past a sharp vertex only once the robot is this close (m).
    corner_reach: float = 0.3
    # How far (m) the robot's centre may leave the polyline: the planner's safety margin.
    max_deviation: float = 0.08
    # The follower plans to keep this far (m) inside max_deviation, for what its braking
    # model leaves out (the body's velocity lags its command; it turns while it brakes).
    deviation_buffer: float = 0.005
    # Turn rate (rad/s) towards the target at least, while the straight-ahead braking cap
    # holds the robot under roll_speed: on the edge of its allowance, with the heading a
    # little outside the bearing of a target whose line grazes that edge, the proportional
    # turn approaches the bearing ever more slowly and the robot stood still for seconds;
    # this turns it past the bearing, into the margin, where the cap lets it go. 0: off.
    align_turn_rate: float = 0.6
    # False: the plain pure pursuit of old (cuts corners; no braking caps), for comparison.
    corner_braking: bool = True
    # Rolling speed (m/s) in turns: the linear command is raised to it (where the capped
    # speed allows it) when the speed law would go slower and a rollout says that the robot
    # keeps rolling inside the margin until the turn is over; above the 0.1 m/s under which
    # the robot counts as stopped. 0: never (turn in place, as before).
    roll_speed: float = 0.15
    # Seconds (s) between two commands: the robot's speed and turn rate are estimated from
    # how far it moved since the last one.
    control_period: float = 0.1
    # Longest rollout (s) of a rolling turn; one that has not ended by then is refused.
    roll_horizon: float = 3.0
    # The platform: cruise speed, braking deceleration the speed caps plan with (at most
    # its acceleration limit, so it can always follow the braking curve they set), turn
    # rate, acceleration limits for the rollout, and the response time (from a command to
    # the start of braking: the control period plus the velocity tracking lag), which the
    # caps let the robot travel at the commanded speed before it brakes.
    robot: RobotSpec = DEFAULT_ROBOT

    @property
    def cruise_speed(self) -> float:
        return self.robot.cruise_speed

    @property
    def max_turn_rate(self) -> float:
        return self.robot.max_turn_rate

    @property
    def max_decel(self) -> float:
        return self.robot.braking_decel

    @property
    def response_time(self) -> float:
        return self.robot.response_time

    @property
    def max_accel(self) -> float:
        return self.robot.max_accel

    @property
    def max_turn_accel(self) -> float:
        return self.robot.max_turn_accel

    def stopping_distance(self, speed: float) -> float:
        """Metres a robot at ``speed`` (m/s) travels before it stands (``RobotSpec``)."""
        return self.robot.stopping_distance(speed)


class _Steer(NamedTuple):
    """One command of the speed law, before any rolling floor."""

    linear: float  # m/s
    angular: float  # rad/s
    err: float  # rad: heading error to the target
    floor: float  # m/s: the rolling speed, where the capped speed allows it (else 0)
    start: float  # m along the path where the stretch being followed begins
    radius: float  # m: how far from that stretch the robot plans to stay


class PathFollower:
    """Follows one path; ``done`` once within tolerance of its end."""

    def __init__(self, path: np.ndarray, config: FollowerConfig | None = None) -> None:
        self.path = np.asarray(path, dtype=float)
        self.config = config or FollowerConfig()
        self.progress = 0  # index of the segment being followed
        self.done = len(self.path) < 2
        self._speed = 0.0  # estimate of the robot's speed (m/s), from the commands given
        # m/s: a cap on the linear command set from outside (the trusted-space speed law)
        self.speed_limit = math.inf
        # the pose at the last command and that command (linear m/s, angular rad/s)
        self._last: tuple[np.ndarray, float, float] | None = None
        seg = np.diff(self.path, axis=0)
        self._lengths = np.hypot(seg[:, 0], seg[:, 1])
        self._arc = np.concatenate([[0.0], np.cumsum(self._lengths)])  # m to each vertex
        heading = np.arctan2(seg[:, 1], seg[:, 0])
        turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
        # turn[i - 1] is the heading change at vertex i; the ends are never sharp
        self._turn = np.concatenate([[0.0], turn, [0.0]])[: len(self.path)]
        self._sharp = self._turn > np.radians(self.config.corner_angle_deg)
        self._braking = self.config.corner_braking and len(self.path) >= 2
        self._sharp &= self._braking
        # beyond this distance (m) no stop needs braking from cruise speed
        self._reach = self.config.stopping_distance(self.config.cruise_speed)

    def rest(self, xy: np.ndarray) -> np.ndarray:
        """The path still to drive: from the point nearest ``xy`` of the stretch being
        followed (up to the end of the current segment, from as far back as the robot can be:
        the lookahead moves on to a segment up to a lookahead before the robot reaches it) on.
        The robot stays within the margin of the path, so this, not the robot's small offset
        from it, is what must stay clear."""
        if len(self.path) < 2:
            return self.path.copy()
        k = min(self.progress, len(self.path) - 2)
        xy = np.asarray(xy, float)[:2]
        back = self._arc[k] - self.config.lookahead - self._reach
        _, along = self._foot(xy, max(back, 0.0), self._arc[k + 1])
        later = self._arc > along + 1e-9
        return np.vstack([self._point_at(along)[None], self.path[later]])

    def deviation(self, xy: np.ndarray) -> float:
        """Planar distance (m) from ``xy`` to the nearest point of the path."""
        p = np.asarray(xy, float)[:2]
        if len(self.path) < 2:
            return float(np.hypot(*(p - self.path[0]))) if len(self.path) else 0.0
        return self._foot(p)[0]

    def _foot(self, xy: np.ndarray, lo: float = 0.0, hi: float = np.inf) -> tuple[float, float]:
        """Distance (m) to the nearest point of the path between ``lo`` and ``hi`` metres
        along it, and how far along the path (m) that point lies."""
        a, d = self.path[:-1], np.diff(self.path, axis=0)
        length = np.maximum(self._lengths, 1e-12)
        t = np.clip(((xy - a) * d).sum(1) / length**2, 0.0, 1.0)
        t = np.clip(t, (lo - self._arc[:-1]) / length, (hi - self._arc[:-1]) / length)
        dist = np.hypot(*(a + t[:, None] * d - xy).T)
        dist = np.where((self._arc[:-1] <= hi) & (self._arc[1:] >= lo), dist, np.inf)
        i = int(np.argmin(dist))
        return float(dist[i]), float(self._arc[i] + t[i] * self._lengths[i])

    def command(self, pose: np.ndarray) -> tuple[float, float]:
        """(linear m/s, angular rad/s) towards the lookahead point."""
        state = self._velocity(pose)
        steer = self._steer(pose)
        if steer is None:
            return 0.0, 0.0
        linear = min(steer.linear, self.speed_limit)
        floor = steer.floor if steer.floor <= self.speed_limit else 0.0
        if floor > linear and state is not None and self._rolls(pose, state, steer):
            linear = floor
        self._note(pose, linear, steer.angular)
        return linear, steer.angular

    def _steer(self, pose: np.ndarray) -> _Steer | None:
        """The speed law's command at ``pose``, or None (and ``done``) on arrival."""
        cfg = self.config
        xy = np.asarray(pose[:2], float)
        end = self.path[-1]
        to_end = float(np.hypot(*(end - xy)))
        if to_end < cfg.arrival_tolerance:
            self.done = True
            return None
        # advance past segments whose end is behind us or within the lookahead (the corner
        # reach for a sharp vertex), but not past a lookahead and a braking distance along
        # the path from the robot, and aim no further along it than one more lookahead: on a
        # loop smaller than the lookahead (a rolling U-turn) every vertex is near, and pure
        # pursuit skipped the loop and drove straight across (the chord check below then
        # pulls the target back onto the loop)
        here = self._position(xy)
        horizon = here + cfg.lookahead + self._reach
        while self.progress < len(self.path) - 2:
            a, b = self.path[self.progress], self.path[self.progress + 1]
            seg = b - a
            t = np.dot(xy - a, seg) / max(np.dot(seg, seg), 1e-12)
            reach = cfg.corner_reach if self._sharp[self.progress + 1] else cfg.lookahead
            if t < 1.0 and np.hypot(*(b - xy)) > reach:
                break
            if self._arc[self.progress + 1] > horizon:
                break
            self.progress += 1
        target, along = self._lookahead_point(xy, horizon + cfg.lookahead)
        speed = cfg.cruise_speed * min(1.0, to_end / cfg.slow_down_distance + 0.3)
        start, radius, held = 0.0, np.inf, np.inf
        if self._braking:
            # a fast robot arrives no faster than it can stop within the margin past the
            # path's end (nothing further was checked); the slow-down above binds first for
            # a slow one
            speed = min(speed, self._braking_speed(to_end + cfg.max_deviation))
            # the stretch of path the robot is following, from behind the segment it is on to a
            # braking distance past the target (not another part that happens to pass close
            # by), and how far from it the robot plans to stay: the margin less the buffer, or
            # where it already is (then it may come back, not go further out)
            start = max(0.0, self._arc[self.progress] - cfg.lookahead - self._reach)
            band = self._section(start, along + self._reach)
            dist, foot = self._foot(xy, start, along)
            radius = max(cfg.max_deviation - cfg.deviation_buffer, dist)
            target = self._chord_in_margin(xy, target, (foot, along), band, radius)
            held = self._heading_cap(pose, band, radius)
            speed = min(speed, self._corner_cap(xy, radius), held)
        err = heading_error(pose, target)
        angular = float(np.clip(cfg.turn_gain * err, -cfg.max_turn_rate, cfg.max_turn_rate))
        if held < cfg.roll_speed and abs(angular) < cfg.align_turn_rate:  # held: braking only
            angular = float(np.copysign(cfg.align_turn_rate, err))
        linear = speed * max(0.0, np.cos(err)) ** cfg.heading_exponent
        floor = cfg.roll_speed if self._braking and speed >= cfg.roll_speed else 0.0
        return _Steer(float(linear), angular, err, float(floor), start, float(radius))

    def _note(self, pose: np.ndarray, linear: float, angular: float) -> None:
        """Remember a command given at ``pose``."""
        # the robot's speed when this command starts: at least what it was told to do, and
        # no slower than braking at max_decel since the last command could have made it
        cfg = self.config
        decayed = self._speed - cfg.max_decel * cfg.response_time
        self._speed = max(float(linear), decayed)
        self._last = (np.array(pose[:3], dtype=float), float(linear), float(angular))

    def _velocity(self, pose: np.ndarray) -> tuple[float, float] | None:
        """The robot's (linear m/s, angular rad/s) velocity now, or None at the first command:
        its mean over the control period since the last command, moved half a period's
        acceleration towards that command (exact while it accelerates steadily)."""
        if self._last is None:
            return None
        cfg = self.config
        prev, linear, angular = self._last
        period = cfg.control_period
        v = float(np.hypot(*(np.asarray(pose[:2], float) - prev[:2]))) / period
        w = ((float(pose[2]) - prev[2] + np.pi) % (2 * np.pi) - np.pi) / period
        half = period / 2
        return _towards(v, linear, cfg.max_accel * half), _towards(
            w, angular, cfg.max_turn_accel * half
        )

    def _rolls(self, pose: np.ndarray, state: tuple[float, float], steer: _Steer) -> bool:
        """Whether the robot, rolling on from ``pose`` at velocity ``state``, stays within
        ``steer.radius`` of the path until its turn is over: a rollout of this follower's own
        commands, raised to the rolling floor wherever they fall below it, on a model of the
        robot (its acceleration limits, and a velocity that lags its command by the response
        time beyond the control period). The turn is over once the speed law has not needed
        the floor (or the heading error has been small) for a while. Refused: a rollout that
        reaches further out, one in which a cap would stop the robot in the turn anyway (at
        the margin's edge: rolling would only move the stop there), and one still turning at
        ``roll_horizon``."""
        cfg = self.config
        sim = copy.copy(self)
        x, y, yaw = (float(c) for c in pose[:3])
        v, w = state
        vx, vy = v * math.cos(yaw), v * math.sin(yaw)
        v_cmd, w_cmd = v, w  # the robot's command after its acceleration limits
        dt = cfg.control_period / _SUBSTEPS
        lag = dt / (dt + max(cfg.response_time - cfg.control_period, 0.0))
        dv, dw = cfg.max_accel * dt, cfg.max_turn_accel * dt
        points = np.empty((_SUBSTEPS, 2))
        quiet = 0
        for _ in range(round(cfg.roll_horizon / cfg.control_period)):
            here = np.array([x, y, yaw])
            s = sim._steer(here)
            if s is None:
                return True
            if s.linear >= cfg.roll_speed or abs(s.err) < _ALIGNED:
                quiet += 1  # the turn is over
                if quiet > _SETTLE_STEPS:
                    return True
            elif s.floor < cfg.roll_speed:
                return False  # a cap would slow the robot down in the turn after all
            else:
                quiet = 0
            linear = max(s.linear, s.floor)
            sim._note(here, linear, s.angular)
            for k in range(_SUBSTEPS):
                v_cmd += min(max(linear - v_cmd, -dv), dv)
                w_cmd += min(max(s.angular - w_cmd, -dw), dw)
                vx += (v_cmd * math.cos(yaw) - vx) * lag
                vy += (v_cmd * math.sin(yaw) - vy) * lag
                w += (w_cmd - w) * lag
                x, y, yaw = x + vx * dt, y + vy * dt, yaw + w * dt
                points[k] = x, y
            if self._distance_from(points, steer.start).max() > steer.radius:
                return False
        return False

    def _distance_from(self, points: np.ndarray, lo: float) -> np.ndarray:
        """Distance (m) from each of ``points`` to the path from ``lo`` metres along it on."""
        a, d = self.path[:-1], np.diff(self.path, axis=0)
        length = np.maximum(self._lengths, 1e-12)
        t = np.clip(((points[:, None, :] - a) * d).sum(-1) / length**2, 0.0, 1.0)
        t = np.maximum(t, (lo - self._arc[:-1]) / length)
        dist = np.hypot(*np.moveaxis(a + t[..., None] * d - points[:, None, :], -1, 0))
        return np.where(self._arc[1:] >= lo, dist, np.inf).min(axis=1)

    def _position(self, xy: np.ndarray) -> float:
        """How far along the path (m) the robot is: its nearest point on the stretch it can
        be on (see ``rest``)."""
        k = self.progress
        back = self._arc[k] - self.config.lookahead - self._reach
        return self._foot(xy, max(back, 0.0), self._arc[k + 1])[1]

    def _lookahead_point(self, xy: np.ndarray, horizon: float) -> tuple[np.ndarray, float]:
        """The target point and its distance (m) along the path from the start: the first
        point of the path a lookahead from ``xy``, a sharp vertex, or the point ``horizon``
        metres along, whichever comes first along the path."""
        for k in range(self.progress, len(self.path) - 1):
            a, b = self.path[k], self.path[k + 1]
            outside = np.hypot(*(b - xy)) >= self.config.lookahead
            if outside:
                # first point on segment a-b at lookahead distance from xy
                d = b - a
                f = a - xy
                qa, qb = np.dot(d, d), 2 * np.dot(f, d)
                qc = np.dot(f, f) - self.config.lookahead**2
                disc = qb * qb - 4 * qa * qc
                if qa > 0 and disc >= 0:
                    t = (-qb + np.sqrt(disc)) / (2 * qa)
                    along = self._arc[k] + t * self._lengths[k]
                    if 0.0 <= t <= 1.0 and along <= horizon:
                        return a + t * d, along
            if self._arc[k + 1] > horizon:
                return self._point_at(horizon), horizon
            if outside or self._sharp[k + 1]:  # a sharp vertex: wait for the corner reach
                return b, self._arc[k + 1]
        return self.path[-1], self._arc[-1]

    def _chord_in_margin(
        self,
        xy: np.ndarray,
        target: np.ndarray,
        span: tuple[float, float],
        band: np.ndarray,
        radius: float,
    ) -> np.ndarray:
        """The target, or a nearer point of the path if the straight line to it goes further
        than ``radius`` from ``band``: on a curve of many shallow vertices, driving at a
        target across the curve would cut it (and the heading cap would then hold the robot
        at the margin's edge). ``span``: how far along the path the robot's nearest point
        (within ``radius``, so the line to it is clear) and the target lie."""

        def clear(p: np.ndarray) -> bool:
            dist = float(np.hypot(*(p - xy)))
            return dist < 1e-9 or _ray_exit(band, xy, (p - xy) / dist, radius, dist) >= dist

        if clear(target):
            return target
        lo, hi = span
        for _ in range(8):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if clear(self._point_at(mid)) else (lo, mid)
        return self._point_at(lo)

    def _section(self, lo: float, hi: float) -> np.ndarray:
        """The path between ``lo`` and ``hi`` metres along it, as a polyline."""
        lo, hi = max(lo, 0.0), min(hi, self._arc[-1])
        inner = (self._arc > lo) & (self._arc < hi)
        return np.vstack([self._point_at(lo)[None], self.path[inner], self._point_at(hi)[None]])

    def _point_at(self, along: float) -> np.ndarray:
        """The point of the path ``along`` metres from its start."""
        k = int(np.clip(np.searchsorted(self._arc, along, side="right") - 1, 0, len(self.path) - 2))
        t = (along - self._arc[k]) / max(self._lengths[k], 1e-12)
        return self.path[k] + np.clip(t, 0.0, 1.0) * (self.path[k + 1] - self.path[k])

    def _corner_cap(self, xy: np.ndarray, radius: float) -> float:
        """Speed (m/s) from which the robot can stop no further past each sharp vertex ahead
        than its allowance: the planned deviation over the sine of the turn (capped at 90°),
        the overshoot along the incoming leg that stays in the margin."""
        k = self.progress
        a, b = self.path[k], self.path[k + 1]
        seg = b - a
        t = np.clip(np.dot(xy - a, seg) / max(np.dot(seg, seg), 1e-12), 0.0, 1.0)
        along = (1.0 - t) * self._lengths[k]  # path distance to vertex k + 1
        cap = np.inf
        for j in range(k + 1, len(self.path) - 1):
            if along > self._reach:
                break  # this vertex and those after it cannot limit the cruise speed
            if self._sharp[j]:
                allowance = radius / np.sin(min(self._turn[j], np.pi / 2))
                cap = min(cap, self._braking_speed(along + allowance))
            along += self._lengths[j]
        return float(cap)

    def _heading_cap(self, pose: np.ndarray, band: np.ndarray, radius: float) -> float:
        """Speed (m/s) from which the robot can stop straight ahead before it goes further
        than ``radius`` from ``band``: this covers the turn towards the path at its start and
        the overshoot past a vertex."""
        xy = np.asarray(pose[:2], float)
        heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
        s = _ray_exit(band, xy, heading, radius, self._reach)
        return self._braking_speed(s)

    def _braking_speed(self, distance: float) -> float:
        """The highest speed (m/s) v that, commanded for ``response_time`` T and then braked
        at ``max_decel`` a, stops within ``distance`` metres: v T + v² / (2 a) = distance; if
        the robot is faster (u > v), it covers about (u + v) T / 2 while it slows down."""
        a, delay, u = self.config.max_decel, self.config.response_time, self._speed
        distance = max(distance, 0.0)
        v = a * (np.sqrt(delay**2 + 2 * distance / a) - delay)
        if v < u:
            v = a * (np.sqrt(max(delay**2 / 4 + (2 * distance - u * delay) / a, 0.0)) - delay / 2)
        return float(max(v, 0.0))


def _ray_exit(
    path: np.ndarray, origin: np.ndarray, direction: np.ndarray, radius: float, reach: float
) -> float:
    """Distance along the ray from ``origin`` (unit ``direction``) at which it first leaves
    the points within ``radius`` of the polyline, or ``reach`` if it stays inside that far.
    Each segment's capsule (convex) meets the ray in one interval: the union of those of its
    rectangle and its two end discs."""
    a, b = path[:-1], path[1:]
    lo, hi = np.full(len(a), np.inf), np.full(len(a), -np.inf)
    for c in (a, b):  # end discs: |origin + s direction - c| <= radius
        f = origin - c
        half = f @ direction
        disc = half**2 - ((f * f).sum(1) - radius**2)
        ok = disc >= 0
        root = np.sqrt(np.maximum(disc, 0.0))
        lo = np.where(ok, np.minimum(lo, -half - root), lo)
        hi = np.where(ok, np.maximum(hi, -half + root), hi)
    seg = b - a
    length = np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-12)
    u = seg / length[:, None]
    n = np.stack([-u[:, 1], u[:, 0]], axis=1)
    f = origin - a
    along_lo, along_hi = _slab((f * u).sum(1), u @ direction, 0.0, length)
    across_lo, across_hi = _slab((f * n).sum(1), n @ direction, -radius, radius)
    r_lo, r_hi = np.maximum(along_lo, across_lo), np.minimum(along_hi, across_hi)
    rect = (r_lo <= r_hi) & (np.hypot(seg[:, 0], seg[:, 1]) > 1e-9)  # skip repeated points
    lo = np.where(rect, np.minimum(lo, r_lo), lo)
    hi = np.where(rect, np.maximum(hi, r_hi), hi)
    s = 0.0  # grow the covered stretch [0, s] by every interval that overlaps it
    while s < reach:
        grow = (lo <= s + 1e-9) & (hi > s + 1e-9)
        if not grow.any():
            return s
        s = float(hi[grow].max())
    return reach


def _slab(
    x0: np.ndarray, rate: np.ndarray, x_min: float | np.ndarray, x_max: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Ray parameters s (lower, upper bounds) where x0 + s rate lies in [x_min, x_max]."""
    moving = np.abs(rate) > 1e-12
    safe = np.where(moving, rate, 1.0)
    s1, s2 = (x_min - x0) / safe, (x_max - x0) / safe
    inside = (x0 >= x_min) & (x0 <= x_max)
    still_lo = np.where(inside, -np.inf, np.inf)
    return (
        np.where(moving, np.minimum(s1, s2), still_lo),
        np.where(moving, np.maximum(s1, s2), -still_lo),
    )


def _towards(value: float, goal: float, step: float) -> float:
    """``value`` moved towards ``goal`` by at most ``step``."""
    return value + min(max(goal - value, -step), step)


def distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Planar distance (m) from each of ``points`` (N, 2) to the polyline ``path`` (M, 2)."""
    if len(path) < 2:
        return np.hypot(*(points - path[:1]).T)
    a, d = path[:-1], np.diff(path, axis=0)
    length2 = np.maximum((d * d).sum(1), 1e-12)
    t = np.clip(((points[:, None, :] - a) * d).sum(-1) / length2, 0.0, 1.0)
    foot = a + t[..., None] * d
    return np.hypot(*np.moveaxis(foot - points[:, None, :], -1, 0)).min(axis=1)


def polyline_length(path: np.ndarray) -> float:
    """Length (m) of a polyline."""
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def polyline_prefix(path: np.ndarray, length: float) -> np.ndarray:
    """The first ``length`` metres of a polyline (all of it if shorter)."""
    out = [path[0]]
    for a, b in itertools.pairwise(path):
        seg = float(np.hypot(*(b - a)))
        if seg >= length:
            out.append(a + (b - a) * (length / max(seg, 1e-12)))
            break
        out.append(b)
        length -= seg
    return np.array(out)


def polyline_suffix(path: np.ndarray, length: float) -> np.ndarray:
    """The polyline without its first ``length`` metres (its last point if shorter)."""
    for k, (a, b) in enumerate(itertools.pairwise(path)):
        seg = float(np.hypot(*(b - a)))
        if seg > length:
            cut = a + (b - a) * (length / max(seg, 1e-12))
            return np.vstack([cut, path[k + 1 :]])
        length -= seg
    return np.asarray(path[-1:], float)


def turning_arc(
    pose: np.ndarray, target_xy: np.ndarray, radius: float, step: float = np.radians(10.0)
) -> np.ndarray | None:
    """A polyline from ``pose`` (x, y, yaw) that leaves along the robot's heading, turns on a
    circle of ``radius`` metres towards ``target_xy`` until it faces it, then runs straight to
    it (the shortest curve-then-straight path a robot that cannot turn tighter would drive).
    Vertices every ``step`` radians on the arc; None when the target lies inside the circle."""
    x, y, yaw = (float(c) for c in pose[:3])
    target = np.asarray(target_xy[:2], float)
    side = 1.0 if heading_error(pose, target) >= 0 else -1.0
    centre = np.array([x - side * radius * np.sin(yaw), y + side * radius * np.cos(yaw)])
    if np.hypot(*(target - centre)) <= radius * (1 + 1e-6):
        return None
    points = [np.array([x, y])]
    swept = 0.0
    while swept < 2 * np.pi:
        heading = yaw + side * swept
        err = heading_error(np.array([*points[-1], heading]), target)
        if side * err <= step:  # faces the target within one more step
            break
        swept += step
        angle = yaw + side * swept - side * np.pi / 2
        points.append(centre + radius * np.array([np.cos(angle), np.sin(angle)]))
    points.append(target)
    return np.array(points)


def heading_error(pose: np.ndarray, target_xy: np.ndarray) -> float:
    """Signed angle (radians) the robot must turn to face a point."""
    d = np.asarray(target_xy[:2], float) - np.asarray(pose[:2], float)
    return float((np.arctan2(d[1], d[0]) - pose[2] + np.pi) % (2 * np.pi) - np.pi)
