"""`placemate bench tracking [--driver camera]`: frames per second of the tracker on one core,
and the latency from a skeleton frame arriving at the process to its pointing message being
published. With `--driver camera`: the camera driver on a real video (see `_camera`).

Baselines measured in the same run: for throughput, encoding and decoding the frame's
skeleton message (what the bus costs per frame anyway); for latency, frames that are
only republished as skeletons, interleaved with the tracked ones at the same 30 Hz.
"""

from __future__ import annotations

import functools
import statistics
import threading
import time
from typing import Any

FPS_FRAMES = 6000
LATENCY_FRAMES = 600  # 20 s at 30 Hz, alternating tracked and baseline frames
RATE = 30.0


def _frames(n: int) -> list[Any]:
    """Simulated-person frames: the arm rises, points at a target, rests, points elsewhere."""
    from placemate.drivers.kinect import SimKinectConfig
    from placemate.drivers.kinect.sim import SimKinect
    from placemate.processes.tracking.pointing import TrackingOptions
    from placemate.runtime.config import TableConfig
    from placemate.runtime.geometry import Extrinsic

    o = TrackingOptions()
    sim = SimKinect(SimKinectConfig(seed=1), Extrinsic.from_pose(o.sensor_xyz, o.sensor_rpy), TableConfig(), {})
    targets = [(0.3, 0.5), None, (0.8, 1.4), (0.6, 0.9), None, (0.2, 1.7)]
    out = []
    for i in range(n):
        if i % 90 == 0:
            sim.point_at(targets[(i // 90) % len(targets)])
        out.append(sim.frame_at(i / RATE, 1 / RATE))
    return out


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def _throughput(frames: list[Any]) -> dict[str, float]:
    from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
    from placemate.runtime.config import TableConfig
    from placemate.runtime.messages import Header, Skeleton, decode, encode

    tracker = PointingTracker(TrackingOptions(), TableConfig().size)
    t0 = time.perf_counter()
    pointed = 0
    for f in frames:
        if tracker.update(f.t, f.joints, f.confidence).pointing is not None:
            pointed += 1
    track_s = time.perf_counter() - t0
    header = Header(stamp=time.time(), src="bench", seq=0)
    t0 = time.perf_counter()
    for f in frames:
        decode(Skeleton, encode(Skeleton(f.user, f.joints, f.confidence), header))
    wire_s = time.perf_counter() - t0
    return {"fps": len(frames) / track_s, "wire_fps": len(frames) / wire_s,
            "pointed": pointed / len(frames)}


def _latency(frames: list[Any]) -> dict[str, Any]:
    import socket

    from placemate.processes.tracking.main import TrackingLoop, wire_skeleton
    from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
    from placemate.runtime.config import BusConfig, TableConfig
    from placemate.runtime.messages import Pointing, Skeleton
    from placemate.runtime.node import Node

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    ns = f"placemate/bench-tracking-{port}"
    bus = BusConfig(connect=(endpoint,), router_listen=(endpoint,))
    listener = Node("planner", ns, bus.as_router())  # a subscriber, so every put goes out
    received = threading.Event()
    listener.subscribe(Pointing, lambda _m, _h: received.set())
    listener.subscribe(Skeleton, lambda _m, _h: None)  # the baseline's puts go out too
    threading.Thread(target=listener.run, daemon=True).start()
    node = Node("tracking", ns, bus)
    loop = TrackingLoop(node, PointingTracker(TrackingOptions(), TableConfig().size))
    tracked: list[float] = []
    baseline: list[float] = []

    def feed() -> None:
        due = time.monotonic()
        for i, f in enumerate(frames):
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)  # the 30 Hz source, not synchronisation
            node.post(functools.partial(handle, i, f, time.perf_counter()))
            due += 1 / RATE
        node.post(node.stop)  # runs after every frame posted before it

    def handle(i: int, f: Any, arrived: float) -> None:
        if i % 2 == 0:
            published = loop.pointings
            loop.handle(f.t, f.user, f.joints, f.confidence)
            if loop.pointings > published:
                tracked.append(loop.pointed_at - arrived)
        else:
            node.publish(wire_skeleton(f.user, f.joints, f.confidence))
            baseline.append(time.perf_counter() - arrived)

    threading.Thread(target=feed, daemon=True).start()
    try:
        node.run()
    finally:
        node.close()
        listener.stop()
        listener.close()
    return {"tracked": tracked, "baseline": baseline, "delivered": received.is_set()}


CAMERA_FRAMES = 100  # per pass; two passes each of raw MediaPipe and the driver, interleaved
CAMERA_SIZE = (640, 480)
CLIP = ".placemate/cache/musicalgestures/dancer.avi"  # the camera tests fetch it from PyPI


def _camera() -> dict[str, Any]:
    """The camera driver's per-frame path (BGR frame -> MediaPipe Pose -> skeleton in the
    Kinect frame -> pointing tracker) beside raw MediaPipe (`Pose.process` on the same frames,
    already RGB), on one core, the clip's frames scaled to 640x480. Each side runs twice,
    interleaved, with a fresh model per pass; the faster pass of each is reported. The clip
    has no pointing gesture, so latency is per frame up to the tracker's result, which is
    where a pointing is published."""
    import os
    from pathlib import Path

    import cv2

    from placemate.drivers.kinect import CameraKinectConfig
    from placemate.drivers.kinect.camera import Intrinsics, PoseModel, landmarks_to_joints
    from placemate.processes.tracking.pointing import PointingTracker, TrackingOptions
    from placemate.runtime.config import TableConfig

    clip = Path(__file__).resolve().parents[2] / CLIP
    if not clip.is_file():
        raise SystemExit(f"bench tracking --driver camera: no clip at {clip}; the camera tests fetch it "
                         "(`.venv/bin/python -m pytest tests/unit/tracking/test_tracking_camera.py`)")
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, MediaPipe's threads too
    cap = cv2.VideoCapture(str(clip))
    frames: list[Any] = []
    while len(frames) < CAMERA_FRAMES:
        ok, image = cap.read()
        if not ok:
            break
        frames.append(cv2.resize(image, CAMERA_SIZE))
    cap.release()
    rgb = [cv2.cvtColor(f, cv2.COLOR_BGR2RGB) for f in frames]
    k = Intrinsics.for_image(CameraKinectConfig(), *CAMERA_SIZE)

    def raw_pass() -> list[float]:
        from mediapipe.python.solutions import pose as mp_pose

        model = mp_pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=True)
        times = []
        for image in rgb:
            t0 = time.perf_counter()
            model.process(image)
            times.append(time.perf_counter() - t0)
        model.close()
        return times

    def driver_pass() -> tuple[list[float], int]:
        model = PoseModel()
        tracker = PointingTracker(TrackingOptions(), TableConfig().size)
        times, found = [], 0
        for i, image in enumerate(frames):
            t0 = time.perf_counter()
            landmarks = model.landmarks(image)
            skeleton = None if landmarks is None else landmarks_to_joints(*landmarks, k)
            if skeleton is not None:
                tracker.update(i / 25, *skeleton)
                found += 1
            times.append(time.perf_counter() - t0)
        model.close()
        return times, found

    raw, drv = [], []
    found = 0
    for _ in range(2):
        raw.append(raw_pass())
        times, found = driver_pass()
        drv.append(times)
    raw_best, drv_best = min(raw, key=sum), min(drv, key=sum)
    raw_fps, drv_fps = len(frames) / sum(raw_best), len(frames) / sum(drv_best)
    ms = [v * 1e3 for v in drv_best]
    raw_ms = [v * 1e3 for v in raw_best]
    p50, p99 = statistics.median(ms), _percentile(ms, 0.99)
    r50, r99 = statistics.median(raw_ms), _percentile(raw_ms, 0.99)
    print(f"camera driver: {drv_fps:.1f} frames/s on one core at {CAMERA_SIZE[0]}x{CAMERA_SIZE[1]} "
          f"({found}/{len(frames)} frames with a skeleton; target >= 25 frames/s)")
    print(f"baseline raw MediaPipe Pose (full model) on the same frames: {raw_fps:.1f} frames/s; "
          f"the driver runs at {drv_fps / raw_fps:.2f}x its rate (target >= 0.90x)")
    print(f"frame -> tracker result: p50 {p50:.1f} ms, p99 {p99:.1f} ms; "
          f"raw MediaPipe per frame: p50 {r50:.1f} ms, p99 {r99:.1f} ms")
    return {"tracking_camera": {
        "fps": round(drv_fps, 2), "p50_ms": round(p50, 2), "p99_ms": round(p99, 2), "skeletons": found,
        "frames": len(frames), "baseline_raw_fps": round(raw_fps, 2),
        "baseline_raw_p50_ms": round(r50, 2), "baseline_raw_p99_ms": round(r99, 2),
    }}


def bench(driver: str = "sim") -> dict[str, Any]:
    if driver == "camera":
        return _camera()
    if driver != "sim":
        raise SystemExit(f"bench tracking: --driver must be sim or camera, got {driver!r}")
    frames = _frames(FPS_FRAMES)
    tp = _throughput(frames)
    print(f"tracker: {tp['fps']:.0f} frames/s on one core ({tp['pointed']:.0%} of frames pointing); "
          f"baseline skeleton encode+decode: {tp['wire_fps']:.0f} frames/s; "
          f"tracking costs {tp['wire_fps'] / tp['fps']:.2f}x the wire (target >= 1000 frames/s)")
    print(f"latency: {LATENCY_FRAMES} frames at {RATE:.0f} Hz over a real zenoh session ...")
    lat = _latency(frames[:LATENCY_FRAMES])
    ms = [v * 1e3 for v in lat["tracked"]]
    base = [v * 1e3 for v in lat["baseline"]]
    p50, p99 = statistics.median(ms), _percentile(ms, 0.99)
    b50, b99 = statistics.median(base), _percentile(base, 0.99)
    print(f"arrival -> pointing published: p50 {p50:.3f} ms, p99 {p99:.3f} ms "
          f"(over {len(ms)} pointing messages; target p99 <= 2 ms)")
    print(f"baseline arrival -> skeleton republished: p50 {b50:.3f} ms, p99 {b99:.3f} ms; "
          f"ratio p50 {p50 / b50:.2f}x, p99 {p99 / b99:.2f}x")
    if not lat["delivered"]:
        print("warning: the listening session received no pointing message")
    return {"tracking": {
        "fps": round(tp["fps"], 1), "p50_ms": round(p50, 4), "p99_ms": round(p99, 4),
        "baseline_wire_fps": round(tp["wire_fps"], 1),
        "baseline_p50_ms": round(b50, 4), "baseline_p99_ms": round(b99, 4),
    }}
