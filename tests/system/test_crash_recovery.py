"""Crash recovery (issue 10, part 1): the whole robot of deploy/sim.toml under the supervisor;
in each trial one process is killed with SIGKILL in the middle of the trial. The supervisor
restarts it, the trial completes and succeeds, and the time from the kill to the process's
liveliness token coming back is measured and printed."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import statistics
import threading
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from placemate.drivers.arm.clearance import clearance_map
from placemate.runtime.config import ObjectConfig, SceneConfig, TableConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import (
    Action,
    ArmCommand,
    ArmState,
    Expression,
    Goal,
    Pointing,
    Scenario,
    TrialControl,
    TrialEvent,
)
from tests.support.harness import REPO, Inbox, System

pytestmark = pytest.mark.timeout(90)

SPEECH = (REPO / "processes" / "speech" / "main.py").exists()
KILLED = ("planner", "tracking", "speech", "arm", "face")
KILL_TO_SERVING: dict[str, float] = {}


class Liveliness:
    """Every liveliness change the test's node sees, with its arrival time (monotonic)."""

    def __init__(self) -> None:
        self.changes: list[tuple[float, str, bool]] = []
        self.cond = threading.Condition()

    def on_change(self, process: str, alive: bool) -> None:
        with self.cond:
            self.changes.append((time.monotonic(), process, alive))
            self.cond.notify_all()

    def back_after(self, process: str, since: float, timeout: float) -> float:
        """When `process` came back (a token put after it went) after `since`."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while True:
                went = False
                for t, name, alive in self.changes:
                    if name != process or t < since:
                        continue
                    if not alive:
                        went = True
                    elif went:
                        return t
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"{process} not back within {timeout} s of its kill")
                self.cond.wait(left)


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory,
          pytestconfig: pytest.Config) -> Iterator[tuple[System, Liveliness, list[tuple[int, int]]]]:
    tmp = tmp_path_factory.mktemp("crash")
    sim = tomllib.loads((REPO / "deploy" / "sim.toml").read_text())
    for section in ("bus", "robot"):  # the harness gives the system its own port and namespace
        sim.pop(section)
    procs = sim["processes"]
    if not SPEECH:
        procs.pop("speech")
    procs["face"]["port"] = 0
    procs["planner"]["step_period"] = 0.3
    cache = tmp / "cache"
    procs["arm"]["cache_dir"] = str(cache)
    table = TableConfig(size=tuple(sim["table"]["size"]), grid=tuple(sim["table"]["grid"]))
    scene = SceneConfig(objects=tuple(ObjectConfig(o["name"], tuple(o["xy"])) for o in sim["scene"]["objects"]),
                        held=sim["scene"]["held"])
    valid = clearance_map(table, scene, cache)  # computed once here; the arm and planner read it
    system = System(tmp, sim)
    live = Liveliness()
    try:
        system.up()
        system.open()
        assert system.node is not None
        system.node.watch_alive(live.on_change)
        for name in procs:
            system.wait_alive(name, timeout=60)
        yield system, live, [(int(ix), int(iy)) for ix, iy in np.argwhere(valid)]
    finally:
        system.close()
        if KILL_TO_SERVING:  # on the terminal even when output is captured
            times = sorted(KILL_TO_SERVING.values())
            line = ("kill -9 -> serving again (liveliness back): "
                    + ", ".join(f"{n} {t:.2f} s" for n, t in KILL_TO_SERVING.items())
                    + f"; p50 {statistics.median(times):.2f} s, max {times[-1]:.2f} s (target p50 <= 1.5 s)")
            capture = pytestconfig.pluginmanager.getplugin("capturemanager")
            with capture.global_and_fixture_disabled() if capture is not None else contextlib.nullcontext():
                print("\n" + line, flush=True)


def supervised_pid(system: System, name: str) -> int:
    assert system.node is not None
    for _, data in system.node.query("supervisor/status", timeout=5):
        pid = msgpack.unpackb(data, raw=False)[name]["pid"]
        assert isinstance(pid, int), f"{name} has no pid in the supervisor's status"
        return pid
    raise TimeoutError("no reply from the supervisor")


def restarts(system: System, name: str) -> int:
    assert system.node is not None
    for _, data in system.node.query("supervisor/status", timeout=5):
        n: int = msgpack.unpackb(data, raw=False)[name]["restarts"]
        return n
    raise TimeoutError("no reply from the supervisor")


@pytest.mark.parametrize("killed", KILLED)
def test_a_trial_survives_a_kill(robot: tuple[System, Liveliness, list[tuple[int, int]]], killed: str) -> None:
    system, live, reachable = robot
    if killed == "speech" and not SPEECH:
        pytest.skip("processes/speech/main.py does not exist yet: the system runs without speech")
    grid = Grid((1.135, 1.88), (9, 15))
    trial = KILLED.index(killed) + 1
    goal = reachable[(7 * trial) % len(reachable)]
    # Without the tracker's pointing, a G trial cannot end: its restart must be complete.
    config = "GY" if SPEECH and killed != "tracking" else "G"
    # The person points at the goal itself every step (the sim Kinect adds its jitter), so the
    # arm stays up from step to step instead of re-aiming.
    person = {"p_point": 1.0, "point_sigma": 0.0, "p_answer": 1.0, "p_refer": 0.0}
    scenario = Scenario(goals=(Goal(grid.center(goal), 0),), seed=trial, person=person)
    actions = system.inbox(Action)
    events = system.inbox(TrialEvent)
    states = system.inbox(ArmState)
    before = restarts(system, killed)

    commands = system.inbox(ArmCommand)
    pointings = system.inbox(Pointing)
    expressions = system.inbox(Expression)
    system.publish(TrialControl(cmd="start", trial=trial, config=config, task="simple", scenario=scenario))
    # When to kill: the tracker as soon as the person points and speech as soon as the trial
    # starts (each restarted one must learn the trial from the planner to go on), the others
    # once a hover is under way (an arm command in flight; for the arm, while it moves).
    step = 0
    if killed == "tracking":
        pointings.get(timeout=30)
    elif killed == "speech":
        events.get(lambda e: e.trial == trial and e.kind == "started", timeout=30)
    else:
        step = actions.get(lambda a: a.trial == trial and a.kind == "hover", timeout=30).step
    if killed == "arm":
        hover = commands.get(lambda c: c.kind == "hover", timeout=10)
        states.get(lambda s: s.busy and s.last_id == hover.id, timeout=10)
    pid = supervised_pid(system, killed)
    killed_at = time.monotonic()
    os.killpg(pid, signal.SIGKILL)
    back_at = live.back_after(killed, killed_at, timeout=20)
    KILL_TO_SERVING[killed] = back_at - killed_at
    print(f"\n{killed}: killed in step {step}; serving again after {back_at - killed_at:.2f} s")
    back_wall = time.time() - (time.monotonic() - back_at)
    if killed == "tracking":  # the restarted tracker points for the person of this trial
        published_after(pointings, back_wall, timeout=10)
    if killed == "speech":  # the restarted speech answers for the person of this trial
        published_after(expressions, back_wall, timeout=10)

    end = events.get(lambda e: e.trial == trial and e.kind != "started", timeout=60)
    assert end.kind == "placed" and end.xy is not None, system.log_tail("supervisor", 80)
    assert math.dist(end.xy, grid.center(goal)) <= grid.ade, (end, goal)
    assert restarts(system, killed) == before + 1
    if killed == "planner":
        assert system.stats("planner")["resumed"] == 1
        assert any(a.trial == trial and a.step > step for a in actions.messages())
    if killed == "arm":
        # No command ran twice: each id is on the arm's record of completed commands once.
        ids = completed_ids(system.state_dir / "arm-completed.jsonl")
        assert len(ids) == len(set(ids)), ids


def published_after(box: Inbox[Any], wall: float, timeout: float) -> None:
    """Wait for a message of `box` stamped after UNIX time `wall`."""
    deadline = time.monotonic() + timeout
    i = 0
    while True:
        _, header = box.get_with_header(timeout=max(0.0, deadline - time.monotonic()), start=i)
        if header.stamp > wall:
            return
        i += 1


def completed_ids(path: Path) -> list[int]:
    import json

    return [json.loads(line)["id"] for line in path.read_text().splitlines()]
