"""The tracking process: skeleton frames from a Kinect driver in; `kinect/skeleton` for every
frame and `gesture/pointing` while an arm points at the table out (docs/tracking.md); with the
camera driver's `image_rate`, `camera/image` too: its view with the skeleton and ray drawn.

`stats/tracking` adds `frames` and `pointings` published, and `backlog` / `max_backlog`:
frames the driver has handed over that the loop has not yet handled (now / at most)."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

from placemate.drivers.kinect import BusKinectConfig, CameraKinectConfig, FileKinectConfig, SimKinectConfig
from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
from placemate.runtime.messages import MAX_COORD, Action, CameraImage, Pointing, Skeleton, TrialControl
from placemate.runtime.node import Node
from placemate.runtime.process import Context, ProcessSpec, Stop


def wire_skeleton(
    user: int, joints: Mapping[str, tuple[float, float, float]], confidence: Mapping[str, float]
) -> Skeleton:
    """The frame as the wire carries it: joints with a non-finite or absurd coordinate are
    left out (the wire contract rejects them), with their confidences."""
    kept = {
        name: p for name, p in joints.items()
        if all(math.isfinite(v) and abs(v) <= MAX_COORD for v in p)
    }
    conf = {
        name: min(1.0, max(0.0, c)) for name, c in confidence.items()
        if name in kept and math.isfinite(c)
    }
    return Skeleton(user=user, joints=kept, confidence=conf)


class TrackingLoop:
    """Per frame, on the node's loop: track, publish any pointing, publish the skeleton."""

    def __init__(self, node: Node, tracker: PointingTracker) -> None:
        self.node = node
        self.tracker = tracker
        self.frames = 0
        self.pointings = 0
        self.pointed_at = 0.0  # perf_counter() just after the last pointing went out

    def handle(
        self, t: float, user: int, joints: Mapping[str, tuple[float, float, float]],
        confidence: Mapping[str, float],
    ) -> Pointing | None:
        """The frame's pointing, if any, after publishing it and the skeleton."""
        result = self.tracker.update(t, joints, confidence)
        self.frames += 1
        if result.pointing is not None:  # first: the planner waits for it, viewers do not
            self.node.publish(result.pointing)
            self.pointed_at = time.perf_counter()
            self.pointings += 1
        self.node.publish(wire_skeleton(user, joints, confidence))
        return result.pointing


def start(ctx: Context) -> Stop | None:
    from placemate.drivers.kinect import Counting, KinectFrame, PersonDriven, SendsImages, ShowsPointing, make_kinect

    tracker = PointingTracker(ctx.options, ctx.deploy.table.size)
    loop = TrackingLoop(ctx.node, tracker)
    objects = {o.name: o.xy for o in ctx.deploy.scene.objects}
    driver: Any = make_kinect(
        ctx.driver, extrinsic=tracker.extrinsic, table=ctx.deploy.table, objects=objects, node=ctx.node,
        log=ctx.log,
    )
    if isinstance(driver, PersonDriven):
        ctx.node.subscribe(TrialControl, lambda msg, _h: driver.on_trial(msg))
        ctx.node.subscribe(Action, lambda msg, _h: driver.on_action(msg),
                           sources=ctx.options.action_sources)

    handed = 0  # frames the driver handed over; minus those handled: how far the loop is behind
    max_backlog = 0

    def handle(f: KinectFrame) -> None:
        nonlocal max_backlog
        pointing = loop.handle(f.t, f.user, f.joints, f.confidence)
        if isinstance(driver, ShowsPointing):
            driver.show_pointing(pointing)
        max_backlog = max(max_backlog, handed - loop.frames)

    def on_frame(f: KinectFrame) -> None:  # on the driver's thread
        nonlocal handed
        handed += 1
        ctx.node.post(lambda: handle(f))

    def stats() -> dict[str, Any]:
        out = {"frames": loop.frames, "pointings": loop.pointings,
               "backlog": handed - loop.frames, "max_backlog": max_backlog}
        if isinstance(driver, Counting):  # e.g. the camera's frames dropped while the model ran
            out.update(driver.counts())
        return out

    ctx.node.serve_stats(stats)
    def publish_image(image: CameraImage) -> None:  # on the driver's thread: publish from the loop
        def publish() -> None:
            ctx.node.publish(image)

        ctx.node.post(publish)

    if isinstance(driver, SendsImages):
        driver.send_images(publish_image)

    ctx.log.info("source frame: %s; ray from the %s", driver.frame.description, tracker.options.ray)
    driver.start(on_frame)

    def stop() -> None:
        driver.close()
        ctx.log.info("tracked %d frames, %d with a pointing", loop.frames, loop.pointings)

    return stop


SPEC = ProcessSpec(
    options=TrackingOptions,
    drivers={"sim": SimKinectConfig, "file": FileKinectConfig, "bus": BusKinectConfig,
             "camera": CameraKinectConfig},
    start=start,
)
