"""The arm process with the `franka` driver against franky-sim's FR3 on loopback (the
`franka_sim` process, in its own process group): hover and place over several cells,
home, a command while moving, an unreachable target refused before any motion, a hold
while the commander is gone, no second execution after a restart, and a host that does
not answer. Faults: the link cut mid-motion (the simulator frozen) and the simulator
killed mid-motion are reported in the arm's state and refuse later commands until
`placemate arm recover` (the real CLI, over the bus) clears them; the recovery fails,
saying why, while the simulator is down, and succeeds once it is back. franky-sim raises
no reflex (docs/arm.md, "Tested and not tested"), so these are the faults tested."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("franky", reason="the franka driver needs franky-control (pip install 'placemate[franka-sim]')")
pytest.importorskip("franky_sim", reason="the simulated FR3 needs franky-sim (pip install 'placemate[franka-sim]')")

from placemate.drivers.arm import FrankaArmConfig, load_clearance  # noqa: E402
from placemate.drivers.arm.kinematics import ArmGeometry  # noqa: E402
from placemate.processes.franka_sim.main import free_loopback  # noqa: E402
from placemate.runtime.config import load_deploy  # noqa: E402
from placemate.runtime.grid import Grid  # noqa: E402
from placemate.runtime.messages import ArmCommand, ArmState  # noqa: E402
from tests.integration.test_arm_hold import planner, wait_commander  # noqa: E402
from tests.support.harness import REPO, Inbox, System, robot_deploy  # noqa: E402

pytestmark = pytest.mark.timeout(300)
DEPLOY = load_deploy("franka-sim")
TABLE, SCENE = DEPLOY.table, DEPLOY.scene
GEOMETRY = ArmGeometry()
GRID = Grid(TABLE.size, TABLE.grid)
MOUNT = DEPLOY.processes["arm"].driver_config.mount


def start(system: System, tmp_path: Path, host: str, *, sim: bool = True, sim_first: bool = False,
          **arm: object) -> Inbox[ArmState]:
    """The simulator and the arm; with `sim_first` the arm starts once the simulator serves
    (so a short `connect_timeout` need not cover the simulator's start)."""
    system.deploy["table"] = {"size": list(TABLE.size), "grid": list(TABLE.grid)}
    system.deploy["scene"] = robot_deploy("franka-sim.toml")["scene"]
    system.deploy["processes"]["franka_sim"] = {"hostname": host}
    system.deploy["processes"]["arm"] = {"driver": "franka", "hostname": host, "connect_timeout": 30.0,
                                         "speed": 0.3, "mount": list(MOUNT), "safer_actions": False,
                                         "cache_dir": str(tmp_path / "cache"), "command_sources": ["test"],
                                         "commander": "", **arm}
    if sim:
        system.start("franka_sim")
    if not sim_first:
        system.start("arm")
    system.open()
    states = system.inbox(ArmState)
    if sim:
        system.wait_alive("franka_sim", timeout=60)
    if sim_first:
        system.start("arm")
    return states


def ready(system: System, states: Inbox[ArmState]) -> None:
    system.wait_alive("arm", timeout=90)
    states.get(timeout=10)


def send(system: System, states: Inbox[ArmState], cmd: ArmCommand, timeout: float = 40.0) -> ArmState:
    mark = len(states)
    system.publish(cmd)
    done: ArmState = states.get(lambda s: not s.busy and s.last_id == cmd.id, timeout=timeout, start=mark)
    return done


def valid_cells() -> list[tuple[int, int]]:
    valid = load_clearance(FrankaArmConfig(mount=MOUNT), TABLE, SCENE, GEOMETRY).valid
    return [(int(i), int(j)) for i, j in zip(*valid.nonzero(), strict=True)]


def test_hover_place_home_busy_and_unreachable(system: System, tmp_path: Path) -> None:
    states = start(system, tmp_path, free_loopback())
    ready(system, states)
    cells = valid_cells()
    picks = [cells[0], cells[len(cells) // 2], cells[-1]]

    # A command while the arm moves is rejected as busy; the motion goes on to its end.
    xy = GRID.center(picks[0])
    mark = len(states)
    system.publish(ArmCommand(1, "hover", xy))
    states.get(lambda s: s.busy and s.last_id == 1, timeout=10, start=mark)
    system.publish(ArmCommand(2, "home", None))
    busy = states.get(lambda s: s.last_id == 2, timeout=10, start=mark)
    assert busy.busy and not busy.last_ok and busy.error == "busy"
    done = states.get(lambda s: not s.busy and s.last_id == 1, timeout=40, start=mark)
    assert done.last_ok, done.error
    assert math.dist(done.ee, GEOMETRY.hover_point(xy)) <= 0.01

    cid = 10
    for cell in picks:
        xy = GRID.center(cell)
        placed = send(system, states, ArmCommand(cid, "place", xy))
        assert placed.last_ok, placed.error
        assert placed.placed is not None and math.dist(placed.placed, xy) <= 0.02, (cell, placed.placed)
        assert not placed.holding
        home = send(system, states, ArmCommand(cid + 1, "home", None))
        assert home.last_ok and home.holding, home.error
        cid += 2

    # A cell the clearance map rules out is refused before the arm moves.
    valid = load_clearance(FrankaArmConfig(mount=MOUNT), TABLE, SCENE, GEOMETRY).valid
    bad = next((i, j) for i in range(TABLE.grid[0]) for j in range(TABLE.grid[1]) if not valid[i, j])
    before = states.items[-1][0]
    refused = send(system, states, ArmCommand(cid, "hover", GRID.center(bad)))
    assert not refused.last_ok and ("unreachable" in (refused.error or "") or "unsafe" in (refused.error or ""))
    assert max(abs(a - b) for a, b in zip(refused.joints.values(), before.joints.values(), strict=True)) < 1e-3


def test_holds_still_while_the_commander_is_gone_and_never_repeats_after_a_restart(
        system: System, tmp_path: Path) -> None:
    states = start(system, tmp_path, free_loopback(), speed=0.1, commander="planner",
                   command_sources=["test", "planner"])
    ready(system, states)
    far = GRID.center(valid_cells()[-1])
    boss = planner(system)
    wait_commander(system, True)
    mark = len(states)
    system.publish(ArmCommand(1, "hover", far))
    first = states.get(lambda s: s.busy and s.last_id == 1, timeout=10, start=mark)
    states.get(lambda s: s.busy and math.dist(s.ee, first.ee) > 0.01, timeout=10, start=mark)  # moving
    boss.close()
    wait_commander(system, False)
    gone = len(states)
    # Skip half a second of braking, then a second of states: busy, the same id, still.
    states.get(start=gone + 30, timeout=10)
    held = states.messages()[gone + 10: gone + 30]
    assert all(s.busy and s.last_id == 1 for s in held)
    assert max(math.dist(s.ee, held[0].ee) for s in held) < 0.002, "the arm moved while the planner was gone"
    back = planner(system)
    try:
        done = states.get(lambda s: not s.busy and s.last_id == 1, timeout=40, start=gone)
        assert done.last_ok, done.error
        assert math.dist(done.ee, GEOMETRY.hover_point(far)) <= 0.01
    finally:
        back.close()

    # Killed and started again, the arm answers a resend of the completed id from its record.
    system.kill("arm")
    system.procs["arm"].wait(timeout=10)
    system.start("arm")
    system.wait_alive("arm", timeout=90)
    mark = len(states)
    system.publish(ArmCommand(1, "hover", far))
    again = states.get(lambda s: s.last_id == 1, timeout=10, start=mark)
    assert again.last_ok and not again.busy
    later = states.get(start=len(states) + 10, timeout=10)
    assert not later.busy and math.dist(later.ee, again.ee) < 0.002


def recover(system: System, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """`placemate arm recover`, the operator's command, as a subprocess over the bus."""
    return subprocess.run([sys.executable, "-m", "placemate.app.cli", "arm", "recover", "--deploy", str(system.path),
                           "--timeout", str(timeout)], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout + 30, start_new_session=True)


def faulted_mid_motion(system: System, states: Inbox[ArmState], cut: signal.Signals) -> ArmState:
    """Start a long hover, send `cut` to the simulator once the arm moves: the hover ends
    with the fault, the state reports it, and a new command is refused with it."""
    far = GRID.center(valid_cells()[-1])
    mark = len(states)
    system.publish(ArmCommand(1, "hover", far))
    first = states.get(lambda s: s.busy and s.last_id == 1, timeout=10, start=mark)
    states.get(lambda s: s.busy and math.dist(s.ee, first.ee) > 0.01, timeout=20, start=mark)  # moving
    system.kill("franka_sim", cut)
    fault = states.get(lambda s: not s.busy and s.last_id == 1, timeout=30, start=mark)
    assert not fault.last_ok and (fault.error or "").startswith("fault: "), fault.error
    assert fault.fault is not None and fault.fault in (fault.error or ""), fault
    # The fault latches: a new motion is refused with it instead of being tried.
    again = send(system, states, ArmCommand(2, "home", None))
    assert not again.last_ok and "arm fault" in (again.error or "") and "placemate arm recover" in (again.error or "")
    assert again.fault == fault.fault
    return again


def moves_again(system: System, states: Inbox[ArmState], cid: int) -> None:
    xy = GRID.center(valid_cells()[0])
    done = send(system, states, ArmCommand(cid, "hover", xy), timeout=60)
    assert done.last_ok and done.fault is None, done.error
    assert math.dist(done.ee, GEOMETRY.hover_point(xy)) <= 0.01


def test_a_link_cut_mid_motion_is_a_fault_until_the_operator_recovers_the_arm(
        system: System, tmp_path: Path) -> None:
    states = start(system, tmp_path, free_loopback())
    ready(system, states)
    # Frozen, the simulator sends no state and answers nothing: to libfranka the link is cut.
    faulted = faulted_mid_motion(system, states, signal.SIGSTOP)
    assert "UDP receive" in (faulted.fault or "") or "Network" in (faulted.fault or ""), faulted.fault
    system.kill("franka_sim", signal.SIGCONT)  # the link is back; the fault stays until the operator acts
    later = states.get(start=len(states) + 10, timeout=10)
    assert later.fault == faulted.fault
    assert system.stats("arm")["faults"] == [faulted.fault]  # what `placemate status` shows
    mark = len(states)
    res = recover(system)
    assert res.returncode == 0 and "recovered" in res.stdout, res.stdout + res.stderr
    assert states.get(lambda s: s.recover_id is not None, start=mark).fault is None
    assert "recovered from" in system.log_tail("arm", 200)
    assert system.stats("arm")["faults"] == []
    moves_again(system, states, 3)


def test_simulator_killed_mid_motion_is_a_fault_recovered_once_it_is_back(system: System, tmp_path: Path) -> None:
    states = start(system, tmp_path, free_loopback(), sim_first=True, connect_timeout=10.0)
    ready(system, states)
    faulted_mid_motion(system, states, signal.SIGKILL)
    system.procs["franka_sim"].wait(timeout=10)
    # Nothing serves the arm: the recovery fails within connect_timeout, saying why.
    res = recover(system)
    assert res.returncode == 1 and "still faulted" in res.stderr, res.stdout + res.stderr
    assert "recovery failed" in res.stderr and "cannot connect to the Franka" in res.stderr, res.stderr
    refused = send(system, states, ArmCommand(3, "home", None))
    assert not refused.last_ok and "arm fault" in (refused.error or "")
    # The simulator is back (a fresh FR3 at its start pose): the recovery connects again.
    system.start("franka_sim")
    system.wait_alive("franka_sim", timeout=60)
    res = recover(system)
    assert res.returncode == 0 and "recovered" in res.stdout, res.stdout + res.stderr
    moves_again(system, states, 4)


def test_a_host_that_does_not_answer_is_a_clear_error(system: System, tmp_path: Path) -> None:
    host = free_loopback()
    start(system, tmp_path, host, sim=False, connect_timeout=3.0)
    arm = system.procs["arm"]
    try:
        code = arm.wait(timeout=30)
    except subprocess.TimeoutExpired:
        pytest.fail("the arm hung on a hostname that does not answer")
    assert code != 0
    log = system.log_tail("arm", 80)
    assert f"hostname {host!r}: cannot connect to the Franka within 3 s" in log, log
