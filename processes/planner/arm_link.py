"""The planner's side of the arm-command protocol, as pure logic (no bus, no timers, no files).

Every command carries an id. Ids start from the wall clock in milliseconds and count up, and
a planner resuming a trial goes on from its checkpoint's next id if that is later, so an id
never names two commands across planner restarts (the arm answers a repeated id from its
record instead of moving again). One command at a time is outstanding: sent and not yet
reported done. An `arm/state` whose `last_id` is its id acknowledges it; one that is also
not busy reports it done, ok or not. Until acknowledged it is resent with the same id every
`resend_period` (a put before zenoh has routed it to the arm is lost; a duplicate changes
nothing at the arm); not done within `timeout` of its last sending it has timed out.

Time comes from the injected `clock` (monotonic seconds). The methods return the command to
put on `arm/command`, or what happened; the bus adapter publishes and acts on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from placemate.processes.planner.checkpoint import Pending
from placemate.runtime.grid import XY
from placemate.runtime.messages import ArmClearance, ArmCommand, ArmState, Header, mask_array

RESEND_PERIOD = 1.0  # s without any arm state mentioning a command before it is sent again


@dataclass(frozen=True)
class Done:
    """The arm reported the outstanding command done: whether it succeeded, and why not."""

    command: Pending
    ok: bool
    error: str | None


class ArmLink:
    def __init__(self, clock: Callable[[], float], first_id: int, *, timeout: float,
                 resend_period: float = RESEND_PERIOD) -> None:
        self.clock = clock
        self.next_id = first_id
        self.timeout = timeout
        self.resend_period = resend_period
        self.pending: Pending | None = None  # the outstanding command
        self.acked = False  # an arm state has mentioned the outstanding command
        self._resend_at = 0.0
        self._timeout_at = 0.0

    @staticmethod
    def first_id(wall: float) -> int:
        """The first id of a planner started at UNIX time `wall`: its milliseconds, later
        than the ids of an earlier planner unless that one sent over one command per ms."""
        return int(wall * 1000)

    def _new_id(self) -> int:
        cid = self.next_id
        self.next_id += 1
        return cid

    def stop(self) -> ArmCommand:
        """A stop, sent at once with an id of its own; it is not outstanding (the command it
        interrupts is reported done, not ok, if it was running)."""
        return ArmCommand(id=self._new_id(), kind="stop", xy=None)

    def assign(self, kind: str, xy: XY | None) -> Pending:
        """Make a new command outstanding (replacing any), not yet sent: the caller records it
        (the checkpoint) before `send` puts it out."""
        self.pending = Pending(self._new_id(), kind, xy)
        self.acked = False
        return self.pending

    def restore(self, pending: Pending | None, next_id: int) -> None:
        """After a planner restart: the outstanding command and the next id of its checkpoint
        (ids go on from the later of it and this planner's own)."""
        self.next_id = max(self.next_id, next_id)
        self.pending = pending
        self.acked = False

    def send(self) -> ArmCommand:
        """The outstanding command to put (again, with its id: after a restart of either
        side); its timeout and resends count from now."""
        p = self.pending
        if p is None:
            raise RuntimeError("no arm command is outstanding")
        now = self.clock()
        self.acked = False
        self._resend_at = now + self.resend_period
        self._timeout_at = now + self.timeout
        return ArmCommand(id=p.id, kind=p.kind, xy=p.xy)

    def forget(self) -> None:
        """The trial ended: nothing is outstanding any more."""
        self.pending = None
        self.acked = False

    def on_state(self, state: ArmState) -> Done | None:
        """Take an arm state; returns the outstanding command's result once it is done."""
        p = self.pending
        if p is None or state.last_id != p.id:
            return None
        self.acked = True
        if state.busy:
            return None
        self.pending = None
        return Done(p, state.last_ok, state.error)

    def resend_due(self) -> ArmCommand | None:
        """The outstanding command again if no arm state has mentioned it for a resend period."""
        p = self.pending
        now = self.clock()
        if p is None or self.acked or now < self._resend_at:
            return None
        self._resend_at = now + self.resend_period
        return ArmCommand(id=p.id, kind=p.kind, xy=p.xy)

    def timed_out(self) -> Pending | None:
        """The outstanding command if it is not done within `timeout` of its last sending (it
        is then no longer outstanding)."""
        p = self.pending
        if p is None or self.clock() < self._timeout_at:
            return None
        self.forget()
        return p


def reachable_cells(header: Header, reply: ArmClearance, shape: tuple[int, int],
                    sources: tuple[str, ...]) -> np.ndarray:
    """The (Gx, Gy) mask of the cells the arm reaches, from the arm's `arm/clearance` reply;
    ValueError saying why a reply is not the clearance map of this planner's arm and grid."""
    if sources and header.src not in sources:
        raise ValueError(f"src: {header.src!r} is not one of arm_sources ({', '.join(sources)})")
    if reply.shape != shape:
        raise ValueError(f"shape: {list(reply.shape)} is not the table's grid {list(shape)}; "
                         "is the arm running another deploy file?")
    valid = mask_array(reply.valid, shape)
    if not valid.any():
        raise ValueError("valid: the arm reaches no cell of the table (check [scene] and the "
                         "arm's base in the deploy file)")
    return valid
