"""The arm process's domain logic: command validation, safer targets, the busy/result
state machine, and the record of completed commands that makes a repeated command id a
no-op. Pure: no bus, no driver; the main module wires it up (and keeps the record on disk)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from placemate.drivers.arm.interface import MotionResult
from placemate.runtime.grid import Grid
from placemate.runtime.messages import ArmCommand, ArmState

BUSY = "busy"
NOT_HOLDING = "not holding an object; send home first"
MAX_COMPLETED = 1000  # completed command ids remembered (a resend comes within seconds)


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
    """xy itself if its cell of the (Gx, Gy) clearance map `valid` is valid, else the centre
    of the nearest valid cell."""
    grid = Grid(size, (int(valid.shape[0]), int(valid.shape[1])))
    cell = grid.cell_of(xy)
    near = grid.nearest_valid(valid, cell)
    if near == cell:
        return xy
    return grid.center(near)


@dataclass(frozen=True)
class CommandVerdict:
    """What to do with a command: start a motion (kind, xy), stop the running one, or
    nothing (the command was rejected or there was nothing to do)."""

    action: Literal["start", "stop", "none"]
    kind: str = ""
    xy: tuple[float, float] | None = None


@dataclass(frozen=True)
class Completed:
    """A command the arm finished (ok or not): a repeat of its id is answered with this."""

    id: int
    kind: str
    ok: bool
    error: str | None = None
    target: tuple[float, float] | None = None
    placed: tuple[float, float] | None = None

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "ok": self.ok, "error": self.error,
                "target": None if self.target is None else list(self.target),
                "placed": None if self.placed is None else list(self.placed)}

    @classmethod
    def from_json(cls, m: Any) -> Completed:
        """Raises ValueError naming the field when `m` is not a record this module wrote."""
        if not isinstance(m, dict):
            raise ValueError(f"expected a map, got {type(m).__name__}")
        cid, kind, ok, error = m.get("id"), m.get("kind"), m.get("ok"), m.get("error")
        if isinstance(cid, bool) or not isinstance(cid, int):
            raise ValueError(f"id: expected an integer, got {cid!r}")
        if not isinstance(kind, str) or not isinstance(ok, bool):
            raise ValueError(f"kind/ok: expected a string and a boolean, got {kind!r}, {ok!r}")
        if error is not None and not isinstance(error, str):
            raise ValueError(f"error: expected a string or null, got {error!r}")
        return cls(cid, kind, ok, error, _xy(m.get("target"), "target"), _xy(m.get("placed"), "placed"))


def _xy(v: Any, name: str) -> tuple[float, float] | None:
    if v is None:
        return None
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c) for c in v)):
        raise ValueError(f"{name}: expected [x, y] or null, got {v!r}")
    return (float(v[0]), float(v[1]))


class ArmCore:
    """One motion at a time; every command leaves a result in last_id/last_ok/error.

    A command id names one command: a repeat of the running one changes nothing, and a
    repeat of a completed one (a commander resending after its own or the arm's restart)
    is answered with that command's result without moving again. While `refusing` is set
    (the commander is gone) new motions are rejected with it; stop and a repeat of the
    running id are still taken.

    The operator's recovery requests (`recover`) run between motions, one at a time, and
    are answered in the state by `recover_id`. A motion commanded meanwhile is taken: the
    driver runs it after the recovery (refused if the arm is still faulted)."""

    def __init__(self, size: tuple[float, float], valid: np.ndarray | None,
                 completed: Iterable[Completed] = ()) -> None:
        self.size = size
        self.valid = valid
        self.completed: dict[int, Completed] = {}
        self.running_kind = ""
        self.busy = False
        self.running_id: int | None = None
        self.last_id: int | None = None
        self.last_ok = True
        self.error: str | None = None
        self.target: tuple[float, float] | None = None
        self.placed: tuple[float, float] | None = None
        self.refusing: str | None = None  # why new motions are refused (the commander is gone)
        self.recovering: int | None = None  # the recovery request being carried out
        self.recover_id: int | None = None  # the last recovery request answered
        for record in completed:
            self._remember(record)
            self._report(record)

    def _remember(self, record: Completed) -> None:
        self.completed.pop(record.id, None)
        self.completed[record.id] = record
        while len(self.completed) > MAX_COMPLETED:
            del self.completed[next(iter(self.completed))]

    def _report(self, record: Completed) -> None:
        """Report a completed command as the last result (after a restart or on a repeat)."""
        self._result(record.id, record.ok, record.error)
        if record.target is not None:
            self.target = record.target
        if record.placed is not None:
            self.placed = record.placed

    def _result(self, cid: int | None, ok: bool, error: str | None) -> None:
        self.last_id, self.last_ok, self.error = cid, ok, error

    def reject(self, cid: int | None, reason: str) -> CommandVerdict:
        self._result(cid, False, reason)
        return CommandVerdict("none")

    def command(self, cmd: ArmCommand, holding: bool) -> CommandVerdict:
        if cmd.kind == "stop":
            # Passed to the driver even when idle: the file driver logs every command.
            self._result(cmd.id, True, None)
            return CommandVerdict("stop")
        if self.busy and cmd.id == self.running_id:
            return CommandVerdict("none")
        if self.refusing is not None:
            return self.reject(cmd.id, self.refusing)
        if self.busy:
            return self.reject(cmd.id, BUSY)
        record = self.completed.get(cmd.id)
        if record is not None:
            self._report(record)
            return CommandVerdict("none", record.kind)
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
        self.running_kind = cmd.kind
        self._result(cmd.id, True, None)
        if xy is not None:
            self.target = xy
        return CommandVerdict("start", cmd.kind, xy)

    def recover(self, rid: int) -> Literal["start", "answered", "ignore"]:
        """The operator's recovery request `rid`: start it; answer it at once (a motion is
        running, so there is no fault to recover); or ignore it (a resend of one already
        answered or running, or another recovery is running: its sender sends it again)."""
        if self.recovering is not None or rid == self.recover_id:
            return "ignore"
        if self.busy:
            self.recover_id = rid
            return "answered"
        self.recovering = rid
        return "start"

    def recovered(self) -> None:
        """The running recovery is done: it is answered."""
        self.recover_id, self.recovering = self.recovering, None

    def done(self, result: MotionResult) -> Completed | None:
        """The running command's end; returns its record (None if nothing was running)."""
        cid = self.running_id
        self.busy = False
        self._result(cid, result.ok, result.error)
        self.running_id = None
        if result.target is not None:
            self.target = result.target
        if result.placed is not None:
            self.placed = result.placed
        if cid is None:
            return None
        record = Completed(cid, self.running_kind, result.ok, result.error, result.target, result.placed)
        self._remember(record)
        return record

    def state(self, joints: dict[str, float], ee: tuple[float, float, float],
              holding: bool, fault: str | None = None) -> ArmState:
        return ArmState(joints=joints, ee=ee, holding=holding, busy=self.busy,
                         last_id=self.last_id, last_ok=self.last_ok, error=self.error,
                         target=self.target, placed=self.placed, fault=fault, recover_id=self.recover_id)
