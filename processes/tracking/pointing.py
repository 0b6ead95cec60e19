"""Is an arm pointing at the table, and where? (pure: no bus, no I/O)

An arm *points* when its forearm is raised out of the rest pose and the arm is nearly
straight. "Raised" is measured against the person's own spine (torso -> neck), so a
sensor tilt that the extrinsic does not capture cannot turn a hanging arm into a raised
one. To start a gesture the pose must pass the strict `*_enter` thresholds and then keep
at least the looser `*_exit` ones for `min_duration` seconds (so an arm swinging past is
not a gesture); a gesture ends once the pose has failed the exit thresholds for longer
than `release` seconds.

A raised arm gives a target only while its ray is *steady*: the ray direction's angular
speed, the least-squares slope of its unit vector over the last `steady_window` seconds,
must stay below `steady_speed`. An arm still rising, lowering or swinging to a new aim
therefore gives no target, however straight and raised it is.

While an arm points, its ray (shoulder->hand, or elbow->hand) is cast onto the table top
through the extrinsic; a ray that rises, runs level or lands more than `edge_margin` off
the table gives no target (one that lands within it is reported where it lands, off the
table: dropping it would pull the targets of an aim at an edge cell inward). A frame with
a missing, non-finite or low-confidence joint of the arm (or of the spine) gives no
pointing for that arm. Targets are smoothed by a One Euro filter that
restarts with every gesture.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from placemate.processes.tracking.filter import OneEuro2D
from placemate.runtime.geometry import (
    Extrinsic,
    Vec3,
    angle_deg,
    elevation_deg,
    norm,
    sub,
    table_hit,
)
from placemate.runtime.messages import Pointing

ARMS = ("left", "right")
RAYS = ("shoulder", "elbow")
MIN_SEGMENT = 0.05  # metres: a shorter upper arm or forearm is a tracking glitch
# Default sensor pose: on Baxter's head (torso + 0.686 m, plus the mount), above the
# robot's base at (-0.25, 0.94, -0.10), looking at the person and tilted 0.25 rad down.
DEFAULT_SENSOR_XYZ = (-0.19, 0.94, 0.74)
DEFAULT_SENSOR_RPY = (0.0, 0.25, 0.0)


@dataclass(frozen=True)
class TrackingOptions:
    """The detection rule's thresholds and the extrinsic (angles in degrees, times in s)."""

    ray: str = "shoulder"  # the ray's start joint: "shoulder" (shoulder->hand) or "elbow"
    min_confidence: float = 0.6  # below this a joint is not trusted (Kinect "inferred" = 0.5)
    raise_enter: float = -60.0  # forearm elevation over the body's horizontal to start a gesture
    raise_exit: float = -65.0  # ... and to keep it
    bend_enter: float = 20.0  # largest elbow bend (upper arm vs forearm) to start
    bend_exit: float = 25.0  # ... and to keep
    min_duration: float = 0.25
    release: float = 0.1
    # One Euro filter. A cutoff fc lags a moving target by 1/(2 pi fc): 4.8 Hz keeps that
    # within one frame at 30 Hz (33 ms) at any speed, and faster targets lag less.
    filter_min_cutoff: float = 4.8  # Hz
    filter_beta: float = 1.0  # Hz per m/s of target speed
    filter_d_cutoff: float = 1.0  # Hz
    # A steady ray: a held point turns its ray at <= 33 deg/s in the sim (white 1.5 deg
    # jitter) and <= 11 deg/s in the real recordings; rising, lowering and re-aiming arms
    # turn it at 60-280 deg/s. The window's slope needs >= 3 frames.
    steady_speed: float = 40.0  # deg/s: the fastest a ray may turn and still give targets
    steady_window: float = 0.2  # s over which the ray's angular speed is measured
    # Hits this far (m) off the table's edge are still reported, where they land: dropping
    # them would pull the targets of a gesture at an edge cell inward.
    edge_margin: float = 0.15
    sensor_xyz: tuple[float, float, float] = DEFAULT_SENSOR_XYZ  # Kinect origin, table frame
    sensor_rpy: tuple[float, float, float] = DEFAULT_SENSOR_RPY  # Kinect roll, pitch, yaw
    # Whose `planner/action` the sim person answers (others are rejected and counted);
    # empty: anyone's. Tests that play the planner add their own name.
    action_sources: tuple[str, ...] = ("planner",)

    def __post_init__(self) -> None:
        if self.ray not in RAYS:
            raise ValueError(f"ray: must be one of {', '.join(RAYS)}; got {self.ray!r}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"min_confidence: must be within 0..1, got {self.min_confidence}")
        if self.raise_exit > self.raise_enter:
            raise ValueError("raise_exit: must not exceed raise_enter (hysteresis)")
        if self.bend_exit < self.bend_enter:
            raise ValueError("bend_exit: must not be below bend_enter (hysteresis)")
        if self.min_duration < 0 or self.release < 0:
            raise ValueError("min_duration and release: must be >= 0 seconds")
        if self.filter_min_cutoff <= 0 or self.filter_d_cutoff <= 0 or self.filter_beta < 0:
            raise ValueError("filter_min_cutoff, filter_d_cutoff must be > 0; filter_beta >= 0")
        if not (math.isfinite(self.steady_speed) and self.steady_speed > 0):
            raise ValueError(f"steady_speed: must be > 0 degrees per second, got {self.steady_speed}")
        if not (math.isfinite(self.steady_window) and 0 < self.steady_window <= 2.0):
            raise ValueError(f"steady_window: must be within (0, 2] seconds, got {self.steady_window}")
        if not (math.isfinite(self.edge_margin) and 0.0 <= self.edge_margin <= 1.0):
            raise ValueError(f"edge_margin: must be within 0..1 metres, got {self.edge_margin}")
        if not all(isinstance(s, str) and 0 < len(s) <= 64 for s in self.action_sources):
            raise ValueError("action_sources: process names (1..64 characters), e.g. [\"planner\"]")


@dataclass(frozen=True)
class ArmReading:
    """One arm in one frame. `pose` is how the frame alone scores the arm: "enter",
    "hold" (only the exit thresholds), "out", or "invalid" (joints missing/untrusted)."""

    arm: str
    state: str  # "idle", "candidate" or "raised"
    pose: str
    elevation: float | None  # the ray's elevation, degrees
    origin: Vec3 | None  # the ray's start, table frame
    target: tuple[float, float] | None  # smoothed table point, while raised and on the table (+ margin)
    confidence: float
    since: float | None  # while raised: when the gesture started (its first "enter" frame)
    speed: float | None  # the ray's angular speed over steady_window, deg/s (None: too few frames)


@dataclass(frozen=True)
class FrameResult:
    t: float
    arms: tuple[ArmReading, ...]  # left, right
    pointing: Pointing | None  # the arm that points at the table (most confident one)


class _Arm:
    """The per-arm gesture state machine and target filter."""

    def __init__(self, name: str, o: TrackingOptions) -> None:
        self.name = name
        self.o = o
        self.shoulder = f"{name}_shoulder"
        self.elbow = f"{name}_elbow"
        self.hand = f"{name}_hand"
        self.state = "idle"
        self.since = 0.0  # candidate start
        self.last_kept = 0.0  # last frame that kept the gesture
        self.filter = OneEuro2D(o.filter_min_cutoff, o.filter_beta, o.filter_d_cutoff)
        self.rays: deque[tuple[float, Vec3]] = deque()  # (t, unit ray) within steady_window

    def _ray_speed(self, t: float, ray: Vec3 | None) -> float | None:
        """The ray's angular speed in deg/s: the norm of the least-squares slope of its unit
        vector over the last steady_window seconds (for small turns, |d'| = the turn rate)."""
        rays = self.rays
        n = norm(ray) if ray is not None else 0.0
        if ray is not None and n > 1e-9:
            rays.append((t, (ray[0] / n, ray[1] / n, ray[2] / n)))
        while rays and rays[0][0] < t - self.o.steady_window - 1e-9:
            rays.popleft()
        if len(rays) < 3:
            return None
        k = len(rays)
        mt = sum(r[0] for r in rays) / k
        var = sum((r[0] - mt) ** 2 for r in rays)
        if var <= 0.0:
            return None
        slope = [0.0, 0.0, 0.0]
        for i in range(3):
            m = sum(r[1][i] for r in rays) / k
            slope[i] = sum((r[0] - mt) * (r[1][i] - m) for r in rays) / var
        return math.degrees(norm(slope))

    def _joint(
        self, name: str, joints: Mapping[str, Sequence[float]], conf: Mapping[str, float]
    ) -> Sequence[float] | None:
        p = joints.get(name)
        if p is None or conf.get(name, 0.0) < self.o.min_confidence:
            return None
        if not (math.isfinite(p[0]) and math.isfinite(p[1]) and math.isfinite(p[2])):
            return None
        return p

    def update(
        self,
        t: float,
        joints: Mapping[str, Sequence[float]],
        conf: Mapping[str, float],
        ext: Extrinsic,
        size: tuple[float, float],
    ) -> ArmReading:
        o = self.o
        s_k = self._joint(self.shoulder, joints, conf)
        e_k = self._joint(self.elbow, joints, conf)
        h_k = self._joint(self.hand, joints, conf)
        n_k = self._joint("neck", joints, conf)
        t_k = self._joint("torso", joints, conf)
        pose = "invalid"
        elevation: float | None = None
        origin: Vec3 | None = None
        hit: tuple[float, float] | None = None
        ray: Vec3 | None = None
        confidence = 0.0
        if s_k is not None and e_k is not None and h_k is not None and n_k is not None and t_k is not None:
            # Angles need no frame change: they are measured in the Kinect frame.
            upper, fore, spine = sub(e_k, s_k), sub(h_k, e_k), sub(n_k, t_k)
            if min(norm(upper), norm(fore), norm(spine)) >= MIN_SEGMENT:
                bend = angle_deg(upper, fore)
                lift = 90.0 - angle_deg(fore, spine)  # relative to the body, whatever the tilt
                if lift >= o.raise_enter and bend <= o.bend_enter:
                    pose = "enter"
                elif lift >= o.raise_exit and bend <= o.bend_exit:
                    pose = "hold"
                else:
                    pose = "out"
                h = ext.to_table(h_k)
                origin = ext.to_table(s_k if o.ray == "shoulder" else e_k)
                ray = sub(h, origin)
                elevation = elevation_deg(ray)
                hit = table_hit(origin, ray, size, o.edge_margin)
                trust = min(conf[self.shoulder], conf[self.elbow], conf[self.hand])
                confidence = max(0.0, min(1.0, trust * math.cos(math.radians(bend))))
        self._advance(t, pose)
        speed = self._ray_speed(t, ray)
        steady = speed is not None and speed <= o.steady_speed
        target = None
        if self.state != "raised" or not steady:
            self.filter.reset()  # a steady spell starts at its own raw hit
        elif pose in ("enter", "hold") and hit is not None:
            target = self.filter(t, hit)
        since = self.since if self.state == "raised" else None
        return ArmReading(self.name, self.state, pose, elevation, origin, target, confidence, since, speed)

    def _advance(self, t: float, pose: str) -> None:
        keeps = pose in ("enter", "hold")
        if self.state == "idle":
            if pose == "enter":
                self.state, self.since, self.last_kept = "candidate", t, t
        elif self.state == "candidate":
            if not keeps:
                self.state = "idle"
            else:
                self.last_kept = t
        elif keeps:
            self.last_kept = t
        elif t - self.last_kept > self.o.release:
            self.state = "idle"
        if self.state == "candidate" and t - self.since >= self.o.min_duration:
            self.state = "raised"


class PointingTracker:
    """Feed it skeleton frames in the Kinect frame, in time order."""

    def __init__(self, options: TrackingOptions, table_size: tuple[float, float]) -> None:
        self.options = options
        self.size = table_size
        self.extrinsic = Extrinsic.from_pose(options.sensor_xyz, options.sensor_rpy)
        self._arms = tuple(_Arm(a, options) for a in ARMS)

    def update(
        self, t: float, joints: Mapping[str, Sequence[float]], confidence: Mapping[str, float]
    ) -> FrameResult:
        readings = tuple(a.update(t, joints, confidence, self.extrinsic, self.size) for a in self._arms)
        best: ArmReading | None = None
        for r in readings:
            if r.target is not None and (best is None or r.confidence > best.confidence):
                best = r
        pointing = None
        if best is not None and best.target is not None and best.origin is not None:
            pointing = Pointing(best.arm, best.origin, best.target, best.confidence)
        return FrameResult(t, readings, pointing)
