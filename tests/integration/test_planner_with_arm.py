"""The planner driving the real arm process (file driver, motion-model timing, faster than
real time) on a real bus; the test plays the person."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placemate.drivers.arm.clearance import clearance_map
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, ArmCommand, ArmState, TrialControl, TrialEvent
from tests.support.harness import System, start_planner_with_file_arm
from tests.support.person_client import Person

pytestmark = pytest.mark.timeout(120)

GRID = Grid((1.135, 1.88), (9, 15))


def test_planner_hovers_and_places_with_the_arm_process(system: System) -> None:
    cache = system.tmp / "cache"
    # The clearance map the arm and the planner share (computed here, read by both).
    valid = clearance_map(TableConfig(), SceneConfig(), cache)
    reachable = [(int(ix), int(iy)) for ix, iy in np.argwhere(valid)]
    middle = GRID.center((4, 7))
    goal = min(reachable, key=lambda c: math.dist(GRID.center(c), middle))
    start_planner_with_file_arm(system, cache)
    states = system.inbox(ArmState)
    commands = system.inbox(ArmCommand)
    actions = system.inbox(Action)
    events = system.inbox(TrialEvent)
    person = Person(system, goal_cell=goal, pointing_cell=goal)
    person.pointing.set()
    system.publish(TrialControl(cmd="start", trial=1, config="GY", task="simple"))
    end = events.get(lambda e: e.trial == 1 and e.kind != "started", timeout=60)
    assert end.kind == "placed", system.log_tail("planner")
    assert end.xy is not None and math.dist(end.xy, GRID.center(goal)) <= GRID.ade
    hover = actions.get(lambda a: a.kind == "hover")
    assert hover.cell == goal
    kinds = [c.kind for c, _ in commands.items]
    assert kinds[0] == "home" and kinds[-1] == "place" and "hover" in kinds
    # The arm reported every command done, and holds nothing after the place.
    place_id = commands.items[-1][0].id
    done = states.get(lambda s: s.last_id == place_id and not s.busy)
    assert done.last_ok and not done.holding
