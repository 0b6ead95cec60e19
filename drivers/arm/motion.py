"""Motion timing: joint-space trajectories within Baxter's velocity limits, and a
Cartesian motion model for the file driver and the evaluator.

A joint move follows a quintic (minimum-jerk) profile: zero velocity and acceleration
at both ends, peak joint speed 1.875 x the mean. Its duration makes the fastest-moving
joint just reach `speed` x its velocity limit (the SDK's `set_joint_position_speed`,
default 0.3). `motion_time` predicts the same from Cartesian distances alone, with an
effective lever arm fitted against the pybullet model (docs/arm.md).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np

from placemate.drivers.arm.kinematics import VELOCITY, ArmGeometry

DEFAULT_SPEED = 0.3
PEAK_FACTOR = 1.875
MIN_MOVE_S = 0.1
GRIPPER_S = 0.3
# Fitted against the pybullet model on the default scene (see docs/arm.md):
# the fastest joint turns about 1 rad per EFFECTIVE_RADIUS metres of tool travel.
EFFECTIVE_RADIUS = 0.68
SHOULDER_VELOCITY = float(VELOCITY[0])
MOTION_KINDS = ("hover", "place", "home", "stop")


def quintic(s: float) -> float:
    """Minimum-jerk progress 0..1 for normalised time s in 0..1."""
    s = min(1.0, max(0.0, s))
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def joint_move_time(q0: Sequence[float] | np.ndarray, q1: Sequence[float] | np.ndarray,
                    speed: float = DEFAULT_SPEED) -> float:
    """Seconds for a quintic joint move whose fastest joint peaks at speed x its limit."""
    delta = np.abs(np.asarray(q1, dtype=float) - np.asarray(q0, dtype=float))
    if not np.any(delta > 1e-9):
        return 0.0
    return max(MIN_MOVE_S, float(np.max(PEAK_FACTOR * delta / (VELOCITY * speed))))


def joint_waypoints(q0: np.ndarray, q1: np.ndarray, duration: float,
                    dt: float) -> Iterator[np.ndarray]:
    """Joint positions every dt along the quintic move, ending exactly at q1."""
    steps = max(1, math.ceil(duration / dt))
    for k in range(1, steps + 1):
        yield q0 + (q1 - q0) * quintic(k / steps)


def cartesian_move_time(distance: float, speed: float = DEFAULT_SPEED) -> float:
    """The motion model: seconds to move the tool `distance` metres (joint-space move)."""
    if distance <= 1e-9:
        return 0.0
    angle = distance / EFFECTIVE_RADIUS
    return max(MIN_MOVE_S, PEAK_FACTOR * angle / (SHOULDER_VELOCITY * speed))


def _dist(a: Sequence[float], b: Sequence[float]) -> float:
    return math.dist(a, b)


def motion_time(kind: str, start_xyz: Sequence[float], target_xyz: Sequence[float], *,
                speed: float = DEFAULT_SPEED, geometry: ArmGeometry | None = None) -> float:
    """Seconds the arm takes for a command, from the tool point `start_xyz` (table frame).

    - hover: to `target_xyz` (the hover point over the target xy);
    - place: to the hover point over target's xy (if not there), down to the release point,
      open the gripper, back up to the hover point (target's z is ignored);
    - home: to `target_xyz` (the home point); stop: 0.
    """
    g = geometry or ArmGeometry()
    if kind == "hover" or kind == "home":
        return cartesian_move_time(_dist(start_xyz, target_xyz), speed)
    if kind == "place":
        xy = (float(target_xyz[0]), float(target_xyz[1]))
        over = g.hover_point(xy)
        drop = over[2] - g.release_point(xy)[2]
        return (cartesian_move_time(_dist(start_xyz, over), speed)
                + 2.0 * cartesian_move_time(drop, speed) + GRIPPER_S)
    if kind == "stop":
        return 0.0
    raise ValueError(f"kind must be one of {', '.join(MOTION_KINDS)}; got {kind!r}")
