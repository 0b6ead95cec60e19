"""The trial follower: the step the simulated person is in, from `trial/control` and
`planner/action`, told to a renderer; the trials it ignores."""

from __future__ import annotations

import logging

import pytest

from placemate.drivers.sim.follower import Cue, TrialFollower
from placemate.drivers.sim.person import SimulatedPerson
from placemate.runtime.config import DEFAULT_OBJECTS
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, Goal, Scenario, TrialControl

pytestmark = pytest.mark.timeout(30)

GRID = Grid((1.135, 1.88), (9, 15))
OBJECTS = {o.name: o.xy for o in DEFAULT_OBJECTS}
SCENARIO = Scenario(goals=(Goal((0.4, 0.6), 0),), seed=3, person={})


class Recorder:
    """A renderer that writes down what it is told."""

    def __init__(self) -> None:
        self.told: list[tuple[str, Cue | None]] = []
        self.person: SimulatedPerson | None = None

    def person_step(self, person: SimulatedPerson, cue: Cue) -> None:
        self.person = person
        self.told.append(("step", cue))

    def person_gone(self) -> None:
        self.told.append(("gone", None))


def follower() -> tuple[TrialFollower, Recorder]:
    r = Recorder()
    return TrialFollower(GRID, OBJECTS, r, logging.getLogger("test")), r


def start(trial: int, scenario: Scenario | None = SCENARIO) -> TrialControl:
    return TrialControl("start", trial, "G", "simple", scenario)


def hover(trial: int, step: int, xy: tuple[float, float]) -> Action:
    return Action(trial, step, "hover", GRID.cell_of(xy), xy, "here?")


def test_the_person_enters_step_0_at_the_start_and_k_plus_1_after_the_action_of_step_k() -> None:
    f, r = follower()
    f.on_trial(start(2))
    assert r.told == [("gone", None), ("step", Cue(2, 0, None, None))]
    assert f.person is r.person and f.trial == 2
    assert f.person is not None and f.person.scenario == SCENARIO
    r.told.clear()
    first, second = hover(2, 0, (0.3, 0.4)), Action(2, 1, "wait", None, None, None)
    f.on_action(first)
    f.on_action(second)
    # The held object stays where the last hover put it.
    assert r.told == [("step", Cue(2, 1, first, (0.3, 0.4))), ("step", Cue(2, 2, second, (0.3, 0.4)))]


def test_a_place_ends_the_trial_and_later_actions_are_ignored() -> None:
    f, r = follower()
    f.on_trial(start(2))
    r.told.clear()
    f.on_action(Action(2, 0, "place", (1, 1), (0.2, 0.2), None))
    assert r.told == [("gone", None)] and f.person is None and f.trial is None
    f.on_action(hover(2, 1, (0.3, 0.4)))
    assert r.told == [("gone", None)]


def test_other_trials_cannot_redirect_the_person() -> None:
    f, r = follower()
    f.on_trial(start(2))
    person = f.person
    r.told.clear()
    f.on_action(hover(7, 0, (0.3, 0.4)))  # another trial's action
    f.on_trial(TrialControl("stop", 7, "G", "simple", None))  # another trial's stop
    f.on_trial(start(2))  # a repeated start of the running trial
    assert r.told == [] and f.person is person and f.trial == 2
    f.on_trial(start(3))  # a new trial replaces the running one
    assert r.told == [("gone", None), ("step", Cue(3, 0, None, None))] and f.person is not person


def test_a_stop_or_a_start_without_a_scenario_leaves_no_person(caplog: pytest.LogCaptureFixture) -> None:
    f, r = follower()
    f.on_trial(start(2))
    f.on_trial(TrialControl("stop", 2, "G", "simple", None))
    assert f.person is None and f.trial is None and r.told[-1] == ("gone", None)
    r.told.clear()
    with caplog.at_level(logging.WARNING):
        f.on_trial(start(4, None))
    assert r.told == [("gone", None)] and f.person is None
    assert "trial 4 has no scenario" in caplog.text


def test_a_repeated_action_changes_nothing_but_a_late_joiner_follows_it() -> None:
    """The planner repeats the trial's start and last action for a process that joins
    mid-trial; a follower that has answered them already must not answer twice."""
    f, r = follower()
    f.on_trial(start(2))
    first = hover(2, 0, (0.3, 0.4))
    f.on_action(first)
    r.told.clear()
    f.on_trial(start(2))
    f.on_action(first)
    assert r.told == []
    late, rl = follower()
    late.on_trial(start(2))
    late.on_action(first)
    assert rl.told[-1] == ("step", Cue(2, 1, first, (0.3, 0.4)))
