"""The `sim` Kinect: the simulated person's skeleton at the table.

The person stands across the table from the robot, facing it (facing -x in the table frame,
so the person's right is +y). At rest both arms hang with the forearms a little forward.
In each step of a trial the person may point (`SimulatedPerson.pointing(step)`): the arm
on the chosen side rises, straight, with its shoulder->hand ray through the target plus a
frame-to-frame angular jitter, and the upper body leans toward targets close to the
person (nobody points at their own feet with a hanging arm). When the aim changes while
the arm is up, the hand swings from the old aim to the new one (the ray sweeps across the
table, as a person re-aims without dropping the arm); the arm returns to rest only when
the person stops pointing (or must switch arms). Joints get sensor noise and are
delivered in the Kinect frame through the inverse of the configured extrinsic.

The step in force follows the trial (`drivers.sim.follower`): step 0 from the trial's
start, step k + 1 after the action of step k; a place or a stop ends the trial and the
person rests.

`time_scale` runs the person faster than real time: `rate` frames per simulated second,
frames stamped in simulated seconds, so the tracker's timing rules see a normal person.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from placemate.drivers.kinect import OPENNI_FRAME, KinectFrame, SimKinectConfig
from placemate.drivers.sim.follower import Cue, TrialFollower
from placemate.drivers.sim.person import SimulatedPerson
from placemate.runtime.config import TableConfig
from placemate.runtime.geometry import Extrinsic, Vec3, elevation_deg, norm, sub
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, TrialControl

RAISE_TIME = 0.4  # seconds from rest to a full point, and back
REAIM_TIME = 0.3  # seconds to swing a raised arm from one aim to the next
MIN_LIFT = -45.0  # degrees: the person leans until the pointing arm is at least this far up
MAX_LEAN = 35.0  # degrees
REST_FOREARM = 15.0  # degrees forward of hanging


@dataclass(frozen=True)
class Body:
    """Joint heights and lengths scaled from the standing height (anthropometric ratios)."""

    height: float
    table_height: float

    def z(self, fraction: float) -> float:
        """Height above the table top of a point at `fraction` of the standing height."""
        return fraction * self.height - self.table_height

    @property
    def scale(self) -> float:
        return self.height / 1.75

    @property
    def upper_arm(self) -> float:
        return 0.30 * self.scale

    @property
    def forearm(self) -> float:  # elbow to the palm, where the tracker's hand joint sits
        return 0.30 * self.scale


def _add(a: Sequence[float], b: Sequence[float], k: float = 1.0) -> Vec3:
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2])


def _unit(v: Sequence[float]) -> Vec3:
    n = norm(v)
    return (v[0] / n, v[1] / n, v[2] / n)


def _lean(p: Vec3, hip: Vec3, lean_deg: float) -> Vec3:
    """Rotate an upper-body point about the hip axis (parallel to y), toward -x."""
    c, s = math.cos(math.radians(lean_deg)), math.sin(math.radians(lean_deg))
    dx, dz = p[0] - hip[0], p[2] - hip[2]
    return (hip[0] + dx * c - dz * s, p[1], hip[2] + dx * s + dz * c)


def rest_pose(body: Body, at: tuple[float, float], lean_deg: float = 0.0) -> dict[str, Vec3]:
    """Standing at `at` (table frame xy), facing -x, arms hanging, optionally leaning."""
    x, y = at
    k = body.scale
    hip = (x, y, body.z(0.52))
    trunk = {
        "head": (x, y, body.z(0.935)),
        "neck": (x, y, body.z(0.82)),
        "torso": (x, y, body.z(0.66)),
        "left_shoulder": (x, y - 0.19 * k, body.z(0.815)),
        "right_shoulder": (x, y + 0.19 * k, body.z(0.815)),
    }
    joints = {name: _lean(p, hip, lean_deg) for name, p in trunk.items()}
    bend = math.radians(REST_FOREARM)
    for side, sign in (("left", -1.0), ("right", 1.0)):
        s = joints[f"{side}_shoulder"]
        elbow = (s[0], s[1] + sign * 0.02 * k, s[2] - body.upper_arm)
        joints[f"{side}_elbow"] = elbow
        joints[f"{side}_hand"] = _add(elbow, (-math.sin(bend), 0.0, -math.cos(bend)), body.forearm)
    for side, sign in (("left", -1.0), ("right", 1.0)):
        joints[f"{side}_hip"] = (x, y + sign * 0.09 * k, body.z(0.52))
        joints[f"{side}_knee"] = (x, y + sign * 0.09 * k, body.z(0.285))
        joints[f"{side}_foot"] = (x - 0.05 * k, y + sign * 0.09 * k, body.z(0.04))
    return joints


def lean_for(body: Body, at: tuple[float, float], arm: str, target: tuple[float, float]) -> float:
    """How far the person leans to point at `target` with the arm at least MIN_LIFT up."""
    s = rest_pose(body, at)[f"{arm}_shoulder"]
    needed = MIN_LIFT - elevation_deg(sub((target[0], target[1], 0.0), s))
    return max(0.0, min(MAX_LEAN, needed))


def pointing_pose(
    body: Body,
    at: tuple[float, float],
    arm: str,
    target: tuple[float, float],
    jitter: tuple[float, float] = (0.0, 0.0),
) -> dict[str, Vec3]:
    """The person pointing at `target` with a straight arm; `jitter` (radians, two
    perpendicular components) turns the ray off the target."""
    joints = rest_pose(body, at, lean_for(body, at, arm, target))
    s = joints[f"{arm}_shoulder"]
    d = _unit(sub((target[0], target[1], 0.0), s))
    side = _unit((d[1], -d[0], 0.0)) if abs(d[2]) < 0.999 else (0.0, 1.0, 0.0)
    up = (
        side[1] * d[2] - side[2] * d[1],
        side[2] * d[0] - side[0] * d[2],
        side[0] * d[1] - side[1] * d[0],
    )
    d = _unit(_add(_add(d, side, jitter[0]), up, jitter[1]))
    joints[f"{arm}_elbow"] = _add(s, d, body.upper_arm)
    joints[f"{arm}_hand"] = _add(s, d, body.upper_arm + body.forearm)
    return joints


def smooth(w: float) -> float:
    """0..1 -> 0..1 with zero speed at both ends: an arm speeds up and slows down."""
    return w * w * (3.0 - 2.0 * w)


def blend(a: Mapping[str, Vec3], b: Mapping[str, Vec3], w: float) -> dict[str, Vec3]:
    return {k: _add(a[k], sub(b[k], a[k]), w) for k in a}


class SimKinect:
    frame = OPENNI_FRAME

    def __init__(
        self,
        config: SimKinectConfig,
        extrinsic: Extrinsic,
        table: TableConfig,
        objects: Mapping[str, Sequence[float]],
        log: logging.Logger | None = None,
    ) -> None:
        self.config = config
        self.extrinsic = extrinsic
        self.table = table
        self.objects = dict(objects)
        self.log = log or logging.getLogger("placemate.kinect.sim")
        self.body = Body(config.height, config.table_height)
        self.at = (table.size[0] + config.stand_off, table.size[1] / 2.0)
        self._rng = np.random.default_rng(config.seed)
        self._lock = threading.Lock()
        self._follower = TrialFollower(Grid(table.size, table.grid), self.objects, self, self.log)
        self._wanted: tuple[float, float] | None = None  # what the person points at now
        self._aim: tuple[float, float] | None = None  # what the arm is raised (or swinging) toward
        self._swing_from: tuple[float, float] | None = None  # a re-aim's start (None: not re-aiming)
        self._swing = 0.0  # a re-aim's progress, 0 .. 1
        self._raised = 0.0  # 0 = rest .. 1 = pointing
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- what the process adapter feeds in (on the node's loop thread) ---

    def on_trial(self, control: TrialControl) -> None:
        with self._lock:
            self._follower.on_trial(control)

    def on_action(self, action: Action) -> None:
        with self._lock:
            self._follower.on_action(action)

    # --- the person, rendered (called by the follower, under the lock) ---

    def person_step(self, person: SimulatedPerson, cue: Cue) -> None:
        self._wanted = person.pointing(cue.step)

    def person_gone(self) -> None:
        self._wanted = None

    @property
    def wanted(self) -> tuple[float, float] | None:
        """What the person points at now (None: at rest)."""
        with self._lock:
            return self._wanted

    def point_at(self, target: tuple[float, float] | None) -> None:
        """Point at a table point (or rest) outside any trial."""
        with self._lock:
            self._wanted = target

    # --- the frame source ---

    def arm_for(self, target: tuple[float, float]) -> str:
        if self.config.arm != "nearest":
            return self.config.arm
        return "right" if target[1] >= self.at[1] else "left"

    def aimed_point(self) -> tuple[float, float] | None:
        """Where the arm's ray points now without the jitter (None: no aim)."""
        if self._aim is None or self._swing_from is None:
            return self._aim
        w = smooth(self._swing)
        (x0, y0), (x1, y1) = self._swing_from, self._aim
        return (x0 + w * (x1 - x0), y0 + w * (y1 - y0))

    def _advance(self, wanted: tuple[float, float] | None, dt: float) -> None:
        if wanted != self._aim:
            if self._aim is None or self._raised == 0.0:
                self._aim, self._swing_from = wanted, None
            elif wanted is not None and self.arm_for(wanted) == self.arm_for(self._aim):
                self._swing_from, self._swing, self._aim = self.aimed_point(), 0.0, wanted
        if self._swing_from is not None:
            self._swing = min(1.0, self._swing + dt / REAIM_TIME)
            if self._swing == 1.0:
                self._swing_from = None
        if wanted is not None and wanted == self._aim:
            self._raised = min(1.0, self._raised + dt / RAISE_TIME)
        else:  # resting, or switching arms: down first
            self._raised = max(0.0, self._raised - dt / RAISE_TIME)
            if self._raised == 0.0:
                self._aim, self._swing_from = wanted, None

    def pose(self, dt: float) -> dict[str, Vec3]:
        """Advance the arm by `dt` simulated seconds and return the body in the table frame."""
        with self._lock:
            wanted = self._wanted
        self._advance(wanted, dt)
        rest = rest_pose(self.body, self.at)
        point = self.aimed_point()
        if self._aim is None or point is None or self._raised == 0.0:
            return rest
        sigma = math.radians(self.config.angular_noise)
        jitter = (float(self._rng.normal(0.0, sigma)), float(self._rng.normal(0.0, sigma)))
        aim = pointing_pose(self.body, self.at, self.arm_for(self._aim), point, jitter)
        return aim if self._raised == 1.0 else blend(rest, aim, smooth(self._raised))

    def frame_at(self, t: float, dt: float) -> KinectFrame:
        joints = {}
        noise = self._rng.normal(0.0, self.config.joint_noise, (len(self.body_names), 3))
        for (name, p), n in zip(self.pose(dt).items(), noise, strict=True):
            k = self.extrinsic.to_kinect(p)
            joints[name] = (k[0] + float(n[0]), k[1] + float(n[1]), k[2] + float(n[2]))
        return KinectFrame(t, 1, joints, {name: 1.0 for name in joints})

    body_names = tuple(rest_pose(Body(1.75, 0.75), (0.0, 0.0)))

    def start(self, on_frame: Callable[[KinectFrame], None]) -> None:
        self._thread = threading.Thread(target=self._run, args=(on_frame,), name="kinect-sim", daemon=True)
        self._thread.start()

    def _run(self, on_frame: Callable[[KinectFrame], None]) -> None:
        scale = self.config.time_scale
        period = 1.0 / (self.config.rate * scale)  # wall seconds between frames
        due = time.monotonic()
        start = last = due
        while not self._stop.is_set():
            now = time.monotonic()
            if now < due:
                self._stop.wait(due - now)
                continue
            # Stamped and advanced in simulated seconds.
            on_frame(self.frame_at(start + (now - start) * scale, (now - last) * scale))
            last = now
            due = max(due + period, now - period)  # catch up at most one frame after a stall

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
