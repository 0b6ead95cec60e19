"""The `file` Kinect: replays a skeleton recording with its own timing (see formats.py)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from placemate.drivers.kinect import FileKinectConfig, KinectFrame
from placemate.drivers.kinect.formats import RecordingError, detect_format, load, sensor_frame
from placemate.runtime.config import ConfigError


class FileKinect:
    def __init__(self, config: FileKinectConfig, log: logging.Logger | None = None) -> None:
        from pathlib import Path

        self.config = config
        self.log = log or logging.getLogger("placemate.kinect.file")
        try:
            fmt = detect_format(Path(config.path)) if config.format == "auto" else config.format
            self.frames = load(config.path, fmt, config.body)
        except RecordingError as e:
            raise ConfigError("path", str(e)) from None
        self.frame = sensor_frame(fmt)
        self.duration = self.frames[-1].t
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.log.info("replaying %d frames (%.2f s, %s) from %s at speed %g%s", len(self.frames),
                      self.duration, self.frame.name, config.path, config.speed,
                      ", looping" if config.loop else "")

    def start(self, on_frame: Callable[[KinectFrame], None]) -> None:
        self._thread = threading.Thread(target=self._run, args=(on_frame,), name="kinect-file", daemon=True)
        self._thread.start()

    def _run(self, on_frame: Callable[[KinectFrame], None]) -> None:
        # One loop lasts the recording plus one mean frame period, so the last frame of a
        # pass and the first of the next are as far apart as any two frames.
        period = self.duration / max(1, len(self.frames) - 1) if len(self.frames) > 1 else 1 / 30
        lap = self.duration + period
        start = time.monotonic()
        passes = 0
        while not self._stop.is_set():
            for f in self.frames:
                t = passes * lap + f.t
                wait = start + t / self.config.speed - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    return
                on_frame(KinectFrame(t, f.user, f.joints, f.confidence))
            passes += 1
            if not self.config.loop:
                self.log.info("replay finished after %d frames", len(self.frames))
                return

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
