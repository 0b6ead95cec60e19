"""`placemate bench tracking`: frames per second of the tracker on one core, and the latency
from a skeleton frame arriving at the process to its pointing message being published.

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


def bench() -> dict[str, Any]:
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
