"""Kinect drivers: where skeleton frames come from (docs/tracking.md).

Every driver delivers frames in the Kinect frame as openni_tracker publishes it (metres,
x = depth away from the sensor, y = left, z = up) with openni_tracker's joint names, whatever the
source's own convention; `frame` declares that source convention. Drivers call
`on_frame` from their own thread; the process adapter hands frames to its loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from placemate.runtime.config import DEPLOY_PATH
from placemate.runtime.messages import Action, CameraImage, Pointing, TrialControl

XYZ = tuple[float, float, float]
FILE_FORMATS = ("auto", "jsonl", "csv", "ntu", "mcap")


@dataclass(frozen=True)
class KinectFrame:
    """One skeleton: `t` in seconds on the source's clock (monotonic within a run)."""

    t: float
    user: int
    joints: Mapping[str, XYZ]
    confidence: Mapping[str, float]


@dataclass(frozen=True)
class SensorFrame:
    """A source's coordinate convention and how its axes map onto the Kinect frame:
    Kinect axis i = sign_i * source axis index_i."""

    name: str
    description: str
    axes: tuple[tuple[int, float], tuple[int, float], tuple[int, float]]

    def to_kinect(self, p: tuple[float, float, float]) -> XYZ:
        (i, a), (j, b), (k, c) = self.axes
        return (a * p[i], b * p[j], c * p[k])


OPENNI_FRAME = SensorFrame(
    "openni", "openni_tracker: metres, x away from the sensor, y left, z up",
    ((0, 1.0), (1, 1.0), (2, 1.0)),
)
KINECT_V2_CAMERA = SensorFrame(
    "kinect_v2_camera",
    "Kinect v2 camera space: metres, x to the sensor's left, y up, z away from the sensor",
    ((2, 1.0), (0, 1.0), (1, 1.0)),
)
CAMERA_OPTICAL = SensorFrame(
    "camera_optical",
    "camera optical frame (OpenCV, RealSense): metres, x right in the image, y down, z away from the lens",
    ((2, 1.0), (0, -1.0), (1, -1.0)),
)
SENSOR_FRAMES = {f.name: f for f in (OPENNI_FRAME, KINECT_V2_CAMERA, CAMERA_OPTICAL)}


class KinectDriver(Protocol):
    frame: SensorFrame

    def start(self, on_frame: Callable[[KinectFrame], None]) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class PersonDriven(Protocol):
    """A driver that acts out the simulated person: it needs the trial and the step."""

    def on_trial(self, control: TrialControl) -> None: ...

    def on_action(self, action: Action) -> None: ...


@runtime_checkable
class Counting(Protocol):
    """A driver with counts of its own for `stats/tracking` (e.g. frames dropped)."""

    def counts(self) -> dict[str, int]: ...


@runtime_checkable
class SendsImages(Protocol):
    """A driver whose drawn view goes on the bus as `camera/image` (the camera's)."""

    def send_images(self, sink: Callable[[CameraImage], None]) -> None: ...


@runtime_checkable
class ShowsPointing(Protocol):
    """A driver that draws what the tracker made of its frames (the camera's preview)."""

    def show_pointing(self, pointing: Pointing | None) -> None: ...


@dataclass(frozen=True)
class FileKinectConfig:
    """Replay a skeleton recording with its own timing."""

    path: str = field(default="", metadata=DEPLOY_PATH)
    format: str = "auto"  # by the file's extension: .jsonl/.json, .csv, .skeleton, .mcap
    speed: float = 1.0  # replay speed factor
    loop: bool = False
    body: int = 0  # NTU files: which body of each frame (0 = the first)

    def __post_init__(self) -> None:
        if not self.path:
            raise ValueError("path: the file driver needs path = \"RECORDING\"")
        if self.format not in FILE_FORMATS:
            raise ValueError(f"format: must be one of {', '.join(FILE_FORMATS)}; got {self.format!r}")
        if not self.speed > 0:
            raise ValueError(f"speed: must be > 0, got {self.speed}")
        if self.body < 0:
            raise ValueError(f"body: must be >= 0, got {self.body}")


@dataclass(frozen=True)
class SimKinectConfig:
    """The simulated person's skeleton, standing across the table."""

    rate: float = 30.0  # frames per second
    angular_noise: float = 1.5  # degrees (std) of frame-to-frame aiming jitter
    joint_noise: float = 0.005  # metres (std) of sensor noise on every joint
    stand_off: float = 0.25  # metres between the table's edge and the person's torso
    height: float = 1.75  # metres
    table_height: float = 0.75  # metres, floor to table top
    arm: str = "right"  # the pointing arm: "right", "left", or "nearest" (to the target)
    seed: int = 0
    # Simulated seconds per wall second: the person moves this much faster, and `rate`
    # frames go out per simulated second (for trials sped up with the arm's time_scale).
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"rate: must be > 0 frames per second, got {self.rate}")
        if not (math.isfinite(self.time_scale) and 0 < self.time_scale <= 100):
            raise ValueError(f"time_scale: must be within (0, 100] simulated seconds per second, got {self.time_scale}")
        if self.angular_noise < 0 or self.joint_noise < 0:
            raise ValueError("angular_noise and joint_noise: must be >= 0")
        if self.arm not in ("right", "left", "nearest"):
            raise ValueError(f"arm: must be right, left or nearest; got {self.arm!r}")
        if not 1.0 <= self.height <= 2.2:
            raise ValueError(f"height: a person is 1.0..2.2 m tall, got {self.height}")


@dataclass(frozen=True)
class BusKinectConfig:
    """Skeletons from an outside sensor's host, published on `sensor/skeleton`."""

    frame: str = "openni"  # the convention the sensor's host publishes in (SENSOR_FRAMES)
    sources: tuple[str, ...] = ()  # the publishers (header `src`) accepted; empty: any

    def __post_init__(self) -> None:
        if self.frame not in SENSOR_FRAMES:
            raise ValueError(f"frame: must be one of {', '.join(SENSOR_FRAMES)}; got {self.frame!r}")
        if not all(isinstance(s, str) and 0 < len(s) <= 64 for s in self.sources):
            raise ValueError("sources: publisher names (1..64 characters), e.g. [\"kinect-host\"]")


@dataclass(frozen=True)
class CameraKinectConfig:
    """A webcam (`device`) or a video file (`video`), body landmarks from MediaPipe Pose.

    Intrinsics in pixels at the capture resolution; fx = 0 takes a 60 degree horizontal
    field of view with the principal point at the image centre (a typical webcam)."""

    device: int = 0
    video: str = field(default="", metadata=DEPLOY_PATH)  # a video file instead of the camera
    width: int = 640  # requested capture size (a video file keeps its own)
    height: int = 480
    fps: float = 30.0  # requested camera rate
    realtime: bool = True  # a video file: play at its own rate, dropping frames the model misses
    loop: bool = False  # a video file: start again after the last frame
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    min_detection: float = 0.5  # MediaPipe's detection and tracking confidences
    min_tracking: float = 0.5
    # The operator's view: http://preview_bind:preview_port/ shows the camera image with the
    # skeleton and the pointing ray drawn (0: off).
    preview_port: int = 0
    preview_bind: str = "127.0.0.1"
    # The same view on the bus as `camera/image`, this many times a second (0: off), at most
    # `image_width` pixels wide: the face's camera view and Foxglove's /camera show it.
    image_rate: float = 0.0
    image_width: int = 640

    def __post_init__(self) -> None:
        if self.device < 0:
            raise ValueError(f"device: a camera index is >= 0, got {self.device}")
        if not (16 <= self.width <= 8192 and 16 <= self.height <= 8192):
            raise ValueError(f"width, height: must be within 16..8192 pixels, got {self.width}x{self.height}")
        if not (math.isfinite(self.fps) and 0 < self.fps <= 240):
            raise ValueError(f"fps: must be within (0, 240] frames per second, got {self.fps}")
        if self.fx < 0 or self.fy < 0 or (self.fx == 0) != (self.fy == 0):
            raise ValueError("fx, fy: focal lengths in pixels (> 0), both or neither (0: a 60 degree field of view)")
        if self.cx < 0 or self.cy < 0:
            raise ValueError("cx, cy: the principal point in pixels (>= 0; 0: the image centre)")
        if not (math.isfinite(self.image_rate) and 0 <= self.image_rate <= 30):
            raise ValueError(f"image_rate: camera/image messages a second, 0..30 (0 = none), got {self.image_rate}")
        if not 16 <= self.image_width <= 1920:
            raise ValueError(f"image_width: the widest camera/image in pixels, 16..1920, got {self.image_width}")
        if not 0 <= self.preview_port <= 65535:
            raise ValueError(f"preview_port: a TCP port (1..65535, 0 = no preview), got {self.preview_port}")
        for name in ("min_detection", "min_tracking"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: must be within 0..1, got {getattr(self, name)}")


def make_kinect(config: Any, **context: Any) -> KinectDriver:
    """The driver for a config. Context: `extrinsic` (the Kinect's pose in the table
    frame, for drivers that synthesise bodies at the table), `table` (TableConfig),
    `objects` ({name: xy}), `node` (the process's bus node), `log` (a logger)."""
    if isinstance(config, BusKinectConfig):
        from placemate.drivers.kinect.bus import BusKinect

        return BusKinect(config, node=context["node"], log=context.get("log"))
    if isinstance(config, CameraKinectConfig):
        from placemate.drivers.kinect.camera import CameraKinect

        return CameraKinect(config, extrinsic=context.get("extrinsic"), log=context.get("log"))
    if isinstance(config, FileKinectConfig):
        from placemate.drivers.kinect.file import FileKinect

        return FileKinect(config, log=context.get("log"))
    if isinstance(config, SimKinectConfig):
        from placemate.drivers.kinect.sim import SimKinect

        return SimKinect(
            config,
            extrinsic=context["extrinsic"],
            table=context["table"],
            objects=context.get("objects", {}),
            log=context.get("log"),
        )
    raise TypeError(f"no Kinect driver for {type(config).__name__}")
