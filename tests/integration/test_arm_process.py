"""The arm process on a real bus: hover and place, safer targets, busy and bad commands
rejected with the state unchanged, stop within 100 ms, and the file driver by --set."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import msgpack
import pytest

from placemate.drivers.arm.file_arm import read_log
from placemate.drivers.arm.kinematics import ArmGeometry
from placemate.runtime.config import TableConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import ArmCommand, ArmState
from tests.support.harness import Inbox, System

pytestmark = pytest.mark.timeout(90)
GEOMETRY = ArmGeometry()
TABLE = TableConfig()
GRID = Grid(TABLE.size, TABLE.grid)


def start_arm(system: System, tmp_path: Path, *sets: str, time_scale: float = 5.0) -> Inbox[ArmState]:
    system.deploy["processes"]["arm"] = {"time_scale": time_scale,
                                         "cache_dir": str(tmp_path / "cache"),
                                         "command_sources": ["test"]}
    system.start("arm", *sets)
    system.open()
    states = system.inbox(ArmState)
    system.wait_alive("arm", timeout=60)
    states.get(timeout=10)
    return states


def wait_done(states: Inbox[ArmState], cid: int, start: int, timeout: float = 20.0) -> ArmState:
    state: ArmState = states.get(lambda s: not s.busy and s.last_id == cid, timeout=timeout,
                                  start=start)
    return state


def _answering(cid: int) -> Callable[[ArmState], bool]:
    return lambda s: s.last_id == cid


def test_hover_place_safer_and_rejections(system: System, tmp_path: Path) -> None:
    states = start_arm(system, tmp_path)
    xy = GRID.center((2, 8))
    mark = len(states)
    system.publish(ArmCommand(1, "hover", xy))
    assert states.get(lambda s: s.busy and s.last_id == 1, start=mark).busy
    # A second command while busy is rejected, naming the reason; the motion goes on.
    system.publish(ArmCommand(2, "home", None))
    busy = states.get(lambda s: s.last_id == 2, start=mark)
    assert busy.busy and not busy.last_ok and busy.error == "busy"
    done = wait_done(states, 1, mark)
    assert done.last_ok and done.target == pytest.approx(xy)
    assert math.dist(done.ee, GEOMETRY.hover_point(xy)) <= 0.01

    # Bad commands: an off-table xy, a NaN (decoded by the arm itself), an unknown kind.
    before = states.items[-1][0]
    bad = [
        (3, ArmCommand(3, "hover", (1.5, 0.5)).to_wire(), "off the table"),
        (4, {"id": 4, "kind": "place", "xy": [math.nan, 0.5]}, "finite"),
        (5, {"id": 5, "kind": "wave", "xy": None}, "kind"),
    ]
    for cid, body, words in bad:
        mark = len(states)
        payload = msgpack.packb({**body, "v": 1, "stamp": time.time(), "src": "test", "seq": cid})
        system.publish_raw(ArmCommand.KEY, payload)
        got: ArmState = states.get(_answering(cid), start=mark)
        assert not got.last_ok and words in (got.error or "")
        assert (got.joints, got.ee, got.holding, got.busy, got.target) == (
            before.joints, before.ee, before.holding, before.busy, before.target)
    assert system.stats("arm")["rejected_total"] >= 2

    # Safer actions: a target the arm cannot reach goes to the nearest valid cell.
    mark = len(states)
    far = (1.0, 0.2)
    system.publish(ArmCommand(6, "place", far))
    placed = wait_done(states, 6, mark)
    assert placed.last_ok, placed.error
    assert placed.target is not None and placed.target != far
    assert placed.placed is not None and math.dist(placed.placed, placed.target) <= 0.02
    assert not placed.holding
    mark = len(states)
    system.publish(ArmCommand(7, "home", None))
    assert wait_done(states, 7, mark).holding


def test_stop_halts_within_100ms(system: System, tmp_path: Path) -> None:
    states = start_arm(system, tmp_path, time_scale=1.0)
    mark = len(states)
    system.publish(ArmCommand(1, "hover", GRID.center((3, 6))))
    first = states.get(lambda s: s.busy, start=mark)
    states.get(lambda s: s.busy and s.joints != first.joints, start=mark)  # really moving
    mark = len(states)
    sent = time.monotonic()
    system.publish(ArmCommand(2, "stop", None))
    halted = wait_done(states, 1, mark, timeout=5)
    took = time.monotonic() - sent
    print(f"\nstop: state idle {took * 1000:.1f} ms after the command")
    assert not halted.last_ok and halted.error == "stopped"
    assert took < 0.1
    assert math.dist(halted.ee, GEOMETRY.hover_point(GRID.center((3, 6)))) > 0.01


def test_file_driver_by_set(system: System, tmp_path: Path) -> None:
    states = start_arm(system, tmp_path, "processes.arm.driver=file", time_scale=50.0)
    xy = GRID.center((1, 9))
    for cid, cmd in enumerate((ArmCommand(1, "hover", xy), ArmCommand(2, "place", xy),
                               ArmCommand(3, "home", None)), start=1):
        mark = len(states)
        system.publish(cmd)
        done = wait_done(states, cid, mark)
        assert done.last_ok, done.error
    log = read_log(system.run_dir / "arm-commands.jsonl")
    assert [r["kind"] for r in log] == ["hover", "place", "home"]
    assert log[1]["xy"] == pytest.approx(list(xy))
