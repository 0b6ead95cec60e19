"""The planner's trial checkpoint: what a restarted planner needs to go on with its trial.

Written at the trial's start, at every committed step and whenever an arm command is sent
or done; removed when the trial ends. The file is replaced atomically (a temporary file,
fsync, rename, fsync of the folder), so a kill at any moment leaves the old or the new
checkpoint, never a torn one. JSON, so that a person can read it.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from placemate.processes.planner.solver import Decision
from placemate.runtime.grid import XY, Cell
from placemate.runtime.messages import MessageError, TrialControl

VERSION = 1
FILE = "planner-trial.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the field."""


@dataclass(frozen=True)
class Pending:
    """An arm command sent and not yet reported done."""

    id: int
    kind: str
    xy: XY | None


@dataclass(frozen=True)
class Checkpoint:
    control: TrialControl  # the trial's start: number, configuration, task, scenario
    started: float  # UNIX time the trial started
    step: int  # committed steps so far
    belief: np.ndarray  # after the last committed step
    last_action: Decision | None
    held_xy: XY | None  # where the planner takes the held object to be
    done: bool  # a place was decided
    pending: Pending | None
    next_id: int  # the next arm command id
    written: float = 0.0  # UNIX time of writing

    def to_json(self) -> dict[str, Any]:
        a = self.last_action
        p = self.pending
        return {
            "version": VERSION,
            "written": time.time(),
            "control": self.control.to_wire(),
            "started": self.started,
            "step": self.step,
            "belief": [float(v) for v in self.belief],
            "last_action": None if a is None else {
                "kind": a.kind, "cell": None if a.cell is None else list(a.cell), "value": a.value},
            "held_xy": None if self.held_xy is None else list(self.held_xy),
            "done": self.done,
            "pending": None if p is None else {
                "id": p.id, "kind": p.kind, "xy": None if p.xy is None else list(p.xy)},
            "next_id": self.next_id,
        }

    @classmethod
    def from_json(cls, m: Any, shape: tuple[int, int]) -> Checkpoint:
        """Validate a checkpoint for a grid of `shape`; CheckpointError names the field."""
        cells = shape[0] * shape[1]
        if not isinstance(m, dict):
            raise CheckpointError(f"expected a JSON object, got {type(m).__name__}")
        if m.get("version") != VERSION:
            raise CheckpointError(f"version: expected {VERSION}, got {m.get('version')!r}")
        try:
            control = TrialControl.from_wire(_get(m, "control"))
        except MessageError as e:
            raise CheckpointError(f"control.{e}") from None
        belief = _get(m, "belief")
        if (not isinstance(belief, list) or len(belief) != cells
                or not all(_number(v) and v >= 0 for v in belief) or not sum(belief) > 0):
            raise CheckpointError(f"belief: expected {cells} non-negative numbers that do not all vanish")
        b = np.asarray(belief, dtype=float)
        action = _get(m, "last_action")
        last = None
        if action is not None:
            if not isinstance(action, dict) or action.get("kind") not in ("wait", "hover", "place"):
                raise CheckpointError(f"last_action: expected {{kind, cell, value}}, got {action!r}")
            value: Any = action.get("value")
            last = Decision(action["kind"], _cell(action.get("cell"), "last_action.cell", shape),
                            float(value) if _number(value) else math.nan)
        pending = _get(m, "pending")
        p = None
        if pending is not None:
            if (not isinstance(pending, dict) or not _integer(pending.get("id"))
                    or pending.get("kind") not in ("hover", "place", "home")):
                raise CheckpointError(f"pending: expected {{id, kind, xy}}, got {pending!r}")
            p = Pending(pending["id"], pending["kind"], _xy(pending.get("xy"), "pending.xy"))
        for name in ("step", "next_id"):
            if not _integer(_get(m, name)) or m[name] < 0:
                raise CheckpointError(f"{name}: expected a non-negative integer, got {m[name]!r}")
        for name in ("started", "written"):
            if not _number(_get(m, name)):
                raise CheckpointError(f"{name}: expected UNIX seconds, got {m[name]!r}")
        if not isinstance(_get(m, "done"), bool):
            raise CheckpointError(f"done: expected true or false, got {m['done']!r}")
        return cls(control, float(m["started"]), m["step"], b, last,
                   _xy(_get(m, "held_xy"), "held_xy"), m["done"], p, m["next_id"],
                   float(m["written"]))


class SaveError(Exception):
    """The checkpoint could not be written or removed; the message names the path and the
    cause. The trial goes on without it (a restart then cannot resume it)."""


def save(path: Path, checkpoint: Checkpoint) -> None:
    """Replace the checkpoint at `path` atomically and durably; SaveError if the disk
    refuses (full, read-only, gone), leaving the previous checkpoint and no temporary file."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w") as f:
            json.dump(checkpoint.to_json(), f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        _sync_folder(path.parent)
    except OSError as e:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise SaveError(f"cannot save the trial checkpoint {path}: {e.strerror or e}") from None


def clear(path: Path) -> None:
    """Remove the checkpoint (the trial is over); SaveError if the disk refuses."""
    try:
        os.remove(path)
        _sync_folder(path.parent)
    except FileNotFoundError:
        return
    except OSError as e:
        raise SaveError(f"cannot remove the trial checkpoint {path}: {e.strerror or e}") from None


def load(path: Path, shape: tuple[int, int]) -> Checkpoint | None:
    """The checkpoint at `path`, or None when there is none; CheckpointError when unusable."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    try:
        data = json.loads(text)
    except ValueError as e:
        raise CheckpointError(f"not JSON: {e}") from None
    return Checkpoint.from_json(data, shape)


def _sync_folder(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _get(m: dict[str, Any], key: str) -> Any:
    if key not in m:
        raise CheckpointError(f"{key}: missing")
    return m[key]


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _xy(v: Any, name: str) -> XY | None:
    if v is None:
        return None
    if not isinstance(v, list) or len(v) != 2 or not all(_number(c) for c in v):
        raise CheckpointError(f"{name}: expected [x, y] or null, got {v!r}")
    return (float(v[0]), float(v[1]))


def _cell(v: Any, name: str, shape: tuple[int, int]) -> Cell | None:
    if v is None:
        return None
    if (not isinstance(v, list) or len(v) != 2
            or not all(_integer(c) and 0 <= c < n for c, n in zip(v, shape, strict=False))):
        raise CheckpointError(f"{name}: expected [ix, iy] within the grid {list(shape)} or null, got {v!r}")
    return (int(v[0]), int(v[1]))
