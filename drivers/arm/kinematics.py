"""Baxter's published kinematics (baxter_description 1.2.0) as data, with a numpy FK.

Every figure here is from `shared/reference/baxter.md`; both arms share the chain and
differ in the mount. The base frame's pose in the table frame is a deploy option
(`ArmGeometry.base`), so the table frame is the only frame outside this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SIDES = ("left", "right")
JOINTS = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")


@dataclass(frozen=True)
class JointSpec:
    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    lower: float
    upper: float
    velocity: float
    effort: float


HALF_PI = math.pi / 2
ARM_CHAIN = (
    JointSpec("s0", (0.055695, 0.0, 0.011038), (0.0, 0.0, 0.0), -1.70168, 1.70168, 1.5, 50.0),
    JointSpec("s1", (0.069, 0.0, 0.27035), (-HALF_PI, 0.0, 0.0), -2.147, 1.047, 1.5, 100.0),
    JointSpec("e0", (0.102, 0.0, 0.0), (HALF_PI, 0.0, HALF_PI), -3.05418, 3.05418, 1.5, 50.0),
    JointSpec("e1", (0.069, 0.0, 0.26242), (-HALF_PI, -HALF_PI, 0.0), -0.05, 2.618, 1.5, 50.0),
    JointSpec("w0", (0.10359, 0.0, 0.0), (HALF_PI, 0.0, HALF_PI), -3.059, 3.059, 4.0, 15.0),
    JointSpec("w1", (0.01, 0.0, 0.2707), (-HALF_PI, -HALF_PI, 0.0), -1.5708, 2.094, 4.0, 15.0),
    JointSpec("w2", (0.115975, 0.0, 0.0), (HALF_PI, 0.0, HALF_PI), -3.059, 3.059, 4.0, 15.0),
)
HAND_XYZ = (0.0, 0.0, 0.11355)
# The SDK's default end point: the electric gripper with extended fingers.
GRIPPER_ENDPOINT = 0.1577
FINGER_TRAVEL = 0.0208
MOUNTS = {
    "left": ((0.024645, 0.219645, 0.118588), (0.0, 0.0, 0.7854)),
    "right": ((0.024645, -0.219645, 0.118588), (0.0, 0.0, -0.7854)),
}
HEAD_XYZ = (0.06, 0.0, 0.686)
NEUTRAL = (0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0)
# The SDK's tucked pose (left arm; the right arm mirrors it): the idle arm is parked here.
TUCKED = (-1.0, -2.07, 3.0, 2.55, 0.0, 0.01, 0.0)
MIRROR = (-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0)
# The holding arm's home: the tool point above the table's near edge, in the base frame.
# (Baxter's neutral pose would put the gripper into a table 0.10 m above the base.)
HOME_POINT_BASE = (0.50, 0.35, 0.45)
LOWER = np.array([j.lower for j in ARM_CHAIN])
UPPER = np.array([j.upper for j in ARM_CHAIN])
VELOCITY = np.array([j.velocity for j in ARM_CHAIN])


def joint_names(side: str) -> tuple[str, ...]:
    return tuple(f"{side}_{j}" for j in JOINTS)


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def transform(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(rpy)
    t[:3, 3] = xyz
    return t


def rot_z(q: float) -> np.ndarray:
    t = np.eye(4)
    c, s = math.cos(q), math.sin(q)
    t[:2, :2] = [[c, -s], [s, c]]
    return t


def endpoint_transform(side: str, q: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """The gripper end point's 4x4 pose in the robot's base frame for joint angles q."""
    xyz, rpy = MOUNTS[side]
    t = transform(xyz, rpy)
    for spec, angle in zip(ARM_CHAIN, q, strict=True):
        t = t @ transform(spec.xyz, spec.rpy) @ rot_z(float(angle))
    end: np.ndarray = t @ transform((0.0, 0.0, HAND_XYZ[2] + GRIPPER_ENDPOINT), (0.0, 0.0, 0.0))
    return end


def hand_position(side: str, q: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """The hand link's origin (the gripper's mount) in the base frame."""
    t = endpoint_transform(side, q) @ transform((0.0, 0.0, -GRIPPER_ENDPOINT), (0.0, 0.0, 0.0))
    position: np.ndarray = t[:3, 3]
    return position


@dataclass(frozen=True)
class ArmGeometry:
    """Where the robot stands and how it carries the object: shared by both drivers and the
    clearance map, so that all three agree on what a hover over xy means."""

    base: tuple[float, float, float] = (-0.25, 0.94, -0.10)
    hover_height: float = 0.15
    box_size: float = 0.05
    release_gap: float = 0.01
    side: str = "left"

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ValueError(f"side must be one of {', '.join(SIDES)}; got {self.side!r}")
        if not 0.0 < self.box_size <= 0.2:
            raise ValueError(f"box_size must be in (0, 0.2] metres; got {self.box_size}")
        if self.hover_height < self.box_size + self.release_gap:
            raise ValueError(
                f"hover_height ({self.hover_height} m) must clear the box: at least "
                f"box_size + release_gap = {self.box_size + self.release_gap:.3g} m"
            )

    @property
    def home_point(self) -> tuple[float, float, float]:
        """The tool point at home, in the table frame (mirrored for the right arm)."""
        x, y, z = HOME_POINT_BASE
        if self.side == "right":
            y = -y
        bx, by, bz = self.base
        return (bx + x, by + y, bz + z)

    def hover_point(self, xy: tuple[float, float]) -> tuple[float, float, float]:
        """Tool point (the box's centre) over xy: the box's bottom at hover_height."""
        return (xy[0], xy[1], self.hover_height + self.box_size / 2)

    def release_point(self, xy: tuple[float, float]) -> tuple[float, float, float]:
        """Tool point when the gripper opens: the box's bottom release_gap above the table."""
        return (xy[0], xy[1], self.release_gap + self.box_size / 2)
