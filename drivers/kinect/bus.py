"""The `bus` Kinect: skeletons from an outside sensor's host on `sensor/skeleton`.

A host with its own body-tracking SDK (a Kinect, Azure Kinect, Orbbec or RealSense) publishes
one `SensorSkeleton` per frame: the skeleton message's fields plus `frame` (the convention
its coordinates are in, one of SENSOR_FRAMES) and `t` (the sensor's clock, seconds). The
driver maps the joints onto the Kinect frame and hands them on like any driver's frames.
A malformed message, one in another frame than the deploy file names, or one whose time
goes back is rejected and counted in `stats/tracking` (`rejected`), and changes nothing.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from placemate.drivers.kinect import SENSOR_FRAMES, XYZ, BusKinectConfig, KinectFrame
from placemate.runtime.messages import Header, MessageError, Skeleton
from placemate.runtime.node import Node

SENSOR_KEY = "sensor/skeleton"


@dataclass(frozen=True)
class SensorSkeleton:
    frame: str
    t: float
    skeleton: Skeleton
    KEY: ClassVar[str] = SENSOR_KEY

    def to_wire(self) -> dict[str, Any]:
        return {"frame": self.frame, "t": self.t, **self.skeleton.to_wire()}

    @classmethod
    def from_wire(cls, m: Mapping[str, Any]) -> SensorSkeleton:
        frame = m.get("frame")
        if frame not in SENSOR_FRAMES:
            raise MessageError("frame", f"must be one of {', '.join(SENSOR_FRAMES)}; got {frame!r}")
        t = m.get("t")
        if isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t):
            raise MessageError("t", f"the sensor's time in seconds (a finite number); got {t!r}")
        return cls(frame=str(frame), t=float(t), skeleton=Skeleton.from_wire(m))


class BusKinect:
    def __init__(self, config: BusKinectConfig, node: Node, log: logging.Logger | None = None) -> None:
        self.config = config
        self.node = node
        self.frame = SENSOR_FRAMES[config.frame]
        self.log = log or logging.getLogger("placemate.kinect.bus")
        self.last_t = -math.inf
        self.received = 0

    def start(self, on_frame: Callable[[KinectFrame], None]) -> None:
        def on_message(msg: SensorSkeleton, header: Header) -> None:
            if msg.frame != self.frame.name:
                self.node.reject(SENSOR_KEY, header.src,
                                 f"frame: the deploy file expects {self.frame.name!r}, got {msg.frame!r}")
                return
            if msg.t <= self.last_t:
                self.node.reject(SENSOR_KEY, header.src, f"t: {msg.t} is not after the last frame's {self.last_t}")
                return
            self.last_t = msg.t
            self.received += 1
            sk = msg.skeleton
            joints: dict[str, XYZ] = {name: self.frame.to_kinect(p) for name, p in sk.joints.items()}
            on_frame(KinectFrame(msg.t, sk.user, joints, sk.confidence))

        self.node.subscribe(SensorSkeleton, on_message, sources=self.config.sources)
        self.log.info("waiting for skeletons on %s (%s)%s", SENSOR_KEY, self.frame.name,
                      f" from {', '.join(self.config.sources)}" if self.config.sources else "")

    def close(self) -> None:
        self.log.info("received %d skeletons from the sensor's host", self.received)
