"""Following the trial for the simulated person: the one protocol of the sim drivers that
render the person (`PersonDriven`: the Kinect's skeleton, the speech driver's replies) and
the one follower that keeps a `SimulatedPerson` in step with the trial from `trial/control`
and `planner/action` (`TrialFollower`).

The step in force follows the planner: step 0 from the trial's start, step k + 1 after the
action of step k (the person answers the robot's last action). Like the planner, a stop
ends only the trial it names and a repeated start of the running trial, or a repeated
action, changes nothing (neither may redirect the person mid-trial, and the planner repeats
them for processes that join mid-trial); a place or a stop ends the trial.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from placemate.drivers.sim.person import SimulatedPerson
from placemate.runtime.grid import XY, Grid
from placemate.runtime.messages import Action, TrialControl


@dataclass(frozen=True)
class Cue:
    """A step the person has entered: its trial and step, the robot action it answers (None
    at the trial's start) and where the held object is (the last hover's point, None before
    the first)."""

    trial: int
    step: int
    action: Action | None
    held_xy: XY | None


class PersonDriven(Protocol):
    """A sim driver that renders the simulated person. The follower calls it on the thread
    that feeds the follower, under whatever lock that caller holds."""

    def person_step(self, person: SimulatedPerson, cue: Cue) -> None:
        """The person has entered `cue.step`: show what it does in that step."""

    def person_gone(self) -> None:
        """The trial ended (or another begins): the person rests; drop what is pending."""


class TrialFollower:
    """Keeps a `SimulatedPerson` in step with the trial and tells `renderer` each step.
    Not thread-safe: the renderer calls `on_trial` and `on_action` under its own lock and
    reads `person` and `trial` under it."""

    def __init__(self, grid: Grid, objects: Mapping[str, Sequence[float]], renderer: PersonDriven,
                 log: logging.Logger) -> None:
        self.grid = grid
        self.objects = dict(objects)
        self.renderer = renderer
        self.log = log
        self.person: SimulatedPerson | None = None
        self.trial: int | None = None
        self.held_xy: XY | None = None
        self.step = 0  # the step the person is in

    def on_trial(self, control: TrialControl) -> None:
        if control.cmd == "stop" and control.trial != self.trial:
            return
        if control.cmd == "start" and control.trial == self.trial:
            return
        self._end()
        if control.cmd == "stop":
            return
        if control.scenario is None:
            self.log.warning("trial %d has no scenario: the simulated person takes no part", control.trial)
            return
        self.person = SimulatedPerson(control.scenario, self.objects, self.grid)
        self.trial = control.trial
        self.step = 0
        self.renderer.person_step(self.person, Cue(control.trial, 0, None, None))

    def on_action(self, action: Action) -> None:
        if self.person is None or action.trial != self.trial:
            return
        if action.kind == "place":
            self._end()
            return
        if action.step + 1 <= self.step:
            return  # re-announced for a process that joined late: this person has answered it
        self.step = action.step + 1
        if action.kind == "hover" and action.xy is not None:
            self.held_xy = action.xy
        self.renderer.person_step(self.person, Cue(action.trial, action.step + 1, action, self.held_xy))

    def _end(self) -> None:
        self.person, self.trial, self.held_xy = None, None, None
        self.renderer.person_gone()
