"""The project's own Baxter URDF, written from the kinematics table with primitive shapes.

Both arms follow `kinematics.ARM_CHAIN`; every link is a cylinder from its joint to the
next joint (so collisions follow the real links' axes), the hand carries an electric
gripper of boxes, and the end point `<side>_gripper` sits `GRIPPER_ENDPOINT` beyond the
hand. The head is fixed (nothing here pans it). No meshes: nothing to load but this text.
"""

from __future__ import annotations

import math

import numpy as np

from placemate.drivers.arm.kinematics import (
    ARM_CHAIN,
    GRIPPER_ENDPOINT,
    HAND_XYZ,
    HEAD_XYZ,
    MOUNTS,
    SIDES,
)

# Link radii along the chain (s0's link .. w2's link), close to Baxter's casings.
LINK_RADII = (0.07, 0.06, 0.055, 0.05, 0.045, 0.04, 0.04)
LINK_MASSES = (5.7, 3.2, 4.3, 2.1, 2.4, 1.7, 0.5)
FINGER_WIDTH = 0.01
FINGER_DEPTH = 0.02
FINGER_GAP = 0.05
GRIPPER_BASE = (0.06, 0.10, 0.035)


def _f(v: float) -> str:
    return f"{v:.6g}"


def _xyz(v: tuple[float, ...] | np.ndarray) -> str:
    return " ".join(_f(float(x)) for x in v)


def _inertial(mass: float) -> str:
    i = _f(mass * 0.01)
    return (f'<inertial><mass value="{_f(mass)}"/><origin xyz="0 0 0"/>'
            f'<inertia ixx="{i}" ixy="0" ixz="0" iyy="{i}" iyz="0" izz="{i}"/></inertial>')


def _shape(geometry: str, xyz: tuple[float, ...] | np.ndarray, rpy: tuple[float, ...],
           color: str) -> str:
    origin = f'<origin xyz="{_xyz(xyz)}" rpy="{_xyz(rpy)}"/>'
    return (f'<visual>{origin}<geometry>{geometry}</geometry>'
            f'<material name="{color}"/></visual>'
            f'<collision>{origin}<geometry>{geometry}</geometry></collision>')


def _segment(end: tuple[float, float, float], radius: float, color: str) -> str:
    """A cylinder from the link's origin to `end` (in the link frame)."""
    v = np.array(end, dtype=float)
    length = float(np.linalg.norm(v))
    d = v / length
    # Cylinders lie along z: pitch then yaw turn z onto d.
    pitch = math.acos(max(-1.0, min(1.0, float(d[2]))))
    yaw = math.atan2(float(d[1]), float(d[0]))
    geometry = f'<cylinder radius="{_f(radius)}" length="{_f(length)}"/>'
    return _shape(geometry, v / 2, (0.0, pitch, yaw), color)


def _link(name: str, body: str = "", mass: float = 0.01) -> str:
    return f'<link name="{name}">{_inertial(mass)}{body}</link>'


def _fixed(name: str, parent: str, child: str, xyz: tuple[float, ...],
           rpy: tuple[float, ...] = (0.0, 0.0, 0.0)) -> str:
    return (f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_xyz(xyz)}" rpy="{_xyz(rpy)}"/></joint>')


def _arm(side: str) -> str:
    mount_xyz, mount_rpy = MOUNTS[side]
    parts = [_link(f"{side}_arm_mount"),
             _fixed(f"{side}_torso_arm_mount", "torso", f"{side}_arm_mount", mount_xyz, mount_rpy)]
    parent = f"{side}_arm_mount"
    ends = [spec.xyz for spec in ARM_CHAIN[1:]] + [HAND_XYZ]
    for spec, end, radius, mass in zip(ARM_CHAIN, ends, LINK_RADII, LINK_MASSES, strict=True):
        child = f"{side}_{spec.name}_link"
        parts.append(_link(child, _segment(end, radius, "red"), mass))
        parts.append(
            f'<joint name="{side}_{spec.name}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{_xyz(spec.xyz)}" rpy="{_xyz(spec.rpy)}"/>'
            f'<axis xyz="0 0 1"/><limit lower="{_f(spec.lower)}" upper="{_f(spec.upper)}" '
            f'velocity="{_f(spec.velocity)}" effort="{_f(spec.effort)}"/></joint>'
        )
        parent = child
    gx, gy, gz = GRIPPER_BASE
    finger_len = GRIPPER_ENDPOINT - gz
    hand = _shape(f'<box size="{_xyz((gx, gy, gz))}"/>', (0.0, 0.0, gz / 2), (0.0, 0.0, 0.0), "grey")
    for sign in (-1.0, 1.0):
        y = sign * (FINGER_GAP / 2 + FINGER_WIDTH / 2)
        hand += _shape(f'<box size="{_xyz((FINGER_DEPTH, FINGER_WIDTH, finger_len))}"/>',
                       (0.0, y, gz + finger_len / 2), (0.0, 0.0, 0.0), "grey")
    parts.append(_link(f"{side}_hand", hand, 0.6))
    parts.append(_fixed(f"{side}_hand_joint", parent, f"{side}_hand", HAND_XYZ))
    parts.append(_link(f"{side}_gripper"))
    parts.append(_fixed(f"{side}_endpoint", f"{side}_hand", f"{side}_gripper",
                        (0.0, 0.0, GRIPPER_ENDPOINT)))
    return "".join(parts)


def baxter_urdf() -> str:
    """The whole robot: base, torso, head and screen, both arms with grippers."""
    torso = _shape('<box size="0.26 0.34 0.62"/>', (-0.04, 0.0, 0.21), (0.0, 0.0, 0.0), "red")
    head = _shape('<box size="0.05 0.26 0.16"/>', (0.12, 0.0, 0.0), (0.0, 0.0, 0.0), "black")
    pedestal = _shape('<cylinder radius="0.15" length="0.5"/>', (0.0, 0.0, -0.35),
                      (0.0, 0.0, 0.0), "grey")
    parts = [
        '<?xml version="1.0"?><robot name="baxter">',
        '<material name="red"><color rgba="0.7 0.1 0.1 1"/></material>',
        '<material name="grey"><color rgba="0.4 0.4 0.4 1"/></material>',
        '<material name="black"><color rgba="0.05 0.05 0.05 1"/></material>',
        _link("base", pedestal, 50.0),
        _link("torso", torso, 30.0),
        _fixed("torso_t0", "base", "torso", (0.0, 0.0, 0.0)),
        _link("head", head, 1.0),
        _fixed("head_pan", "torso", "head", HEAD_XYZ),
    ]
    parts.extend(_arm(side) for side in SIDES)
    parts.append("</robot>")
    return "\n".join(parts)
