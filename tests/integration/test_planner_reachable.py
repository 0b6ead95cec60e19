"""The planner takes the cells the arm reaches from the real arm process over the bus (the
arm's `arm/clearance` queryable), waits for it at start-up, sends it on in its `scene`, and
plans only there. The arm (file driver) serves a clearance map edited in its cache, so the
mask can only have come from the arm process."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from placemate.drivers.arm.clearance import clearance_map
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import (
    Action,
    ArmClearance,
    Scene,
    TrialControl,
    decode,
    mask_array,
    mask_bytes,
)
from tests.support.harness import System
from tests.support.person_client import Person

pytestmark = pytest.mark.timeout(120)

GRID = Grid((1.135, 1.88), (9, 15))


def wait_log(path: Path, text: str, timeout: float) -> str:
    """The log once it holds `text` (polled until a deadline)."""
    deadline = time.monotonic() + timeout
    while True:
        log = path.read_text(errors="replace") if path.exists() else ""
        if text in log:
            return log
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path} does not say {text!r} after {timeout} s:\n{log[-2000:]}")
        time.sleep(0.05)


def edited_clearance(cache: Path) -> tuple[np.ndarray, np.ndarray]:
    """The arm's real map (computed into `cache`) and the map the arm will load from there
    instead: the real one without its cells at iy >= 8."""
    real = clearance_map(TableConfig(), SceneConfig(), cache)
    edited = real.copy()
    edited[:, 8:] = False
    (path,) = cache.glob("*.npz")
    with np.load(path) as data:
        arrays = dict(data)
    arrays["valid"] = edited
    np.savez(path, **arrays)
    return real, edited


def test_the_planner_waits_for_the_arm_and_plans_with_its_clearance_map(system: System) -> None:
    cache = system.tmp / "cache"
    real, edited = edited_clearance(cache)
    assert edited.any() and not np.array_equal(real, edited)
    # a cell the real arm reaches that the served map excludes: the person points there
    excluded = [(int(ix), int(iy)) for ix, iy in np.argwhere(real & ~edited)]
    pointed = min(excluded, key=lambda c: math.dist(GRID.center(c), GRID.center((4, 10))))
    system.deploy["processes"]["planner"] = {"step_period": 0.3, "pointing_sources": ["tracking", "test"],
                                             "speech_sources": ["speech", "test"]}
    system.deploy["processes"]["arm"] = {"driver": "file", "time_scale": 20.0, "cache_dir": str(cache),
                                         "path": str(system.tmp / "arm.jsonl")}
    system.start("planner")
    system.open()
    # The planner asks until the arm answers; only then does it start.
    wait_log(system.logs["planner"], "waiting for the arm's clearance map", timeout=30)
    assert not system.alive("planner")
    system.start("arm")
    system.wait_alive("planner", timeout=60)
    log = wait_log(system.logs["planner"], "reachable cells from arm", timeout=5)
    assert f"reachable cells from arm: {int(edited.sum())} of {edited.size}" in log

    assert system.node is not None
    replies = system.node.query(ArmClearance.KEY, timeout=5)
    assert len(replies) == 1
    header, clearance = decode(ArmClearance, replies[0][1])
    assert header.src == "arm" and clearance.shape == GRID.shape
    assert np.array_equal(mask_array(clearance.valid, GRID.shape), edited)
    replies = system.node.query(Scene.KEY, timeout=5)
    assert len(replies) == 1
    _, scene = decode(Scene, replies[0][1])
    assert scene.reachable == mask_bytes(edited)

    # The person points where the served map says the arm cannot go: the hover is elsewhere,
    # at a cell the map allows.
    actions = system.inbox(Action)
    person = Person(system, goal_cell=pointed, pointing_cell=pointed)
    person.pointing.set()
    system.publish(TrialControl(cmd="start", trial=1, config="GY", task="simple"))
    hover = actions.get(lambda a: a.trial == 1 and a.kind != "wait", timeout=60)
    assert hover.kind == "hover" and hover.cell is not None
    assert hover.cell != pointed and edited[hover.cell], (hover.cell, system.log_tail("planner"))
    system.publish(TrialControl(cmd="stop", trial=1, config="GY", task="simple"))
