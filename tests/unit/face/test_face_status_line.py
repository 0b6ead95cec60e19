"""The face's status line says what the robot says: that it cannot reach there, that it
gives up at the step limit, and why a trial ended when not at the goal (no bus)."""

from __future__ import annotations

import pytest

from placemate.processes.face.compose import caption
from placemate.processes.face.state import DisplayState
from placemate.processes.planner.reach import NOTICE
from placemate.runtime.messages import Action, TrialControl, TrialEvent
from tests.support.beliefs import scene

pytestmark = pytest.mark.timeout(30)


def test_the_status_line_carries_the_robots_words_and_the_end_s_reason() -> None:
    state = DisplayState(scene())
    state.on_control(TrialControl(cmd="start", trial=2, config="GY-HF", task="simple"))
    offer = Action(trial=2, step=1, kind="hover", cell=(3, 7), xy=(0.44, 0.94),
                   question="Should I put the box here?", say=NOTICE, unreachable=(6, 7))
    assert state.on_action(offer)
    line = caption(state)
    assert "hover [3, 7]" in line and f'"{NOTICE} Should I put the box here?"' in line
    assert state.status()["say"] == NOTICE
    state.on_event(TrialEvent(trial=2, kind="placed", step=2, xy=(0.44, 0.94), duration=3.0,
                              reason="nearest_reachable"))
    assert caption(state).endswith("(nearest reachable)") and state.status()["reason"] == "nearest_reachable"
    state.on_event(TrialEvent(trial=2, kind="placed", step=2, xy=(0.44, 0.94), duration=3.0, reason="goal"))
    assert "(" not in caption(state).split('"')[-1]  # a place at the goal needs no word
    state.on_control(TrialControl(cmd="start", trial=3, config="GY-HF", task="simple"))
    assert state.say is None and state.reason is None
