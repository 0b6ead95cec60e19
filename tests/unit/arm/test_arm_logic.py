"""The arm process's pure logic: validation, safer targets, busy/stop/result semantics,
and the motion model."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from placemate.drivers.arm.interface import MotionResult
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.drivers.arm.motion import (
    GRIPPER_S,
    cartesian_move_time,
    joint_move_time,
    joint_waypoints,
    motion_time,
)
from placemate.processes.arm.logic import BUSY, NOT_HOLDING, ArmCore, Completed, check_xy, safer_target
from placemate.runtime.messages import ArmCommand, ArmState, Header, decode, encode

SIZE = (1.135, 1.88)

pytestmark = pytest.mark.timeout(10)


def core_with(valid: np.ndarray | None = None) -> ArmCore:
    return ArmCore(SIZE, valid)


def test_check_xy_names_the_problem() -> None:
    assert check_xy((0.3, 0.9), SIZE) is None
    assert "finite" in (check_xy((math.nan, 0.9), SIZE) or "")
    off = check_xy((1.2, 0.9), SIZE) or ""
    assert "off the table" in off and "1.135" in off
    assert check_xy((0.3, -0.01), SIZE) is not None


def test_hover_starts_and_done_reports_the_result() -> None:
    core = core_with()
    d = core.command(ArmCommand(1, "hover", (0.3, 0.9)), holding=True)
    assert (d.action, d.kind, d.xy) == ("start", "hover", (0.3, 0.9))
    assert core.busy and core.last_id == 1
    core.done(MotionResult("hover", True, target=(0.3, 0.9)))
    assert not core.busy and core.last_ok and core.last_id == 1 and core.target == (0.3, 0.9)


def test_busy_rejects_everything_but_stop() -> None:
    core = core_with()
    core.command(ArmCommand(1, "hover", (0.3, 0.9)), holding=True)
    for cmd in (ArmCommand(2, "hover", (0.2, 1.0)), ArmCommand(3, "home", None),
                ArmCommand(4, "place", (0.2, 1.0))):
        d = core.command(cmd, holding=True)
        assert d.action == "none"
        assert (core.last_id, core.last_ok, core.error) == (cmd.id, False, BUSY)
        assert core.busy and core.running_id == 1
    d = core.command(ArmCommand(5, "stop", None), holding=True)
    assert d.action == "stop" and core.last_ok
    core.done(MotionResult("hover", False, "stopped"))
    assert not core.busy and core.last_id == 1 and core.error == "stopped"


def test_stop_while_idle_is_acknowledged() -> None:
    core = core_with()
    d = core.command(ArmCommand(7, "stop", None), holding=True)
    assert d.action == "stop" and core.last_ok and core.last_id == 7 and not core.busy


def test_bad_commands_change_nothing_but_the_report() -> None:
    core = core_with()
    for cmd, words in ((ArmCommand(1, "hover", (2.0, 0.5)), "off the table"),
                       (ArmCommand(2, "place", (0.3, math.inf)), "finite"),
                       (ArmCommand(3, "wave", None), "unknown kind"),
                       (ArmCommand(4, "hover", None), "needs an xy")):
        d = core.command(cmd, holding=True)
        assert d.action == "none" and not core.busy and core.target is None
        assert core.last_id == cmd.id and not core.last_ok and words in (core.error or "")
    d = core.command(ArmCommand(5, "place", (0.3, 0.9)), holding=False)
    assert d.action == "none" and core.error == NOT_HOLDING


def test_safer_actions_move_the_target_to_the_nearest_valid_cell() -> None:
    valid = np.zeros((9, 15), dtype=bool)
    valid[2, 10] = True
    valid[0, 0] = True
    core = core_with(valid)
    d = core.command(ArmCommand(1, "hover", (0.40, 1.40)), holding=True)
    assert d.xy is not None
    assert d.xy == pytest.approx(((2 + 0.5) * SIZE[0] / 9, (10 + 0.5) * SIZE[1] / 15))
    assert core.target == d.xy
    # A target inside a valid cell is used as it is.
    inside = (0.30, 1.30)
    assert safer_target(inside, valid, SIZE) == inside


def test_state_carries_target_and_placed() -> None:
    core = core_with()
    core.command(ArmCommand(1, "place", (0.3, 0.9)), holding=True)
    core.done(MotionResult("place", True, target=(0.3, 0.9), placed=(0.301, 0.899)))
    report = core.state({"left_s0": 0.1}, (0.3, 0.9, 0.2), holding=False)
    data = encode(report, Header(stamp=1.0, src="arm", seq=0))
    _, state = decode(ArmState, data)
    assert state.last_id == 1 and state.last_ok and not state.holding
    assert state.placed == (0.301, 0.899) and state.target == (0.3, 0.9)


def test_joint_moves_respect_the_velocity_limits() -> None:
    q0 = np.zeros(7)
    q1 = np.array([0.5, -0.3, 0.2, 0.8, 1.0, -0.5, 2.0])
    speed = 0.3
    duration = joint_move_time(q0, q1, speed)
    dt = 1 / 240
    points = [q0, *joint_waypoints(q0, q1, duration, dt)]
    assert np.allclose(points[-1], q1)
    velocity = np.abs(np.diff(np.array(points), axis=0)) / dt
    limits = np.array([1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0]) * speed
    assert np.all(velocity <= limits * 1.001)
    assert np.max(velocity / limits) > 0.99  # the fastest joint does reach its limit
    assert joint_move_time(q0, q0) == 0.0


def test_motion_time_model() -> None:
    g = ArmGeometry()
    start = g.home_point
    near = g.hover_point((0.2, 1.2))
    far = g.hover_point((0.4, 0.6))
    assert 0 < motion_time("hover", start, near) < motion_time("hover", start, far)
    assert motion_time("hover", start, near, speed=0.6) == pytest.approx(
        motion_time("hover", start, near) / 2)
    # Placing from the hover point: down, open, up.
    drop = g.hover_point((0.2, 1.2))[2] - g.release_point((0.2, 1.2))[2]
    assert motion_time("place", near, near) == pytest.approx(2 * cartesian_move_time(drop) + GRIPPER_S)
    assert motion_time("place", start, near) > motion_time("place", near, near)
    assert motion_time("stop", start, near) == 0.0
    with pytest.raises(ValueError, match="kind"):
        motion_time("jump", start, near)


command_strategy = st.builds(
    ArmCommand,
    id=st.integers(0, 1000),
    kind=st.sampled_from(["hover", "place", "home", "stop", "wave"]),
    xy=st.one_of(st.none(), st.tuples(st.floats(-0.5, 1.5) | st.just(math.nan),
                                      st.floats(-0.5, 2.5) | st.just(math.inf))),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(command_strategy, st.just("done")), max_size=30), st.booleans())
def test_one_motion_at_a_time_and_rejections_change_nothing(ops: list[object], holding: bool) -> None:
    valid = np.zeros((9, 15), dtype=bool)
    valid[1:4, 5:12] = True
    core = core_with(valid)
    for i, op in enumerate(ops):
        if not isinstance(op, ArmCommand):
            if core.busy:
                core.done(MotionResult("hover", True, target=core.target))
            assert not core.busy and core.running_id is None
            continue
        op = ArmCommand(i, op.kind, op.xy)  # an id names one command; repeats: tested below
        before = (core.busy, core.running_id, core.target)
        d = core.command(op, holding)
        assert core.last_id == op.id
        if d.action == "start":
            assert not before[0] and core.busy and core.running_id == op.id and core.last_ok
            if d.xy is not None:
                assert check_xy(d.xy, SIZE) is None
                cell = (int(d.xy[0] / SIZE[0] * 9), int(d.xy[1] / SIZE[1] * 15))
                assert valid[min(cell[0], 8), min(cell[1], 14)]
        elif d.action == "stop":
            assert core.last_ok and (core.busy, core.running_id, core.target) == before
        else:
            assert not core.last_ok and core.error
            assert (core.busy, core.running_id, core.target) == before


def test_a_repeated_id_is_not_executed_twice() -> None:
    core = core_with()
    assert core.command(ArmCommand(1, "hover", (0.3, 0.9)), holding=True).action == "start"
    # A resend of the running command changes nothing (it is not "busy: failed").
    assert core.command(ArmCommand(1, "hover", (0.3, 0.9)), holding=True).action == "none"
    assert core.busy and core.last_ok and core.last_id == 1
    record = core.done(MotionResult("hover", True, target=(0.31, 0.9)))
    assert record == Completed(1, "hover", True, None, (0.31, 0.9), None)
    core.command(ArmCommand(2, "place", (0.3, 0.9)), holding=True)
    core.done(MotionResult("place", False, "IK failed", target=(0.3, 0.9)))
    # A resend of a completed command is answered with its result, without moving.
    d = core.command(ArmCommand(1, "hover", (0.3, 0.9)), holding=True)
    assert (d.action, d.kind) == ("none", "hover")
    assert (core.last_id, core.last_ok, core.error, core.target) == (1, True, None, (0.31, 0.9))
    d = core.command(ArmCommand(2, "place", (0.3, 0.9)), holding=True)
    assert d.action == "none" and (core.last_id, core.last_ok, core.error) == (2, False, "IK failed")
    assert core.command(ArmCommand(3, "hover", (0.3, 0.9)), holding=True).action == "start"


def test_a_restarted_core_reports_its_last_completed_command() -> None:
    records = [Completed(5, "hover", True, None, (0.3, 0.9), None),
               Completed(6, "place", True, None, (0.3, 0.9), (0.301, 0.899))]
    again = [Completed.from_json(json.loads(json.dumps(r.to_json()))) for r in records]
    assert again == records
    core = ArmCore(SIZE, None, again)
    assert (core.last_id, core.last_ok, core.placed, core.busy) == (6, True, (0.301, 0.899), False)
    assert core.command(ArmCommand(5, "hover", (0.3, 0.9)), holding=True).action == "none"
    assert core.last_id == 5
    assert core.command(ArmCommand(7, "home", None), holding=True).action == "start"
    for bad, field in (({"id": "5", "kind": "hover", "ok": True}, "id"),
                       ({"id": 5, "kind": "hover", "ok": True, "target": [1.0]}, "target"),
                       ([1, 2], "map")):
        with pytest.raises(ValueError, match=field):
            Completed.from_json(bad)
