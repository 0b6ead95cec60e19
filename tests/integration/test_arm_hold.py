"""The arm holds still while its commander is gone: on the bus, the planner is played by a
second session holding a liveliness token named "planner". When that session closes, a
hover in progress pauses (its state stays busy with the same id and does not move), new
motions are refused; when the planner is back (its token or a command from it) the same
command finishes ok; gone for longer than hold_timeout, the motion is stopped for good."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.processes.arm.logic import ArmCore
from placemate.runtime.client import Client
from placemate.runtime.config import BusConfig, TableConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import ArmCommand, ArmState
from tests.support.harness import Inbox, System

pytestmark = pytest.mark.timeout(90)
GEOMETRY = ArmGeometry()
TABLE = TableConfig()
FAR = Grid(TABLE.size, TABLE.grid).center((0, 4))  # a valid cell 4.7 s (modelled) from home at joint_speed 0.3
GONE = "commander gone: planner is not alive"
DRIVERS = ["pybullet", "file"]


def start_arm(system: System, tmp_path: Path, driver: str, hold_timeout: float = 20.0) -> Inbox[ArmState]:
    system.deploy["processes"]["arm"] = {"driver": driver, "time_scale": 1.0, "hold_timeout": hold_timeout,
                                         "cache_dir": str(tmp_path / "cache"),
                                         "command_sources": ["test", "planner"]}
    system.start("arm")
    system.open()
    states = system.inbox(ArmState)
    system.wait_alive("arm", timeout=60)
    states.get(timeout=10)
    return states


def planner(system: System) -> Client:
    """A second session that is "planner" as far as liveliness (and command src) goes."""
    client = Client("planner", system.ns, BusConfig(connect=tuple(system.deploy["bus"]["connect"])))
    client.node.declare_alive()
    return client


def wait_commander(system: System, alive: bool, timeout: float = 10.0) -> dict[str, object]:
    """The arm's stats once they report the commander `alive` (queried until the deadline)."""
    deadline = time.monotonic() + timeout
    while True:
        stats = system.stats("arm")
        if stats.get("commander_alive") is alive:
            return stats
        if time.monotonic() > deadline:
            raise TimeoutError(f"the arm's stats never said commander_alive={alive}: {stats}")


def pose(s: ArmState) -> tuple[object, ...]:
    """What must not change while the arm holds (the file driver has no joints, only ee)."""
    return (tuple(sorted(s.joints.items())), s.ee)


def start_hover_and_lose_planner(system: System, states: Inbox[ArmState]) -> tuple[Client, int]:
    """Planner alive, hover 1 moving, planner gone; returns the (closed) planner session and
    the index of the first state published after the arm reported it gone."""
    boss = planner(system)
    wait_commander(system, True)
    mark = len(states)
    system.publish(ArmCommand(1, "hover", FAR))
    first = states.get(lambda s: s.busy and s.last_id == 1, start=mark)
    states.get(lambda s: s.busy and pose(s) != pose(first), start=mark)  # really moving
    boss.close()
    stats = wait_commander(system, False)
    assert stats["holds"] == 1
    return boss, len(states)


@pytest.mark.parametrize("driver", DRIVERS)
def test_a_hover_holds_still_while_the_planner_is_gone_and_finishes_when_it_is_back(
        system: System, tmp_path: Path, driver: str) -> None:
    states = start_arm(system, tmp_path, driver)
    _, mark = start_hover_and_lose_planner(system, states)
    # Skip the first state after the report (a control step in flight may still land), then
    # a second of states: busy, the same id, not moving.
    states.get(start=mark + 21)
    held = states.messages()[mark + 1: mark + 21]
    assert all(s.busy and s.last_id == 1 and s.last_ok for s in held)
    assert len({pose(s) for s in held}) == 1, "the arm moved while the planner was gone"

    # New motions are refused naming why; the held motion stays as it is.
    for cid, cmd in ((2, ArmCommand(2, "home", None)), (3, ArmCommand(3, "place", FAR))):
        start = len(states)
        system.publish(cmd)
        refused = states.get(lambda s, cid=cid: s.last_id == cid, start=start)
        assert refused.busy and not refused.last_ok and refused.error == GONE
        assert pose(refused) == pose(held[-1])

    # The planner is back: the same command resumes from where it stopped and finishes ok.
    back = planner(system)
    try:
        mark = len(states)
        done = states.get(lambda s: not s.busy and s.last_id == 1, start=mark, timeout=20)
        assert done.last_ok, done.error
        assert math.dist(done.ee, GEOMETRY.hover_point(FAR)) <= 0.01
        moved = states.messages()[mark:]
        assert len({pose(s) for s in moved}) > 2, "it jumped to the end instead of moving on"
        assert wait_commander(system, True)["holds"] == 1
    finally:
        back.close()


def test_a_command_from_the_planner_resumes_before_its_token_is_seen(system: System, tmp_path: Path) -> None:
    states = start_arm(system, tmp_path, "file")
    _, mark = start_hover_and_lose_planner(system, states)
    states.get(start=mark + 5)
    # The planner's resend of its command in flight (same id) comes from a session that
    # declares no token: the command alone tells the arm that the planner is back.
    resender = Client("planner", system.ns, BusConfig(connect=tuple(system.deploy["bus"]["connect"])))
    try:
        resender.wait_alive(["arm"])  # its session has learnt the arm's declarations
        mark = len(states)
        resender.publish(ArmCommand(1, "hover", FAR))
        done = states.get(lambda s: not s.busy and s.last_id == 1, start=mark, timeout=20)
        assert done.last_ok, done.error
        assert math.dist(done.ee, GEOMETRY.hover_point(FAR)) <= 0.01
        assert system.stats("arm")["commander_alive"] is False  # no token, but no hold either
        # Not holding any more: a new motion is taken.
        mark = len(states)
        system.publish(ArmCommand(2, "home", None))
        assert states.get(lambda s: not s.busy and s.last_id == 2, start=mark, timeout=20).last_ok
    finally:
        resender.close()


@pytest.mark.parametrize("driver", DRIVERS)
def test_the_hold_timeout_stops_the_motion_for_good(system: System, tmp_path: Path, driver: str) -> None:
    states = start_arm(system, tmp_path, driver, hold_timeout=1.0)
    _, mark = start_hover_and_lose_planner(system, states)
    ended = states.get(lambda s: not s.busy and s.last_id == 1, start=mark, timeout=10)
    assert not ended.last_ok and ended.error == "stopped: planner gone for more than 1 s"
    assert math.dist(ended.ee, GEOMETRY.hover_point(FAR)) > 0.01
    # Still gone: still refusing; back: commands are taken again.
    mark = len(states)
    system.publish(ArmCommand(2, "home", None))
    assert states.get(lambda s: s.last_id == 2, start=mark).error == GONE
    back = planner(system)
    try:
        wait_commander(system, True)
        mark = len(states)
        system.publish(ArmCommand(3, "home", None))
        assert states.get(lambda s: not s.busy and s.last_id == 3, start=mark, timeout=20).last_ok
    finally:
        back.close()


def test_the_core_refuses_new_motions_but_takes_stop_and_the_running_id() -> None:
    core = ArmCore(TABLE.size, None)
    assert core.command(ArmCommand(1, "hover", FAR), True).action == "start"
    core.refusing = GONE
    assert core.command(ArmCommand(1, "hover", FAR), True).action == "none"
    assert (core.last_id, core.last_ok) == (1, True)
    assert core.command(ArmCommand(2, "home", None), True).action == "none"
    assert (core.last_id, core.last_ok, core.error, core.busy) == (2, False, GONE, True)
    assert core.command(ArmCommand(3, "stop", None), True).action == "stop"
