"""Placemate messages as Foxglove channels: what a recording and the live view show.

Pure conversion, no bus: `FoxgloveView.convert(topic, payload)` turns one placemate
message (its msgpack payload, as on the bus) into the Foxglove messages it changes,
each an `Out(topic, message)` where `message` is one of the `foxglove-sdk`'s schema
classes (written as protobuf) or a plain dict (written as JSON). The channels:

- `/belief` `foxglove.Grid` over the table (frame `table`), field `probability`;
- `/scene` `foxglove.SceneUpdate`: entities `table`, `object/<name>`, `held`,
  `skeleton` (frame `kinect`), `pointing` (the ray and where it meets the table), `cell`
  (the hovered or placed cell);
- `/tf` `foxglove.FrameTransform`: `table` -> `kinect`, `table` -> `robot_base`;
- `/arm/joints` `foxglove.JointStates`, `/arm/ee` `foxglove.PoseInFrame`;
- `/face` `foxglove.CompressedImage` (JPEG), when a face drawer is given;
- `/camera` `foxglove.CompressedImage`: the tracking camera's view (`camera/image`, JPEG,
  the skeleton and the pointing ray drawn), passed through as it is;
- `/log` `foxglove.Log`: utterances, expressions, actions, trial controls and events as
  sentences; `/json/<key>` the same messages (and the belief's figures without its cells)
  as JSON.

Needs the `foxglove` extra (`pip install placemate[foxglove]`); the SDK's schema classes
encode protobuf natively, without the `protobuf` package.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove import messages as fm

from placemate.runtime.messages import (
    BY_KEY,
    Action,
    ArmState,
    Belief,
    CameraImage,
    Expression,
    Header,
    MessageError,
    Pointing,
    Scene,
    Skeleton,
    TrialControl,
    TrialEvent,
    Utterance,
    decode,
    to_plain,
)

BELIEF_TOPIC = "/belief"
SCENE_TOPIC = "/scene"
TF_TOPIC = "/tf"
JOINTS_TOPIC = "/arm/joints"
EE_TOPIC = "/arm/ee"
FACE_TOPIC = "/face"
CAMERA_TOPIC = "/camera"
LOG_TOPIC = "/log"
JSON_PREFIX = "/json/"

TABLE_FRAME = "table"
KINECT_FRAME = "kinect"
BASE_FRAME = "robot_base"

# A skeleton or a pointing ray vanishes from the 3-D view this long after its last frame.
TRACK_LIFETIME_S = 0.5
OBJECT_HEIGHT = 0.06
HELD_SIZE = 0.08
BONES = (
    ("head", "neck"), ("neck", "torso"),
    ("neck", "left_shoulder"), ("left_shoulder", "left_elbow"), ("left_elbow", "left_hand"),
    ("neck", "right_shoulder"), ("right_shoulder", "right_elbow"), ("right_elbow", "right_hand"),
    ("torso", "left_hip"), ("left_hip", "left_knee"), ("left_knee", "left_foot"),
    ("torso", "right_hip"), ("right_hip", "right_knee"), ("right_knee", "right_foot"),
)
JSON_KEYS = ("planner/belief", "planner/action", "speech/utterance", "language/expression",
             "trial/control", "trial/event", "arm/state")

# Every protobuf channel and its schema class, so a live server can advertise them all at once.
SCHEMAS: dict[str, Any] = {BELIEF_TOPIC: fm.Grid, SCENE_TOPIC: fm.SceneUpdate, TF_TOPIC: fm.FrameTransform,
                           JOINTS_TOPIC: fm.JointStates, EE_TOPIC: fm.PoseInFrame, FACE_TOPIC: fm.CompressedImage,
                           CAMERA_TOPIC: fm.CompressedImage, LOG_TOPIC: fm.Log}

# Drawn once per face: (emotion, confusion degree) -> JPEG bytes.
FaceDrawer = Callable[[str, int], bytes]
FoxgloveMessage = Any  # one of foxglove.messages' classes: it has encode() and get_schema()


@dataclass(frozen=True)
class Out:
    topic: str
    message: FoxgloveMessage | dict[str, Any]


@dataclass(frozen=True)
class Frames:
    """The frames besides the table's: the Kinect's pose (xyz, roll-pitch-yaw in radians)
    and the robot base's origin, both in the table frame."""

    kinect_xyz: tuple[float, float, float]
    kinect_rpy: tuple[float, float, float]
    base_xyz: tuple[float, float, float]


def frames_of(processes: Mapping[str, Any], default: Frames) -> Frames:
    """The frames a deploy file's processes use (the tracking process's sensor pose, the
    arm's base); `default` for a process the deploy file does not run."""
    tracking = getattr(processes.get("tracking"), "options", None)
    arm = getattr(processes.get("arm"), "options", None)
    return Frames(
        kinect_xyz=tuple(getattr(tracking, "sensor_xyz", default.kinect_xyz)),
        kinect_rpy=tuple(getattr(tracking, "sensor_rpy", default.kinect_rpy)),
        base_xyz=tuple(getattr(arm, "base", default.base_xyz)),
    )


def quaternion_rpy(roll: float, pitch: float, yaw: float) -> fm.Quaternion:
    """The rotation Rz(yaw) Ry(pitch) Rx(roll) as a unit quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return fm.Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                         z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)


def _stamp(seconds: float) -> fm.Timestamp:
    return fm.Timestamp.from_epoch_secs(seconds)


def _pose(x: float, y: float, z: float) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=fm.Quaternion(w=1.0))


def _color(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def _lifetime(seconds: float) -> fm.Duration:
    return fm.Duration(sec=int(seconds), nsec=int((seconds % 1) * 1e9))


def _text(x: float, y: float, z: float, text: str) -> fm.TextPrimitive:
    return fm.TextPrimitive(pose=_pose(x, y, z), billboard=True, font_size=14.0, scale_invariant=True,
                            color=_color(1, 1, 1), text=text)


def belief_grid(belief: Belief, size: tuple[float, float], stamp: float) -> fm.Grid:
    """The belief on the table: a Grid's data runs along its x (the table's x) fastest,
    the belief's cells along y fastest, so the cells are transposed."""
    gx, gy = belief.shape
    cells = np.frombuffer(belief.probs, dtype="<f4").reshape(gx, gy).T
    return fm.Grid(
        timestamp=_stamp(stamp), frame_id=TABLE_FRAME, pose=_pose(0.0, 0.0, 0.002), column_count=gx,
        cell_size=fm.Vector2(x=size[0] / gx, y=size[1] / gy), row_stride=4 * gx, cell_stride=4,
        fields=[fm.PackedElementField(name="probability", offset=0, type=fm.PackedElementFieldNumericType.Float32)],
        data=np.ascontiguousarray(cells).tobytes(),
    )


def sentence(msg: Any) -> str | None:
    """A log line a person reads for a message, or None for one that is not logged."""
    if isinstance(msg, Utterance):
        return f'heard "{msg.text}" (confidence {msg.confidence:.2f})'
    if isinstance(msg, Expression):
        refs = "; ".join(f"{r.dir} of {r.ref}" for r in msg.refs) or "no place"
        affirm = {True: ", yes", False: ", no", None: ""}[msg.affirm]
        return f'understood "{msg.text}": {refs}{affirm}'
    if isinstance(msg, Action):
        where = f" cell {list(msg.cell)} at ({msg.xy[0]:.2f}, {msg.xy[1]:.2f})" if msg.cell and msg.xy else ""
        ask = f': "{msg.question}"' if msg.question else ""
        return f"trial {msg.trial} step {msg.step}: {msg.kind}{where}{ask}"
    if isinstance(msg, TrialControl):
        return f"trial {msg.trial}: {msg.cmd} ({msg.config}, {msg.task})"
    if isinstance(msg, TrialEvent):
        at = f" at ({msg.xy[0]:.2f}, {msg.xy[1]:.2f})" if msg.xy else ""
        return f"trial {msg.trial} {msg.kind} at step {msg.step}{at} after {msg.duration:.1f} s"
    return None


class FoxgloveView:
    """Keeps what a message alone does not say (the table, the arm's pose, the face shown)
    and converts messages to Foxglove channels."""

    def __init__(self, scene: Scene, frames: Frames, face: FaceDrawer | None = None) -> None:
        self.scene = scene
        self.frames = frames
        self.face = face
        self._face_shown: tuple[str, int] | None = None
        self._face: Out | None = None
        self._ee: tuple[float, float, float] | None = None
        self._held: Out | None = None

    def start(self, stamp: float) -> list[Out]:
        """What a viewer needs before any message: the frames and the table."""
        return [*self.transforms(stamp), *self._scene_outs(self.scene, stamp)]

    def snapshot(self, stamp: float) -> list[Out]:
        """What a viewer connecting now has missed and no message will repeat soon: the
        frames, the table, the held object and the face last shown."""
        kept = [o for o in (self._held, self._face) if o is not None]
        return [*self.start(stamp), *kept]

    def transforms(self, stamp: float) -> list[Out]:
        f = self.frames
        t = _stamp(stamp)
        return [
            Out(TF_TOPIC, fm.FrameTransform(
                timestamp=t, parent_frame_id=TABLE_FRAME, child_frame_id=KINECT_FRAME,
                translation=fm.Vector3(x=f.kinect_xyz[0], y=f.kinect_xyz[1], z=f.kinect_xyz[2]),
                rotation=quaternion_rpy(*f.kinect_rpy))),
            Out(TF_TOPIC, fm.FrameTransform(
                timestamp=t, parent_frame_id=TABLE_FRAME, child_frame_id=BASE_FRAME,
                translation=fm.Vector3(x=f.base_xyz[0], y=f.base_xyz[1], z=f.base_xyz[2]),
                rotation=fm.Quaternion(w=1.0))),
        ]

    def convert(self, topic: str, data: bytes) -> list[Out]:
        """The Foxglove messages one placemate message on `topic` makes; none for a key
        that is not a message or a payload that receivers would reject."""
        msg_type = BY_KEY.get(topic)
        if msg_type is None:
            return []
        try:
            header, msg = decode(msg_type, data)
        except MessageError:
            return []
        return self.convert_message(topic, header, msg)

    def convert_message(self, topic: str, header: Header, msg: Any) -> list[Out]:
        stamp = header.stamp
        outs: list[Out] = []
        if isinstance(msg, Belief):
            outs.append(Out(BELIEF_TOPIC, belief_grid(msg, self.scene.size, stamp)))
            outs += self._face_outs("confusion", msg.confusion, stamp)
        elif isinstance(msg, Scene):
            self.scene = msg
            outs += self.transforms(stamp)
            outs += self._scene_outs(msg, stamp)
        elif isinstance(msg, Skeleton):
            outs.append(Out(SCENE_TOPIC, fm.SceneUpdate(entities=[self._skeleton(msg, stamp)])))
        elif isinstance(msg, Pointing):
            outs.append(Out(SCENE_TOPIC, fm.SceneUpdate(entities=[self._pointing(msg, stamp)])))
        elif isinstance(msg, CameraImage):
            outs.append(Out(CAMERA_TOPIC, fm.CompressedImage(timestamp=_stamp(stamp), frame_id="camera",
                                                             data=msg.jpeg, format="jpeg")))
        elif isinstance(msg, Action) and msg.xy is not None:
            outs.append(Out(SCENE_TOPIC, fm.SceneUpdate(entities=[self._cell(msg.kind, msg.xy, stamp)])))
        elif isinstance(msg, ArmState):
            outs += self._arm_outs(msg, stamp)
        elif isinstance(msg, TrialEvent) and msg.kind == "placed":
            outs += self._face_outs("pleased", 0, stamp)
        line = sentence(msg)
        if line is not None:
            level = fm.LogLevel.Warning if isinstance(msg, TrialEvent) and msg.kind == "aborted" else fm.LogLevel.Info
            outs.append(Out(LOG_TOPIC, fm.Log(timestamp=_stamp(stamp), level=level, message=line, name=header.src)))
        if topic in JSON_KEYS:
            plain = {**header.to_wire(), **to_plain(msg)}
            plain.pop("probs", None)  # the cells are on /belief; JSON keeps the figures to plot
            outs.append(Out(JSON_PREFIX + topic, plain))
        return outs

    def _scene_outs(self, scene: Scene, stamp: float) -> list[Out]:
        tx, ty = scene.size
        t = _stamp(stamp)
        table = fm.SceneEntity(timestamp=t, frame_id=TABLE_FRAME, id="table", cubes=[
            fm.CubePrimitive(pose=_pose(tx / 2, ty / 2, -0.01), size=fm.Vector3(x=tx, y=ty, z=0.02),
                             color=_color(0.55, 0.42, 0.3, 0.6))])
        entities = [table]
        for o in scene.objects:
            x, y = o.xy
            entities.append(fm.SceneEntity(
                timestamp=t, frame_id=TABLE_FRAME, id=f"object/{o.name}",
                metadata=[fm.KeyValuePair(key="name", value=o.name)],
                cylinders=[fm.CylinderPrimitive(pose=_pose(x, y, OBJECT_HEIGHT / 2),
                                                size=fm.Vector3(x=0.07, y=0.07, z=OBJECT_HEIGHT),
                                                bottom_scale=1.0, top_scale=1.0, color=_color(0.3, 0.6, 0.9))],
                texts=[_text(x, y, OBJECT_HEIGHT + 0.04, o.name)]))
        return [Out(SCENE_TOPIC, fm.SceneUpdate(entities=entities))]

    def _skeleton(self, msg: Skeleton, stamp: float) -> fm.SceneEntity:
        joints = msg.joints
        spheres = [fm.SpherePrimitive(pose=_pose(*p), size=fm.Vector3(x=0.06, y=0.06, z=0.06),
                                      color=_color(0.95, 0.8, 0.2)) for p in joints.values()]
        points = [fm.Point3(x=p[0], y=p[1], z=p[2]) for a, b in BONES if a in joints and b in joints
                  for p in (joints[a], joints[b])]
        lines = [fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, pose=_pose(0, 0, 0), thickness=0.02,
                                  points=points, color=_color(0.95, 0.8, 0.2))] if points else []
        return fm.SceneEntity(timestamp=_stamp(stamp), frame_id=KINECT_FRAME, id="skeleton",
                              lifetime=_lifetime(TRACK_LIFETIME_S), spheres=spheres, lines=lines,
                              metadata=[fm.KeyValuePair(key="user", value=str(msg.user))])

    def _pointing(self, msg: Pointing, stamp: float) -> fm.SceneEntity:
        ox, oy, oz = msg.origin
        x, y = msg.target
        return fm.SceneEntity(
            timestamp=_stamp(stamp), frame_id=TABLE_FRAME, id="pointing", lifetime=_lifetime(TRACK_LIFETIME_S),
            metadata=[fm.KeyValuePair(key="arm", value=msg.arm)],
            lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(0, 0, 0), thickness=0.015,
                                    points=[fm.Point3(x=ox, y=oy, z=oz), fm.Point3(x=x, y=y, z=0.0)],
                                    color=_color(1.0, 0.3, 0.2))],
            spheres=[fm.SpherePrimitive(pose=_pose(x, y, 0.0), size=fm.Vector3(x=0.05, y=0.05, z=0.01),
                                        color=_color(1.0, 0.3, 0.2))])

    def _cell(self, kind: str, xy: Sequence[float], stamp: float) -> fm.SceneEntity:
        gx, gy = self.scene.grid
        tx, ty = self.scene.size
        color = _color(0.2, 0.85, 0.3, 0.7) if kind == "place" else _color(1.0, 0.85, 0.1, 0.5)
        return fm.SceneEntity(
            timestamp=_stamp(stamp), frame_id=TABLE_FRAME, id="cell",
            metadata=[fm.KeyValuePair(key="kind", value=kind)],
            cubes=[fm.CubePrimitive(pose=_pose(xy[0], xy[1], 0.004), size=fm.Vector3(x=tx / gx, y=ty / gy, z=0.008),
                                    color=color)])

    def _arm_outs(self, msg: ArmState, stamp: float) -> list[Out]:
        t = _stamp(stamp)
        x, y, z = msg.ee
        outs = [
            Out(JOINTS_TOPIC, fm.JointStates(timestamp=t, joints=[
                fm.JointState(name=name, position=q) for name, q in msg.joints.items()])),
            Out(EE_TOPIC, fm.PoseInFrame(timestamp=t, frame_id=TABLE_FRAME, pose=_pose(x, y, z))),
        ]
        if msg.holding:
            at: tuple[float, float, float] | None = (x, y, z - HELD_SIZE / 2)
        elif msg.placed is not None:
            at = (msg.placed[0], msg.placed[1], HELD_SIZE / 2)
        else:
            at = None
        if at is not None and at != self._ee:
            self._ee = at
            self._held = Out(SCENE_TOPIC, fm.SceneUpdate(entities=[fm.SceneEntity(
                timestamp=t, frame_id=TABLE_FRAME, id="held",
                metadata=[fm.KeyValuePair(key="name", value=self.scene.held)],
                cubes=[fm.CubePrimitive(pose=_pose(*at), size=fm.Vector3(x=HELD_SIZE, y=HELD_SIZE, z=HELD_SIZE),
                                        color=_color(0.85, 0.3, 0.8))],
                texts=[_text(at[0], at[1], at[2] + HELD_SIZE, self.scene.held)])]))
            outs.append(self._held)
        return outs

    def _face_outs(self, emotion: str, degree: int, stamp: float) -> list[Out]:
        if self.face is None or self._face_shown == (emotion, degree):
            return []
        self._face_shown = (emotion, degree)
        self._face = Out(FACE_TOPIC, fm.CompressedImage(timestamp=_stamp(stamp), frame_id="face",
                                                        data=self.face(emotion, degree), format="jpeg"))
        return [self._face]
