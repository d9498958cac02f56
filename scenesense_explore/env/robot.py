"""A planar ground robot in MuJoCo: a cylinder on x, y and yaw joints among the house's boxes.

The house's static geometry enters MuJoCo as box geoms: the generator's own boxes for
procedural houses, boxes greedily merged from ground-truth voxels for loaded meshes. The
floor and ceiling are left out, so every contact is one with a wall or furniture.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from scenesense_explore.houses.geometry import Box
from scenesense_explore.houses.groundtruth import GroundTruth, greedy_boxes
from scenesense_explore.houses.house import House
from scenesense_explore.robots import DEFAULT_ROBOT, RobotSpec, robot_preset


@dataclass(frozen=True)
class RobotConfig:
    """The simulated robot: a platform's body and limits (``spec``, a ``RobotSpec`` from
    ``scenesense_explore.robots``) and the physics settings. Metres, seconds."""

    spec: RobotSpec = DEFAULT_ROBOT
    physics_dt: float = 0.02  # s per MuJoCo step
    clearance: float = 0.01  # gap between the floor and the bottom of the base

    @classmethod
    def of(cls, robot: RobotConfig | RobotSpec | str | Mapping[str, Any] | None) -> RobotConfig:
        """A config from a config, a spec, a preset name or a mapping (see ``robot_preset``)."""
        if isinstance(robot, RobotConfig):
            return robot
        return cls(spec=robot_preset(robot))

    @property
    def radius(self) -> float:
        return self.spec.radius

    @property
    def height(self) -> float:
        return self.spec.height

    @property
    def mass(self) -> float:
        return self.spec.mass

    @property
    def max_speed(self) -> float:
        return self.spec.max_speed

    @property
    def max_turn_rate(self) -> float:
        return self.spec.max_turn_rate

    @property
    def max_accel(self) -> float:
        return self.spec.max_accel

    @property
    def max_turn_accel(self) -> float:
        return self.spec.max_turn_accel


def boxes_from_voxels(gt: GroundTruth, max_height: float = 2.5) -> list[Box]:
    """Disjoint boxes exactly covering the occupied voxels above the floor slab."""
    occ = gt.occupancy.copy()
    occ[:, :, : gt.floor_layer + 1] = False
    k_top = int(np.ceil((max_height - gt.origin[2]) / gt.voxel_size))
    occ[:, :, k_top:] = False
    v, o = gt.voxel_size, gt.origin
    return [
        Box(tuple(o + np.array(b[:3]) * v), tuple(o + np.array(b[3:]) * v), kind="voxels")
        for b in greedy_boxes(occ)
    ]


def collision_boxes(house: House) -> list[Box]:
    """The static boxes the robot can hit (no floor, no ceiling)."""
    if house.boxes is not None:
        return [b for b in house.boxes if b.kind not in ("floor", "ceiling")]
    return boxes_from_voxels(house.ground_truth)


def build_model(house: House, robot: RobotConfig) -> mujoco.MjModel:
    """Compile the MuJoCo model of this house with the robot at the origin."""
    geoms = []
    for n, b in enumerate(collision_boxes(house)):
        c, h = b.center, b.size / 2
        geoms.append(
            f'<geom name="s{n}" type="box" pos="{c[0]:.5f} {c[1]:.5f} {c[2]:.5f}" '
            f'size="{h[0]:.5f} {h[1]:.5f} {h[2]:.5f}"/>'
        )
    z = robot.clearance + robot.height / 2
    kv_lin = 50.0 * robot.mass
    inertia = robot.mass * robot.radius**2 / 2
    xml = f"""
<mujoco model="{house.name}">
  <option timestep="{robot.physics_dt}" gravity="0 0 0" integrator="implicitfast"/>
  <default><geom contype="1" conaffinity="1" friction="0.6 0.005 0.0001"/></default>
  <worldbody>
    {"".join(geoms)}
    <body name="robot" pos="0 0 {z}">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1"/>
      <geom name="base" type="cylinder" size="{robot.radius} {robot.height / 2}"
            mass="{robot.mass}"/>
    </body>
  </worldbody>
  <actuator>
    <velocity joint="x" kv="{kv_lin}" forcerange="-{4 * kv_lin} {4 * kv_lin}"
              forcelimited="true"/>
    <velocity joint="y" kv="{kv_lin}" forcerange="-{4 * kv_lin} {4 * kv_lin}"
              forcelimited="true"/>
    <velocity joint="yaw" kv="{50.0 * inertia}"/>
  </actuator>
</mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


class Robot:
    """Drives the MuJoCo robot with velocity commands under acceleration limits and reports
    contacts with the house."""

    def __init__(self, house: House, config: RobotConfig | None = None) -> None:
        self.config = config or RobotConfig()
        self.model = build_model(house, self.config)
        self.data = mujoco.MjData(self.model)
        base = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "base")
        if not (self.model.geom_bodyid[np.arange(self.model.ngeom) != base] == 0).all():
            raise RuntimeError("every geom but the robot's base must belong to the world body")
        self.command = np.zeros(2)  # current (linear, angular) command after rate limits
        self.touching = False  # in contact at the end of the last physics step
        self.impact_speeds: list[float] = []  # m/s at the onset of each contact, this episode

    def reset(self, pose: np.ndarray) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:3] = pose
        self.command[:] = 0
        self.impact_speeds = []
        mujoco.mj_forward(self.model, self.data)
        self.touching = self.in_contact()

    @property
    def pose(self) -> np.ndarray:
        """(x, y, yaw) with yaw wrapped to [-pi, pi)."""
        x, y, yaw = self.data.qpos[:3]
        return np.array([x, y, (yaw + np.pi) % (2 * np.pi) - np.pi])

    @property
    def speed(self) -> float:
        return float(np.hypot(self.data.qvel[0], self.data.qvel[1]))

    def in_contact(self) -> bool:
        """True while the base penetrates a wall or a piece of furniture."""
        # Every contact is the base's: the house's geoms all belong to the world body, whose
        # geoms MuJoCo never collides with each other (checked when the model is built).
        return bool((self.data.contact.dist < 0).any())

    def step(self, linear: float, angular: float, duration: float) -> tuple[float, int, float]:
        """Track a body-frame velocity command for ``duration`` seconds, rounded to whole
        physics steps (at least one); returns the seconds spent in contact with the house, the
        number of contacts that began (each one's speed just before it, in ``impact_speeds``),
        and the seconds actually simulated."""
        cfg = self.config
        v_goal = min(max(float(linear), -cfg.max_speed), cfg.max_speed)
        w_goal = min(max(float(angular), -cfg.max_turn_rate), cfg.max_turn_rate)
        dv, dw = cfg.max_accel * cfg.physics_dt, cfg.max_turn_accel * cfg.physics_dt
        v, w = float(self.command[0]), float(self.command[1])
        qpos, ctrl = self.data.qpos, self.data.ctrl
        contact_s, onsets = 0.0, 0
        n_steps = max(1, round(duration / cfg.physics_dt))
        for _ in range(n_steps):
            v += min(max(v_goal - v, -dv), dv)
            w += min(max(w_goal - w, -dw), dw)
            yaw = qpos[2]
            ctrl[0], ctrl[1], ctrl[2] = v * math.cos(yaw), v * math.sin(yaw), w
            before = self.speed
            mujoco.mj_step(self.model, self.data)
            touching = bool(self.data.ncon) and self.in_contact()
            if touching:
                contact_s += cfg.physics_dt
                if not self.touching:
                    onsets += 1
                    self.impact_speeds.append(before)
            self.touching = touching
        self.command[:] = (v, w)
        return contact_s, onsets, n_steps * cfg.physics_dt
