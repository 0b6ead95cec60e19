"""The `file` arm driver: no physics, a command log timed by the motion model.

Each command becomes one JSON line (written when it starts, flushed at once):
`{"stamp", "n", "kind", "xy", "start", "end", "duration", "time_scale"}`, where
`duration` is `motion.motion_time(...)` in simulated seconds, and a `stop` line records
what it interrupted. The motion reports done after duration / time_scale wall seconds.
The tool point moves in a straight line meanwhile; joints are not modelled (reported
empty). The gripper empties on `place` and takes a new object on `home`. While paused
the tool point holds where it is and the modelled end moves back by the time paused.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from placemate.drivers.arm import FileArmConfig
from placemate.drivers.arm.interface import Done, MotionResult, Recovered
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.drivers.arm.motion import motion_time

DOWN_QUATERNION = (1.0, 0.0, 0.0, 0.0)


@dataclass
class _Running:
    """The motion in progress; its mutable fields change only under the arm's lock."""

    kind: str
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    wall_start: float
    wall_duration: float
    result: MotionResult
    on_done: Done
    cancelled: bool = False
    paused_at: float | None = None  # monotonic time the running pause began
    paused_total: float = 0.0  # wall seconds of the pauses that ended

    def moving_time(self, now: float) -> float:
        """Wall seconds the motion has been moving (not paused) by `now`."""
        held = self.paused_total + (0.0 if self.paused_at is None else now - self.paused_at)
        return now - self.wall_start - held


class FileArm:
    def __init__(self, config: FileArmConfig, path: Path, *, geometry: ArmGeometry) -> None:
        self.side = geometry.side
        self.config = config
        self.geometry = geometry
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file: TextIO = path.open("a", encoding="utf-8")
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)  # stop, pause, resume wake the timer
        self._position = geometry.home_point
        self._holding = True
        self._running: _Running | None = None
        self._count = 0

    def _write(self, record: dict[str, Any]) -> None:
        record = {"stamp": time.time(), "n": self._count, **record}
        self._count += 1
        self._file.write(json.dumps(record) + "\n")
        self._file.flush()

    def _start(self, kind: str, xy: tuple[float, float] | None, end: tuple[float, float, float],
               duration: float, result: MotionResult, on_done: Done,
               holding_after: bool) -> None:
        with self._lock:
            start = self._current_position()
            self._write({"kind": kind, "xy": None if xy is None else list(xy), "start": list(start),
                         "end": list(end), "duration": duration, "time_scale": self.config.time_scale})
            run = _Running(kind, start, end, time.monotonic(), duration / self.config.time_scale,
                           result, on_done)
            self._running = run

        def finish() -> None:
            with self._changed:
                while not run.cancelled:
                    left = None if run.paused_at is not None else run.wall_duration - run.moving_time(
                        time.monotonic())
                    if left is not None and left <= 0:
                        break
                    self._changed.wait(left)
                stopped = run.cancelled
                if stopped:
                    self._position = self._current_position()
                    out = MotionResult(kind, False, "stopped", result.target,
                                       duration=self._progress(run) * duration)
                else:
                    self._position = end
                    self._holding = holding_after
                    out = result
                self._running = None
            on_done(out)

        threading.Thread(target=finish, name=f"file-arm-{kind}", daemon=True).start()

    def _progress(self, run: _Running) -> float:
        if run.wall_duration <= 0:
            return 1.0
        return min(1.0, run.moving_time(time.monotonic()) / run.wall_duration)

    def _current_position(self) -> tuple[float, float, float]:
        run = self._running
        if run is None:
            return self._position
        f = self._progress(run)
        a, b = run.start, run.end
        return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]))

    # --- the Arm interface ---

    def joint_names(self) -> tuple[str, ...]:
        return ()

    def joint_angles(self) -> dict[str, float]:
        return {}

    def endpoint_pose(self) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        with self._lock:
            return self._current_position(), DOWN_QUATERNION

    def holding(self) -> bool:
        return self._holding

    def gripper_position(self) -> float:
        return 0.0 if self._holding else 100.0

    def hover(self, xy: tuple[float, float], on_done: Done) -> None:
        end = self.geometry.hover_point(xy)
        duration = motion_time("hover", self._current_position(), end,
                               speed=self.config.joint_speed, geometry=self.geometry)
        self._start("hover", xy, end, duration, MotionResult("hover", True, target=xy,
                    duration=duration), on_done, self._holding)

    def place(self, xy: tuple[float, float], on_done: Done) -> None:
        if not self._holding:
            on_done(MotionResult("place", False, "not holding an object; send home first"))
            return
        end = self.geometry.hover_point(xy)
        duration = motion_time("place", self._current_position(), end,
                               speed=self.config.joint_speed, geometry=self.geometry)
        self._start("place", xy, end, duration, MotionResult("place", True, target=xy, placed=xy,
                    duration=duration), on_done, False)

    def move_to_neutral(self, on_done: Done) -> None:
        end = self.geometry.home_point
        duration = motion_time("home", self._current_position(), end,
                               speed=self.config.joint_speed, geometry=self.geometry)
        self._start("home", None, end, duration, MotionResult("home", True, duration=duration),
                    on_done, True)

    def stop(self) -> None:
        with self._lock:
            run = self._running
            here = self._current_position()
            self._write({"kind": "stop", "xy": None, "start": list(here), "end": list(here),
                         "duration": 0.0, "time_scale": self.config.time_scale,
                         "interrupted": None if run is None else run.kind})
            if run is not None:
                run.cancelled = True
                self._changed.notify_all()

    def pause(self) -> None:
        with self._changed:
            run = self._running
            if run is not None and run.paused_at is None:
                run.paused_at = time.monotonic()
                self._changed.notify_all()

    def resume(self) -> None:
        with self._changed:
            run = self._running
            if run is not None and run.paused_at is not None:
                run.paused_total += time.monotonic() - run.paused_at
                run.paused_at = None
                self._changed.notify_all()

    def fault(self) -> str | None:
        return None  # a motion model has no faults

    def recover(self, on_done: Recovered) -> None:
        on_done("nothing to recover: the file arm has no faults")

    def close(self) -> None:
        with self._changed:
            run = self._running
            if run is not None:
                run.cancelled = True
                self._changed.notify_all()
            if not self._file.closed:
                self._file.close()


def read_log(path: Path) -> list[dict[str, Any]]:
    """The records of a command log, in order."""
    lines = path.read_text(encoding="utf-8").splitlines()
    return [json.loads(line) for line in lines if line.strip()]


