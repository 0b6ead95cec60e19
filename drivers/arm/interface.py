"""The arm interface every arm driver implements, in the Baxter SDK's vocabulary where it
fits (`joint_names`, `joint_angles`, `endpoint_pose`, `move_to_neutral`, the gripper's
`open`/`position`), plus the three task motions of the wire contract.

Motions are asynchronous: a driver runs them on its own thread and calls `on_done` from
that thread when the motion ends (the process hands the result to its loop). One motion
at a time; `stop()` halts the running one promptly. `pause()` holds the running motion
where it is (nothing moves, its simulated time does not advance) until `resume()`, which
carries on from there as if the pause had not happened; `stop()` also ends a paused motion.

A fault on the arm (a reflex, a lost connection) latches: `fault()` reports it and motions
are refused until `recover()`, which the arm process calls only when the operator asks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol


class Stopped(Exception):
    """A driver's running motion was halted by `stop()`."""


class Refused(Exception):
    """A driver cannot do the motion (out of reach, would touch something, not holding,
    faulted); its text becomes the result's error."""


@dataclass(frozen=True)
class MotionResult:
    """How a motion ended. `target` is the xy the arm used (None for home); `placed` is
    where the released object came to rest; `duration` is simulated seconds."""

    kind: str
    ok: bool
    error: str | None = None
    target: tuple[float, float] | None = None
    placed: tuple[float, float] | None = None
    duration: float = 0.0
    q_min: tuple[float, ...] = ()
    q_max: tuple[float, ...] = ()


Done = Callable[[MotionResult], None]
Recovered = Callable[[str], None]  # what a recovery did, in words for the log


class Arm(Protocol):
    side: str

    def joint_names(self) -> tuple[str, ...]: ...

    def joint_angles(self) -> dict[str, float]: ...

    def endpoint_pose(self) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """The tool point (table frame) and its orientation quaternion (x, y, z, w)."""
        ...

    def holding(self) -> bool: ...

    def gripper_position(self) -> float:
        """0 closed (on the object) .. 100 open, as the SDK's `Gripper.position()`."""
        ...

    def hover(self, xy: tuple[float, float], on_done: Done) -> None: ...

    def place(self, xy: tuple[float, float], on_done: Done) -> None: ...

    def move_to_neutral(self, on_done: Done) -> None:
        """Go home; an empty gripper takes a new object there (the person hands it over)."""
        ...

    def stop(self) -> None: ...

    def pause(self) -> None:
        """Hold the running motion still until `resume()` or `stop()`; idle: no effect."""
        ...

    def resume(self) -> None:
        """Carry on with a paused motion from where it was held; otherwise no effect."""
        ...

    def fault(self) -> str | None:
        """Why the arm is faulted (motions are refused until it is recovered), or None."""
        ...

    def recover(self, on_done: Recovered) -> None:
        """Try to clear the fault; `on_done(what happened)`, from any thread, when done. Called
        only while no motion runs; `fault()` afterwards says whether it worked."""
        ...

    def close(self) -> None: ...
