"""Kinect drivers: where skeleton frames come from (DESIGN §1, tracking).

Every driver delivers frames in the Kinect frame as openni_tracker publishes it (metres,
x = depth away from the sensor, y = left, z = up) with DESIGN's joint names, whatever the
source's own convention; `frame` declares that source convention. Drivers call
`on_frame` from their own thread; the process adapter hands frames to its loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

from placemate.runtime.config import DEPLOY_PATH
from placemate.runtime.messages import Action, TrialControl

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


class KinectDriver(Protocol):
    frame: SensorFrame

    def start(self, on_frame: Callable[[KinectFrame], None]) -> None: ...

    def close(self) -> None: ...


@runtime_checkable
class PersonDriven(Protocol):
    """A driver that acts out the simulated person: it needs the trial and the step."""

    def on_trial(self, control: TrialControl) -> None: ...

    def on_action(self, action: Action) -> None: ...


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
    """The simulated person's skeleton (DESIGN §6), standing across the table."""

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


def make_kinect(config: Any, **context: Any) -> KinectDriver:
    """The driver for a config. Context: `extrinsic` (the Kinect's pose in the table
    frame, for drivers that synthesise bodies at the table), `table` (TableConfig),
    `objects` ({name: xy}), `log` (a logger)."""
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
