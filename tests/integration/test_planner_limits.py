"""What the robot cannot do, over the bus: the planner with the real arm process (file driver,
the arm's own clearance map). The test plays the person. For a goal the arm cannot reach
the robot says so, hovers at the nearest reachable cell and places there after a yes; a
trial that does not place within `max_steps` is ended by taking the object home; a
`trial/control` under the planner's own name is rejected and counted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placemate.processes.planner.reach import NOTICE
from placemate.runtime.client import Client
from placemate.runtime.config import BusConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import (
    Action,
    ArmCommand,
    Expression,
    Header,
    Pointing,
    Scene,
    TrialControl,
    TrialEvent,
    decode,
    mask_array,
)
from tests.support.harness import System, start_planner_with_file_arm

pytestmark = pytest.mark.timeout(150)

GRID = Grid((1.135, 1.88), (9, 15))


def start(system: System, **planner: object) -> np.ndarray:
    """The arm and the planner; the cells the arm reaches, from the planner's scene."""
    start_planner_with_file_arm(system, system.tmp / "cache", **planner)
    assert system.node is not None
    ((_, data),) = system.node.query(Scene.KEY, timeout=5)
    _, scene = decode(Scene, data)
    assert scene.reachable is not None
    return mask_array(scene.reachable, GRID.shape)


def test_an_unreachable_goal_is_said_and_the_nearest_reachable_cell_placed_after_a_yes(system: System) -> None:
    valid = start(system)
    goal = (6, 8)
    assert not valid[goal]
    nearest = GRID.nearest_valid(valid, goal)
    assert system.node is not None
    node = system.node
    actions = system.inbox(Action)
    events = system.inbox(TrialEvent)

    def point() -> None:
        x, y = GRID.center(goal)
        node.publish(Pointing(arm="right", origin=(1.6, 0.9, 1.3), target=(x + 0.02, y - 0.01), confidence=0.9))

    def answer(msg: Action, _h: Header) -> None:
        # The person wants the goal, and takes the nearest place the robot says it can reach.
        if msg.kind == "hover":
            yes = msg.unreachable == goal
            node.publish(Expression(text="yes" if yes else "no", affirm=yes))

    node.every(0.05, point)
    node.subscribe(Action, answer)
    system.publish(TrialControl(cmd="start", trial=1, config="GY", task="simple"))
    offer = actions.get(lambda a: a.trial == 1 and a.unreachable is not None, timeout=60)
    assert (offer.kind, offer.cell, offer.unreachable, offer.say) == ("hover", nearest, goal, NOTICE)
    assert offer.xy == pytest.approx(GRID.center(nearest))
    end = events.get(lambda e: e.trial == 1 and e.kind != "started", timeout=60)
    assert (end.kind, end.reason) == ("placed", "nearest_reachable"), system.log_tail("planner")
    assert end.xy is not None and math.dist(end.xy, GRID.center(nearest)) < 0.05
    assert end.step <= 15
    place = actions.get(lambda a: a.trial == 1 and a.kind == "place")
    assert (place.cell, place.unreachable, place.step) == (nearest, goal, offer.step + 1)


def test_at_the_step_limit_the_robot_says_so_goes_home_and_aborts(system: System) -> None:
    start(system, max_steps=3)
    actions = system.inbox(Action)
    events = system.inbox(TrialEvent)
    commands = system.inbox(ArmCommand)
    system.publish(TrialControl(cmd="start", trial=2, config="GYR", task="simple"))  # nobody points or speaks
    end = events.get(lambda e: e.trial == 2 and e.kind != "started", timeout=60)
    assert (end.kind, end.reason, end.step, end.xy) == ("aborted", "max_steps", 3, None), system.log_tail("planner")
    steps = [a for a in actions.messages() if a.trial == 2]
    assert [a.step for a in steps] == [0, 1, 2]
    last = steps[-1]
    assert (last.kind, last.cell, last.question) == ("home", None, None)
    assert last.say is not None and "3 steps" in last.say
    assert [c.kind for c in commands.messages()][-1] == "home"


def test_a_trial_control_under_the_planner_s_name_is_rejected_and_counted(system: System) -> None:
    start(system)
    events = system.inbox(TrialEvent)
    bus = BusConfig(connect=tuple(system.deploy["bus"]["connect"]))
    impostor = Client("planner", system.ns, bus)
    try:
        impostor.wait_alive(["planner"])  # its session reaches the planner: the put is not lost
        impostor.publish(TrialControl(cmd="start", trial=3, config="GY", task="simple"))
        stats: dict[str, object] = {}
        for _ in range(100):  # until the planner has counted it (each query waits on its reply)
            stats = system.stats("planner")
            if stats["rejected"]:
                break
        assert stats["rejected"] == {"trial/control from planner": 1}
    finally:
        impostor.close()
    # Under another name the same start runs.
    system.publish(TrialControl(cmd="start", trial=3, config="GY", task="simple"))
    assert events.get(lambda e: e.trial == 3).kind == "started"
    assert len([e for e in events.messages() if e.trial == 3]) == 1
