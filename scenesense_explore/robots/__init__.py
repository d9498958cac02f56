"""Robot platforms: one source of truth for a robot's body and limits, read by the env's
simulated robot, the path follower, the planner's safety margins and the coverage tracker.

The room is upstream of every other: it imports nothing from the package. Metres, seconds,
radians, kilograms.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

MAX_RADIUS_M = 0.25  # the house generator guarantees passages for bodies up to this radius


@dataclass(frozen=True)
class RobotSpec:
    """A robot platform: body, speed and turn limits, and how quickly it reacts.

    ``max_speed`` is what the simulated actuators allow; ``cruise_speed`` what the follower
    drives at (at most ``max_speed``). ``braking_decel`` is the deceleration the follower's
    speed caps plan with, at most ``max_accel`` so the robot can follow the braking curve.
    ``response_time`` runs from a command to the start of braking (control period plus the
    velocity tracking lag).
    """

    name: str = "custom"
    radius: float = 0.2  # m, the body is a cylinder
    height: float = 1.0  # m
    mass: float = 20.0  # kg
    max_speed: float = 1.0  # m/s, forward or backward
    cruise_speed: float = 0.7  # m/s
    max_accel: float = 2.0  # m/s²
    braking_decel: float = 1.5  # m/s²
    max_turn_rate: float = 1.5  # rad/s
    max_turn_accel: float = 4.0  # rad/s²
    response_time: float = 0.12  # s

    def __post_init__(self) -> None:
        positive = (
            "radius",
            "height",
            "mass",
            "max_speed",
            "cruise_speed",
            "max_accel",
            "braking_decel",
            "max_turn_rate",
            "max_turn_accel",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"robot {name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.response_time) and self.response_time >= 0):
            raise ValueError(f"robot response_time must be >= 0 s, got {self.response_time!r}")
        if self.radius > MAX_RADIUS_M:
            raise ValueError(
                f"robot radius must be <= {MAX_RADIUS_M} m (the passages houses guarantee), "
                f"got {self.radius}"
            )
        if self.cruise_speed > self.max_speed:
            raise ValueError(
                f"cruise_speed {self.cruise_speed} m/s exceeds max_speed {self.max_speed} m/s"
            )
        if self.braking_decel > self.max_accel:
            raise ValueError(
                f"braking_decel {self.braking_decel} m/s² exceeds max_accel "
                f"{self.max_accel} m/s²: the robot could not follow its braking curve"
            )

    def stopping_distance(self, speed: float) -> float:
        """Metres a robot at ``speed`` (m/s) travels before it stands: ``response_time`` at
        that speed, then braking at ``braking_decel``."""
        return speed * self.response_time + speed**2 / (2 * self.braking_decel)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


ROBOT_PRESETS: dict[str, RobotSpec] = {
    # Today's benchmark robot: cruising at 0.7 m/s it stops within 0.25 m, about 4 % of a
    # perfect 6 m camera's range.
    "default": RobotSpec(name="default"),
    # A slow indoor base: Explore-Bench's simulated TurtleBot3 (0.5 m/s, 0.3 m/s²; Xu et al.,
    # "Explore-Bench", ICRA 2022).
    "turtlebot3": RobotSpec(
        name="turtlebot3",
        max_speed=0.6,
        cruise_speed=0.5,
        max_accel=0.5,
        braking_decel=0.3,
        max_turn_rate=1.5,
        max_turn_accel=3.0,
    ),
    # A fast ground robot: the vehicle of CMU's autonomous exploration development
    # environment (2.0 m/s, 2.5 m/s²; Cao et al., 2022). Its body is 0.6 x 0.6 m; the
    # radius stays at the 0.25 m the house generator guarantees passages for.
    "cmu-fast": RobotSpec(
        name="cmu-fast",
        radius=0.25,
        mass=40.0,
        max_speed=2.5,
        cruise_speed=2.0,
        max_accel=2.5,
        braking_decel=2.5,
        max_turn_rate=2.0,
        max_turn_accel=6.0,
    ),
    # Faster still: FASTER's 5 m/s², flights at several m/s (Tordesillas et al., T-RO 2022)
    # and the 4 m/s racecar of Katyal et al. ("High-speed robot navigation using predicted
    # occupancy maps", ICRA 2021), at 3.5 m/s cruise.
    "racecar": RobotSpec(
        name="racecar",
        radius=0.25,
        mass=10.0,
        max_speed=4.0,
        cruise_speed=3.5,
        max_accel=5.0,
        braking_decel=4.0,
        max_turn_rate=2.5,
        max_turn_accel=8.0,
        response_time=0.12,
    ),
}
DEFAULT_ROBOT = ROBOT_PRESETS["default"]
ROBOT_FIELDS = tuple(f.name for f in fields(RobotSpec) if f.name != "name")


def robot_preset(
    spec: str | RobotSpec | Mapping[str, Any] | None = None, **overrides: Any
) -> RobotSpec:
    """A robot from a preset name, a spec or a mapping (``{"preset": "cmu-fast",
    "cruise_speed": 1.8}``), with ``overrides`` applied; a clear error for unknown names or
    fields."""
    if spec is None:
        spec = DEFAULT_ROBOT
    if isinstance(spec, Mapping):
        values = dict(spec)
        base = robot_preset(values.pop("preset", "default"))
        return robot_preset(base, **values, **overrides)
    if isinstance(spec, str):
        if spec not in ROBOT_PRESETS:
            raise ValueError(f"unknown robot preset {spec!r}; known: {sorted(ROBOT_PRESETS)}")
        spec = ROBOT_PRESETS[spec]
    if not isinstance(spec, RobotSpec):
        raise TypeError(f"a robot is a preset name, a RobotSpec or a mapping, got {spec!r}")
    unknown = set(overrides) - set(ROBOT_FIELDS)
    if unknown:
        raise ValueError(f"unknown robot fields {sorted(unknown)}; known: {list(ROBOT_FIELDS)}")
    if overrides:
        spec = replace(spec, name=f"{spec.name}+custom", **overrides)
    return spec


__all__ = [
    "DEFAULT_ROBOT",
    "MAX_RADIUS_M",
    "ROBOT_FIELDS",
    "ROBOT_PRESETS",
    "RobotSpec",
    "robot_preset",
]
