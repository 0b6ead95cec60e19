"""The planner and the real arm process (file driver) on a real bus, each killed with SIGKILL
mid-trial and started again: the planner resumes its trial from its checkpoint and resends
the command in flight with the same id; the arm answers a completed id from its record and
the planner puts the object back where the trial assumes it. The test plays the person."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from placemate.drivers.arm.clearance import clearance_map
from placemate.processes.planner.checkpoint import FILE as CHECKPOINT
from placemate.processes.planner.checkpoint import Checkpoint, Pending
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, ArmCommand, ArmState, TrialControl, TrialEvent
from tests.support.harness import System
from tests.support.person_client import Person

pytestmark = pytest.mark.timeout(90)

GRID = Grid((1.135, 1.88), (9, 15))


def bring_up(system: System, step_period: float, time_scale: float) -> tuple[int, int]:
    """Planner and file arm sharing a clearance map; returns a reachable goal cell."""
    cache = system.tmp / "cache"
    valid = clearance_map(TableConfig(), SceneConfig(), cache)
    reachable = [(int(ix), int(iy)) for ix, iy in np.argwhere(valid)]
    goal = min(reachable, key=lambda c: math.dist(GRID.center(c), GRID.center((4, 7))))
    system.deploy["processes"]["planner"] = {"step_period": step_period,
                                             "pointing_sources": ["tracking", "test"],
                                             "speech_sources": ["speech", "test"]}
    system.deploy["processes"]["arm"] = {"driver": "file", "time_scale": time_scale,
                                         "cache_dir": str(cache), "path": str(system.tmp / "arm.jsonl")}
    system.start("arm")
    system.start("planner")
    system.open()
    system.wait_alive("arm", timeout=60)
    system.wait_alive("planner", timeout=60)
    return goal


def restart(system: System, name: str) -> None:
    system.kill(name)
    system.wait_alive(name, alive=False, timeout=10)
    system.start(name)
    system.wait_alive(name, timeout=60)


def completed_ids(system: System) -> list[int]:
    path = system.state_dir / "arm-completed.jsonl"
    return [json.loads(line)["id"] for line in path.read_text().splitlines()]


def test_a_restarted_planner_resumes_and_resends_the_command_in_flight(system: System) -> None:
    goal = bring_up(system, step_period=0.3, time_scale=2.0)  # slow motions: a kill catches one
    commands = system.inbox(ArmCommand)
    states = system.inbox(ArmState)
    events = system.inbox(TrialEvent)
    person = Person(system, goal_cell=goal, pointing_cell=goal)
    person.pointing.set()
    system.publish(TrialControl(cmd="start", trial=3, config="GY", task="simple"))
    hover = commands.get(lambda c: c.kind == "hover", timeout=30)
    states.get(lambda s: s.busy and s.last_id == hover.id, timeout=10)
    assert (system.state_dir / CHECKPOINT).exists()
    restart(system, "planner")

    end = events.get(lambda e: e.trial == 3 and e.kind != "started", timeout=60)
    assert end.kind == "placed" and end.xy is not None, system.log_tail("planner")
    assert math.dist(end.xy, GRID.center(goal)) <= GRID.ade
    assert system.stats("planner")["resumed"] == 1
    assert [e.kind for e in events.messages()] == ["started", "placed"]  # one trial, resumed
    # The hover went out again with its id after the restart, and ran once.
    assert sum(c.id == hover.id for c in commands.messages()) >= 2
    ids = completed_ids(system)
    assert len(ids) == len(set(ids)) and hover.id in ids
    assert not (system.state_dir / CHECKPOINT).exists()  # the trial is over


def test_after_an_arm_restart_the_planner_puts_the_object_back_over_the_table(system: System) -> None:
    goal = bring_up(system, step_period=3.5, time_scale=20.0)  # a long window after each hover
    commands = system.inbox(ArmCommand)
    states = system.inbox(ArmState)
    actions = system.inbox(Action)
    events = system.inbox(TrialEvent)
    person = Person(system, goal_cell=goal, pointing_cell=goal)
    person.pointing.set()
    system.publish(TrialControl(cmd="start", trial=4, config="GY", task="simple"))
    hover = commands.get(lambda c: c.kind == "hover", timeout=30)
    done = states.get(lambda s: s.last_id == hover.id and not s.busy, timeout=10)
    assert done.last_ok and done.target is not None
    first = len(commands)
    restart(system, "arm")  # the restarted file arm is at home: the object is not over the table
    again = commands.get(lambda c: c.kind == "hover", timeout=10, start=first)
    assert again.id != hover.id and again.xy is not None and math.dist(again.xy, done.target) < 1e-6
    assert not any(a.step > 0 for a in actions.messages())  # before the step's decision

    end = events.get(lambda e: e.trial == 4 and e.kind != "started", timeout=60)
    assert end.kind == "placed" and end.xy is not None, system.log_tail("planner")
    assert math.dist(end.xy, GRID.center(goal)) <= GRID.ade


@pytest.mark.parametrize("kind", ["stale", "broken"])
def test_an_old_or_broken_checkpoint_is_not_resumed(system: System, kind: str) -> None:
    cp = Checkpoint(TrialControl("start", 9, "GY", "simple"), time.time() - 600, 2,
                    np.full(GRID.n, 1 / GRID.n), None, None, False, Pending(5, "hover", (0.4, 0.9)), 6)
    system.state_dir.mkdir(parents=True)
    path = system.state_dir / CHECKPOINT
    data = cp.to_json()
    if kind == "stale":
        data["written"] = time.time() - 600  # older than resume_within (120 s)
    else:
        data["belief"] = [1.0, 2.0]
    path.write_text(json.dumps(data))
    system.deploy["processes"]["planner"] = {"reachable_only": False}
    system.start("planner")
    system.open()
    system.wait_alive("planner")
    assert system.stats("planner")["trial"] is None and system.stats("planner")["resumed"] == 0
    assert not path.exists()
    words = "not resuming trial 9: its checkpoint is" if kind == "stale" else "belief: expected 135"
    assert words in system.log_tail("planner")
