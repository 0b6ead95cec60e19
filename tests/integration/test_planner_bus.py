"""The planner process on a real bus. The test plays the person (pointing, yes/no) and the
arm (it answers every arm command with an idle arm state at the commanded point)."""

from __future__ import annotations

import time
from typing import Any

import pytest

from placemate.runtime.grid import Grid
from placemate.runtime.messages import (
    Action,
    ArmCommand,
    ArmState,
    Belief,
    Expression,
    Header,
    Pointing,
    Scene,
    TrialControl,
    TrialEvent,
    decode,
)
from tests.support.harness import System
from tests.support.person_client import Person

pytestmark = pytest.mark.timeout(90)

GRID = Grid((1.135, 1.88), (9, 15))
HOME = (0.384, 1.769, 0.119)


def play_arm(system: System) -> None:
    """Answer each arm command at once: idle, done, the object held at the commanded point."""
    assert system.node is not None
    node = system.node

    def on_command(cmd: ArmCommand, header: Header) -> None:
        ee = HOME if cmd.xy is None else (cmd.xy[0], cmd.xy[1], 0.15)
        node.publish(ArmState(joints={}, ee=ee, holding=cmd.kind != "place", busy=False,
                              last_id=cmd.id, last_ok=True, error=None))

    node.subscribe(ArmCommand, on_command)


TEST_SOURCES = {"pointing_sources": ["tracking", "test"], "speech_sources": ["speech", "test"],
                "arm_sources": ["arm", "test"]}


def start_planner(system: System, **options: Any) -> None:
    # The test's arm reaches every cell, so the planner need not ask the clearance map.
    # The test plays the tracker, the speech process and the arm, publishing as "test".
    system.deploy["processes"]["planner"] = {"step_period": 0.4, "horizon": 2, "width": 8,
                                             "reachable_only": False, **TEST_SOURCES, **options}
    system.start("planner")
    system.open()
    system.wait_alive("planner")


def test_pointing_and_yes_hover_then_place_there(system: System) -> None:
    start_planner(system)
    actions = system.inbox(Action)
    beliefs = system.inbox(Belief)
    events = system.inbox(TrialEvent)
    goal = (3, 10)
    person = Person(system, goal_cell=goal, pointing_cell=goal)
    play_arm(system)
    person.pointing.set()
    system.publish(TrialControl(cmd="start", trial=7, config="GY", task="simple"))
    assert events.get(lambda e: e.trial == 7 and e.kind == "started").step == 0
    hover = actions.get(lambda a: a.trial == 7 and a.kind != "wait", timeout=30)
    assert (hover.kind, hover.cell) == ("hover", goal)
    placed = events.get(lambda e: e.trial == 7 and e.kind != "started", timeout=30)
    assert placed.kind == "placed"
    assert placed.xy == pytest.approx(GRID.center(goal))
    assert placed.duration > 0 and placed.step >= 2
    place = actions.get(lambda a: a.kind == "place")
    assert place.cell == goal and place.trial == 7
    # While the person pointed, previews (uncommitted) came before the first commitment,
    # and the committed belief behind the place has its peak at the goal.
    first_commit = next(i for i, (b, _) in enumerate(beliefs.items) if b.committed)
    assert any(not b.committed and b.argmax == goal for b, _ in beliefs.items[:first_commit])
    final = beliefs.get(lambda b: b.committed and b.step == place.step)
    assert final.argmax == goal and final.p_max > 0.9 and final.confusion < 30


def test_no_moves_the_next_hover_elsewhere_and_stop_aborts(system: System) -> None:
    start_planner(system)
    actions = system.inbox(Action)
    events = system.inbox(TrialEvent)
    commands = system.inbox(ArmCommand)
    wrong = (5, 4)
    person = Person(system, goal_cell=(1, 12), pointing_cell=wrong)
    play_arm(system)
    person.pointing.set()
    system.publish(TrialControl(cmd="start", trial=3, config="GYR-HF", task="simple"))
    first = actions.get(lambda a: a.kind == "hover", timeout=30)
    assert first.cell == wrong
    person.pointing.clear()  # the person only says "no" now
    second = actions.get(lambda a: a.kind == "hover" and a.step > first.step, timeout=30)
    assert second.cell != wrong
    system.publish(TrialControl(cmd="stop", trial=3, config="GYR-HF", task="simple"))
    aborted = events.get(lambda e: e.trial == 3 and e.kind != "started", timeout=10)
    assert aborted.kind == "aborted"
    kinds = [c.kind for c, _ in commands.items]
    assert kinds[0] == "home" and "hover" in kinds


def test_scene_queryable_and_ignored_messages_are_counted(system: System) -> None:
    start_planner(system)
    scenes = system.inbox(Scene)
    assert system.node is not None
    replies = system.node.query("scene", timeout=5)
    assert replies, "no reply from the planner's scene queryable"
    _, scene = decode(Scene, replies[0][1])
    assert scene.grid == (9, 15) and scene.size == pytest.approx((1.135, 1.88))
    assert [o.name for o in scene.objects] == ["bowl", "fork", "spoon", "cup"]
    # Outside a trial: pointing, speech and a stop are ignored (and counted), nothing moves.
    commands = system.inbox(ArmCommand)
    system.publish(Pointing(arm="left", origin=(1.6, 0.9, 1.3), target=(0.5, 0.5), confidence=1.0))
    system.publish(Expression(text="yes", affirm=True))
    system.publish(TrialControl(cmd="stop", trial=42, config="G", task="simple"))
    # A start after them is handled after them (one publisher, in order).
    events = system.inbox(TrialEvent)
    system.publish(TrialControl(cmd="start", trial=43, config="G", task="simple"))
    events.get(lambda e: e.trial == 43 and e.kind == "started")
    stats = system.stats("planner")
    ignored = stats["ignored"]
    assert ignored["pointing outside a trial"] == 1
    assert ignored["expression outside a trial"] == 1
    assert ignored["stop outside a trial"] == 1
    system.publish(TrialControl(cmd="stop", trial=99, config="G", task="simple"))
    system.publish(TrialControl(cmd="start", trial=43, config="G", task="simple"))
    # No arm answers here, so the start's `home` is sent again with the same id (a command
    # put before zenoh routed it would be lost); the wrong stop and repeated start send nothing.
    home = commands.get(lambda c: c.kind == "home")
    again = commands.get(lambda c: True, start=1, timeout=5)
    assert (again.kind, again.id) == ("home", home.id)
    system.publish(TrialControl(cmd="stop", trial=43, config="G", task="simple"))
    events.get(lambda e: e.trial == 43 and e.kind == "aborted")
    stats = system.stats("planner")
    assert stats["ignored"]["stop for another trial"] == 1
    assert stats["ignored"]["start of the trial already running"] == 1
    sent = [c for c, _ in commands.items]
    assert sent[-1].kind == "stop"
    assert all((c.kind, c.id) == ("home", home.id) for c in sent[:-1])
    assert len(scenes) >= 1


def test_inputs_from_other_publishers_and_off_table_pointing_change_nothing(system: System) -> None:
    """Only the tracker may point, only the speech process may speak, only the arm may
    report the arm: anyone else's messages are rejected and counted. A pointing off the
    table is ignored and counted too. The belief stays uniform through all of it."""
    system.deploy["processes"]["planner"] = {"step_period": 0.4, "reachable_only": False,
                                             "pointing_sources": ["tracking", "test"],
                                             "arm_sources": ["arm", "test"]}
    system.start("planner")
    system.open()
    system.wait_alive("planner")
    play_arm(system)
    beliefs = system.inbox(Belief)
    system.publish(TrialControl(cmd="start", trial=1, config="GY", task="simple"))
    beliefs.get(lambda b: b.trial == 1)
    for _ in range(5):
        system.publish(Pointing(arm="right", origin=(1.5, 0.9, 0.5), target=(5.0, -3.0), confidence=1.0))
        system.publish(Expression(text="yes", affirm=True, refs=()))  # "test" is no speech process
    marker = Pointing(arm="right", origin=(1.5, 0.9, 0.5), target=(-0.5, 0.5), confidence=1.0)
    system.publish(marker)
    deadline = time.monotonic() + 10
    while True:
        stats = system.stats("planner")
        if stats["ignored"].get("pointing off the table", 0) >= 6:
            break
        assert time.monotonic() < deadline, stats
        time.sleep(0.05)  # polling the planner's counters
    assert stats["rejected"].get("language/expression from test", 0) == 5
    committed = beliefs.get(lambda b: b.trial == 1 and b.committed, timeout=10)
    assert committed.p_max == pytest.approx(1 / 135, rel=1e-3)
    # A pointing within pointing_margin (0.15 m) of the table is the spread of an aim at an
    # edge cell: it counts, for that edge cell.
    edge = (0, 7)
    start = len(beliefs)
    system.publish(Pointing(arm="right", origin=(1.5, 0.9, 0.5), target=(-0.10, GRID.center(edge)[1]),
                            confidence=1.0))
    assert beliefs.get(lambda b: b.trial == 1 and b.argmax == edge, timeout=10, start=start).p_max > 1 / 135
