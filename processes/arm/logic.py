"""The arm process's domain logic: command validation, safer targets, the busy/result
state machine. Pure: no bus, no driver; the main module wires it up."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from drivers.arm.clearance import cell_of, nearest_valid
from drivers.arm.interface import MotionResult
from runtime.messages import ArmCommand, ArmState

BUSY = "busy"
NOT_HOLDING = "not holding an object; send home first"


def check_xy(xy: tuple[float, float], size: tuple[float, float]) -> str | None:
    """Why xy cannot be a target on a table of `size`, or None if it can."""
    x, y = xy
    if not (math.isfinite(x) and math.isfinite(y)):
        return f"xy must be finite numbers; got [{x}, {y}]"
    tx, ty = size
    if not (0.0 <= x <= tx and 0.0 <= y <= ty):
        return (f"xy [{x:.3f}, {y:.3f}] is off the table: x must be in [0, {tx}] and "
                f"y in [0, {ty}] (table frame, metres)")
    return None


def safer_target(xy: tuple[float, float], valid: np.ndarray,
                 size: tuple[float, float]) -> tuple[float, float]:
    """xy itself if its cell is valid, else the centre of the nearest valid cell."""
    gx, gy = valid.shape
    cell = cell_of(xy, size, (gx, gy))
    near = nearest_valid(valid, cell, size)
    if near == cell:
        return xy
    return ((near[0] + 0.5) * size[0] / gx, (near[1] + 0.5) * size[1] / gy)


@dataclass(frozen=True)
class Decision:
    """What to do with a command: start a motion (kind, xy), stop the running one, or
    nothing (the command was rejected or there was nothing to do)."""

    action: Literal["start", "stop", "none"]
    kind: str = ""
    xy: tuple[float, float] | None = None


class ArmCore:
    """One motion at a time; every command leaves a result in last_id/last_ok/error."""

    def __init__(self, size: tuple[float, float], valid: np.ndarray | None) -> None:
        self.size = size
        self.valid = valid
        self.busy = False
        self.running_id: int | None = None
        self.last_id: int | None = None
        self.last_ok = True
        self.error: str | None = None
        self.target: tuple[float, float] | None = None
        self.placed: tuple[float, float] | None = None

    def _result(self, cid: int | None, ok: bool, error: str | None) -> None:
        self.last_id, self.last_ok, self.error = cid, ok, error

    def reject(self, cid: int | None, reason: str) -> Decision:
        self._result(cid, False, reason)
        return Decision("none")

    def command(self, cmd: ArmCommand, holding: bool) -> Decision:
        if cmd.kind == "stop":
            # Passed to the driver even when idle: the file driver logs every command.
            self._result(cmd.id, True, None)
            return Decision("stop")
        if self.busy:
            return self.reject(cmd.id, BUSY)
        xy = None
        if cmd.kind in ("hover", "place"):
            if cmd.xy is None:
                return self.reject(cmd.id, f"a {cmd.kind} command needs an xy")
            why = check_xy(cmd.xy, self.size)
            if why is not None:
                return self.reject(cmd.id, why)
            if cmd.kind == "place" and not holding:
                return self.reject(cmd.id, NOT_HOLDING)
            xy = cmd.xy if self.valid is None else safer_target(cmd.xy, self.valid, self.size)
        elif cmd.kind != "home":
            return self.reject(cmd.id, f"unknown kind {cmd.kind!r}; use hover, place, home or stop")
        self.busy = True
        self.running_id = cmd.id
        self._result(cmd.id, True, None)
        if xy is not None:
            self.target = xy
        return Decision("start", cmd.kind, xy)

    def done(self, result: MotionResult) -> None:
        self.busy = False
        self._result(self.running_id, result.ok, result.error)
        self.running_id = None
        if result.target is not None:
            self.target = result.target
        if result.placed is not None:
            self.placed = result.placed

    def state(self, joints: dict[str, float], ee: tuple[float, float, float],
              holding: bool) -> ArmState:
        return ArmState(joints=joints, ee=ee, holding=holding, busy=self.busy,
                         last_id=self.last_id, last_ok=self.last_ok, error=self.error,
                         target=self.target, placed=self.placed)
