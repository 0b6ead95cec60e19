"""Frames and rays: the Kinect-to-table extrinsic and the table-plane intersection.

Pure Python on 3-tuples: a frame has a handful of joints, and for vectors this small plain
floats are several times faster than numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


def rotation_rpy(roll: float, pitch: float, yaw: float) -> Mat3:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (REP-103 fixed-axis roll, pitch, yaw). A positive
    pitch turns the x axis down."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def mat_vec(m: Mat3, v: Sequence[float]) -> Vec3:
    x, y, z = v[0], v[1], v[2]
    return (
        m[0][0] * x + m[0][1] * y + m[0][2] * z,
        m[1][0] * x + m[1][1] * y + m[1][2] * z,
        m[2][0] * x + m[2][1] * y + m[2][2] * z,
    )


def transpose(m: Mat3) -> Mat3:
    return (
        (m[0][0], m[1][0], m[2][0]),
        (m[0][1], m[1][1], m[2][1]),
        (m[0][2], m[1][2], m[2][2]),
    )


def sub(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def norm(v: Sequence[float]) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def angle_deg(a: Sequence[float], b: Sequence[float]) -> float:
    """The angle between two non-zero vectors, in degrees."""
    c = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (norm(a) * norm(b))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def elevation_deg(v: Sequence[float]) -> float:
    """The angle of a non-zero vector above the horizontal (z up), in degrees."""
    return math.degrees(math.asin(max(-1.0, min(1.0, v[2] / norm(v)))))


@dataclass(frozen=True)
class Extrinsic:
    """The Kinect's pose in the table frame: p_table = R p_kinect + t."""

    rotation: Mat3
    translation: Vec3

    @classmethod
    def from_pose(cls, xyz: Sequence[float], rpy: Sequence[float]) -> Extrinsic:
        return cls(rotation_rpy(rpy[0], rpy[1], rpy[2]), (xyz[0], xyz[1], xyz[2]))

    def to_table(self, p: Sequence[float]) -> Vec3:
        r = mat_vec(self.rotation, p)
        t = self.translation
        return (r[0] + t[0], r[1] + t[1], r[2] + t[2])

    def to_kinect(self, p: Sequence[float]) -> Vec3:
        return mat_vec(transpose(self.rotation), sub(p, self.translation))


def table_hit(
    origin: Vec3, direction: Vec3, size: tuple[float, float], margin: float = 0.0
) -> tuple[float, float] | None:
    """Where the ray from `origin` along `direction` (table frame) meets the table top's
    plane z = 0 inside [-margin, Tx + margin] x [-margin, Ty + margin]; None if it rises,
    runs level, starts below the top or lands farther off the table."""
    if direction[2] >= 0.0 or origin[2] <= 0.0:
        return None
    s = -origin[2] / direction[2]
    x = origin[0] + s * direction[0]
    y = origin[1] + s * direction[1]
    if -margin <= x <= size[0] + margin and -margin <= y <= size[1] + margin:
        return (x, y)
    return None
