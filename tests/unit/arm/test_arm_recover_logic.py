"""The arm process's bookkeeping of the operator's recovery requests (pure logic): one at a
time, answered by `recover_id`, a resend answered once, a motion commanded meanwhile taken
(the driver runs it after the recovery), and the fault and the answer carried by the state
over the wire."""

from __future__ import annotations

import pytest

from placemate.drivers.arm.interface import MotionResult
from placemate.processes.arm.logic import BUSY, ArmCore
from placemate.runtime.messages import ArmCommand, ArmState, Header, decode, encode

pytestmark = pytest.mark.timeout(10)
SIZE = (0.6, 0.9)


def test_one_recovery_at_a_time_each_answered_once() -> None:
    core = ArmCore(SIZE, None)
    assert core.recover(5) == "start"
    assert core.recover(5) == "ignore"  # a resend while it runs
    assert core.recover(6) == "ignore"  # another request: its sender sends it again
    assert core.state({}, (0.0, 0.0, 0.0), True).recover_id is None  # not answered yet
    # A motion commanded meanwhile is taken; the driver queues it behind the recovery.
    assert core.command(ArmCommand(1, "home", None), holding=True).action == "start"
    core.recovered()
    assert (core.recover_id, core.recovering) == (5, None)
    assert core.state({}, (0.0, 0.0, 0.0), True).recover_id == 5
    core.done(MotionResult("home", True))
    assert core.recover(5) == "ignore"  # answered already: a resend changes nothing
    assert core.recover(6) == "start"


def test_a_request_while_a_motion_runs_is_answered_at_once() -> None:
    core = ArmCore(SIZE, None)
    assert core.command(ArmCommand(1, "hover", (0.3, 0.4)), holding=True).action == "start"
    assert core.recover(9) == "answered"
    assert core.recover_id == 9 and core.recovering is None
    assert core.command(ArmCommand(2, "home", None), holding=True).action == "none" and core.error == BUSY
    core.done(MotionResult("hover", True, target=(0.3, 0.4)))
    assert core.recover(10) == "start"  # idle again: the next request runs


def test_the_state_carries_the_fault_and_the_answer_over_the_wire() -> None:
    core = ArmCore(SIZE, None)
    core.recover(4)
    core.recovered()
    state = core.state({"fr3_joint1": 0.1}, (0.3, 0.4, 0.2), True, "NetworkException: libfranka: UDP receive: Timeout")
    _, back = decode(ArmState, encode(state, Header(1.0, "arm", 0)))
    assert back.fault == "NetworkException: libfranka: UDP receive: Timeout" and back.recover_id == 4
    # Both fields are optional on the wire: a state without them decodes as no fault.
    old = ArmState({}, (0.3, 0.4, 0.2), True, False, None, True, None).to_wire()
    del old["fault"], old["recover_id"]
    assert ArmState.from_wire(old).fault is None and ArmState.from_wire(old).recover_id is None
