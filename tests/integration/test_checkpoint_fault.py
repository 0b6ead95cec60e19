"""The planner where its checkpoint cannot be written, for as long as that lasts (a folder
sits where the temporary file goes; tests/unit/planner/test_checkpoint_disk.py has the
kernel's ENOSPC): the trial still starts and runs, the error is logged once naming the
path and the cause, and the planner's stats report the fault (what `placemate status`
prints under its row)."""

from __future__ import annotations

import time

import pytest

from placemate.runtime.messages import TrialControl, TrialEvent
from tests.support.harness import System

pytestmark = pytest.mark.timeout(90)


def test_an_unwritable_checkpoint_leaves_the_planner_serving_and_reports_the_fault(system: System) -> None:
    (system.state_dir / "planner-trial.json.tmp").mkdir(parents=True)
    system.deploy["processes"]["planner"] = {"step_period": 0.4, "reachable_only": False}
    system.start("planner")
    system.open()
    system.wait_alive("planner")
    events = system.inbox(TrialEvent)
    system.publish(TrialControl(cmd="start", trial=7, config="GYR-HF", task="simple"))
    events.get(lambda e: e.trial == 7 and e.kind == "started", timeout=20)
    # the start's checkpoint is written just after the event goes out: ask until it has failed
    deadline = time.monotonic() + 10
    stats = system.stats("planner")
    while not stats.get("faults") and time.monotonic() < deadline:
        stats = system.stats("planner")
    assert stats["trial"] == 7, stats
    (fault,) = stats["faults"]
    assert "planner-trial.json" in fault and "Is a directory" in fault, fault
    log = system.log_tail("planner")
    assert log.count("cannot save the trial checkpoint") == 1, log
    assert system.alive("planner")
