"""`placemate track RECORDING [--json]`: where the arms point in a skeleton recording or a video
(a video goes through the camera driver's MediaPipe Pose, every frame)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from typing import Any

from placemate.processes.tracking.pointing import ARMS, FrameResult, PointingTracker, TrackingOptions


@dataclass
class Gesture:
    """One raised-arm span: from its first qualifying frame to its last."""

    arm: str
    start: float
    end: float
    frames: int = 0
    elevation: list[float] = field(default_factory=list)  # [min, max] of the ray, degrees
    steady: int = 0  # frames with a steady ray
    targets: list[tuple[float, float]] = field(default_factory=list)
    target_elevation: list[float] = field(default_factory=list)  # [min, max] over the target frames

    def to_json(self) -> dict[str, Any]:
        mean = None
        if self.targets:
            n = len(self.targets)
            mean = [round(sum(p[0] for p in self.targets) / n, 4), round(sum(p[1] for p in self.targets) / n, 4)]
        return {
            "arm": self.arm,
            "start": round(self.start, 3),
            "end": round(self.end, 3),
            "frames": self.frames,
            "elevation": [round(e, 1) for e in self.elevation],
            "steady": self.steady,
            "targets": len(self.targets),
            "target_elevation": [round(e, 1) for e in self.target_elevation] or None,
            "mean_target": mean,
        }

    def describe(self) -> str:
        lo, hi = self.elevation
        span = f"{self.arm} arm raised {self.start:.2f}-{self.end:.2f} s ({self.frames} frames raised)"
        if lo > 0 or hi < 0:
            a, b = sorted((abs(lo), abs(hi)))
            text = f"{span}, ray {a:.0f}..{b:.0f} deg {'above' if lo > 0 else 'below'} the horizontal"
        else:
            text = f"{span}, ray elevation {lo:.0f}..{hi:.0f} deg"
        g = self.to_json()
        if g["mean_target"] is None:
            return text + ": no table target"
        x, y = g["mean_target"]
        near, far = sorted(abs(e) for e in self.target_elevation)
        return (text + f": table target in {g['targets']} steady frames "
                f"(ray {near:.0f}..{far:.0f} deg below), mean ({x:.3f}, {y:.3f}) m")


def gestures(results: list[FrameResult], steady_speed: float = TrackingOptions.steady_speed) -> list[Gesture]:
    """The raised-arm spans of a sequence of frame results, in order of their start."""
    done: list[Gesture] = []
    open_: dict[str, Gesture | None] = {a: None for a in ARMS}
    for r in results:
        for a in r.arms:
            g = open_[a.arm]
            if a.state != "raised" or a.since is None:
                if g is not None:
                    done.append(g)
                    open_[a.arm] = None
                continue
            if g is None:
                g = open_[a.arm] = Gesture(a.arm, a.since, a.since)
            if a.pose in ("enter", "hold") and a.elevation is not None:
                g.end = r.t
                g.frames += 1
                e = a.elevation
                g.elevation = [min(g.elevation[0], e), max(g.elevation[1], e)] if g.elevation else [e, e]
                if a.speed is not None and a.speed <= steady_speed:
                    g.steady += 1
                if a.target is not None:
                    g.targets.append(a.target)
                    te = g.target_elevation
                    g.target_elevation = [min(te[0], e), max(te[1], e)] if te else [e, e]
    done.extend(g for g in open_.values() if g is not None)
    return sorted(done, key=lambda g: g.start)


def track_file(
    path: str, fmt: str, options: TrackingOptions, table_size: tuple[float, float], body: int = 0
) -> dict[str, Any]:
    from pathlib import Path

    from placemate.drivers.kinect.formats import detect_format, load, sensor_frame

    kind = detect_format(Path(path)) if fmt == "auto" else fmt
    frames = load(path, kind, body)
    tracker = PointingTracker(options, table_size)
    results = [tracker.update(f.t, f.joints, f.confidence) for f in frames]
    pointing = [
        {"t": round(r.t, 3), "arm": r.pointing.arm, "target": [round(v, 4) for v in r.pointing.target],
         "origin": [round(v, 4) for v in r.pointing.origin],
         "confidence": round(r.pointing.confidence, 3)}
        for r in results if r.pointing is not None
    ]
    return {
        "recording": path,
        "format": kind,
        "sensor_frame": sensor_frame(kind).name,
        "frames": len(frames),
        "duration": round(frames[-1].t, 3),
        "gestures": gestures(results, options.steady_speed),
        "pointing": pointing,
    }


def track_video(
    path: str, camera: Any, options: TrackingOptions, table_size: tuple[float, float], max_frames: int = 0
) -> dict[str, Any]:
    """`track_file` for a video: `camera` (a CameraKinectConfig) gives the intrinsics."""
    from dataclasses import replace

    from placemate.drivers.kinect import CAMERA_OPTICAL
    from placemate.drivers.kinect.camera import video_skeletons

    tracker = PointingTracker(options, table_size)
    results: list[FrameResult] = []
    frames = without = 0
    t = 0.0
    for t, skeleton in video_skeletons(replace(camera, video=path, realtime=False), max_frames):
        frames += 1
        if skeleton is None:
            without += 1
            continue
        results.append(tracker.update(t, *skeleton))
    pointing = [
        {"t": round(r.t, 3), "arm": r.pointing.arm, "target": [round(v, 4) for v in r.pointing.target],
         "origin": [round(v, 4) for v in r.pointing.origin], "confidence": round(r.pointing.confidence, 3)}
        for r in results if r.pointing is not None
    ]
    return {
        "recording": path,
        "format": "video",
        "sensor_frame": CAMERA_OPTICAL.name,
        "frames": frames,
        "skeletons": frames - without,
        "duration": round(t, 3),
        "gestures": gestures(results, options.steady_speed),
        "pointing": pointing,
    }


def cli(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="placemate track", description=__doc__)
    ap.add_argument("recording", help="a .jsonl, .mcap, Kinect v2 .csv or NTU .skeleton file, or a video")
    ap.add_argument("--json", action="store_true", help="print the result as one JSON object")
    ap.add_argument("--format", default="auto", choices=("auto", "jsonl", "csv", "ntu", "mcap"))
    ap.add_argument("--body", type=int, default=0, help="NTU files: which body (0 = first)")
    ap.add_argument("--deploy", default="", help="take the tracking options and table from this deploy file")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a deploy-file key (with --deploy)")
    ap.add_argument("--ray", choices=("shoulder", "elbow"), help="the ray's start joint")
    ap.add_argument("--max-frames", type=int, default=0, help="a video: stop after this many frames")
    a = ap.parse_args(argv)

    from dataclasses import replace
    from pathlib import Path

    from placemate.drivers.kinect import CameraKinectConfig
    from placemate.drivers.kinect.camera import VIDEO_SUFFIXES
    from placemate.drivers.kinect.formats import RecordingError
    from placemate.runtime.config import ConfigError, TableConfig, load_deploy

    options, table = TrackingOptions(), TableConfig()
    camera = CameraKinectConfig()
    try:
        if a.deploy:
            deploy = load_deploy(a.deploy, a.set)
            table = deploy.table
            for p in deploy.processes.values():
                if isinstance(p.options, TrackingOptions):
                    options = p.options
                if isinstance(p.driver_config, CameraKinectConfig):
                    camera = p.driver_config
        if a.ray:
            options = replace(options, ray=a.ray)
        if Path(a.recording).suffix.lower() in VIDEO_SUFFIXES:
            out = track_video(a.recording, camera, options, table.size, a.max_frames)
        else:
            out = track_file(a.recording, a.format, options, table.size, a.body)
    except (RecordingError, ConfigError) as e:
        print(f"placemate track: {e}", file=sys.stderr)
        return 2
    spans: list[Gesture] = out["gestures"]
    if a.json:
        print(json.dumps({**out, "gestures": [g.to_json() for g in spans]}))
        return 0
    print(f"{out['recording']}: {out['frames']} frames over {out['duration']:.2f} s "
          f"({out['format']}, {out['sensor_frame']} frame)")
    if "skeletons" in out:
        print(f"a skeleton in {out['skeletons']} of {out['frames']} frames")
    if not spans:
        print("no arm is raised to point in this recording")
    for g in spans:
        print("  " + g.describe())
    return 0
