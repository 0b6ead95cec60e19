"""A supervisor killed with SIGKILL mid-trial and started again on the same deploy file:
the new planner finds the trial in the state folder (stable per deploy file and robot, not
per run), resumes it, tells the new tracking and speech processes (and the simulated person
in them) about it, and the trial completes at the goal."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from placemate.app.trials import SYSTEM_PROCESSES
from placemate.drivers.arm.clearance import clearance_map
from placemate.runtime.config import load_deploy
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, Expression, Goal, Pointing, Scenario, TrialControl, TrialEvent
from tests.support.harness import System, robot_deploy
from tests.system.test_shutdown import pids, wait_gone

pytestmark = pytest.mark.timeout(240)

GRID = Grid((1.135, 1.88), (9, 15))
# The person points at the goal every step and answers every hover, so the trial's course
# after the restart depends only on the resumed belief.
PERSON = {"p_point": 1.0, "point_sigma": 0.0, "p_answer": 1.0, "p_refer": 0.0}


def up(s: System) -> None:
    s.up()
    s.open()
    for name in SYSTEM_PROCESSES:
        s.wait_alive(name, timeout=90)


def test_a_restarted_supervisor_resumes_the_trial_and_it_completes(tmp_path: Path) -> None:
    deploy = robot_deploy(arm={"driver": "file", "time_scale": 20.0, "cache_dir": str(tmp_path / "cache")},
                          planner={"step_period": 1.0})
    s = System(tmp_path, deploy)
    del s.deploy["processes"]["face"]
    d = load_deploy(s.write())
    reachable = np.argwhere(clearance_map(d.table, d.scene, tmp_path / "cache"))
    goal = GRID.center(tuple(int(i) for i in reachable[len(reachable) // 2]))
    try:
        up(s)
        first = pids(s)
        actions = s.inbox(Action)
        events = s.inbox(TrialEvent)
        scenario = Scenario(goals=(Goal(goal, 0),), seed=4, person=PERSON)
        s.publish(TrialControl(cmd="start", trial=7, config="GY", task="simple", scenario=scenario))
        events.get(lambda e: e.trial == 7 and e.kind == "started", timeout=30)
        hover = actions.get(lambda a: a.trial == 7 and a.kind == "hover", timeout=30)

        s.procs["supervisor"].kill()
        wait_gone(first)
        assert s.client is not None
        s.client.close()
        s.client = s.node = None

        up(s)
        assert set(pids(s).values()).isdisjoint(first.values())
        events = s.inbox(TrialEvent)
        pointings = s.inbox(Pointing)
        expressions = s.inbox(Expression)
        end = events.get(lambda e: e.trial == 7 and e.kind != "started", timeout=90)
        assert end.kind == "placed" and end.xy is not None, s.log_tail("supervisor", 120)
        assert math.dist(end.xy, goal) <= GRID.ade, end
        assert s.stats("planner")["resumed"] == 1
        # The new tracking and speech took part: they heard of the trial from the planner.
        assert pointings.messages() and expressions.messages()
        assert end.step > hover.step
    finally:
        s.close()
