"""One placement trial as a state machine, shared by the planner process and the evaluator.

Each `step(obs)` applies the belief update for the step's observation (a yes/no refers to
the previous step's hover), plans, and advances the step counter. The configuration
("G", "GY", "GYR", each optionally with "-H" / "-HF") decides which observation kinds count;
the display suffixes do not change the planner.

Under the calibrated profile the trial adapts to the person (`adapt`): its belief is a
`JointBelief` over the pointing hypotheses and the goal, started from the person's
profile, its model carries the person's error rates, and `learned()` is the profile after
the trial. Under `paper` the thesis's model is kept as it is.

Only an answer to a hover tells a person's pointing offset from where the goal is. A person
who has let `SILENT_HOVERS` hovers go by without answering any is taken not to answer (a
replayed recording, a person who only points and speaks): until they do, the trial plans
as a gesture-only trial does, on a second belief with the profile's estimates taken as
known (`adapt.trial_belief`, built then from the trial's steps so far); the joint belief
over the hypotheses goes on beside it for what the trial learns, and is planned on again
from the person's first answer. (On the joint belief alone such a trial stays below the
PLACE precondition for ever: every offset explains the pointings, so no cell holds more
than the prior's spread of them allows.)
"""

from __future__ import annotations

import numpy as np

from placemate.processes.planner.adapt import Evidence, JointBelief, learn, person_model, trial_belief
from placemate.processes.planner.model import Observation, PlacementModel
from placemate.processes.planner.profile import PersonProfile
from placemate.processes.planner.solver import Decision, Solver, SolverConfig
from placemate.runtime.grid import XY, Cell
from placemate.runtime.messages import CONFIGS

SILENT_HOVERS = 4  # hovers left unanswered, none answered: the person is taken not to answer


def kinds_of(config: str) -> str:
    """The observation kinds of a configuration: "GYR-HF" -> "GYR"."""
    if config not in CONFIGS:
        raise ValueError(f"config: must be one of {', '.join(CONFIGS)}; got {config!r}")
    return config.split("-")[0]


class TrialCore:
    def __init__(self, model: PlacementModel, solver_config: SolverConfig, config: str,
                 valid: np.ndarray | None = None, held_xy: XY | None = None,
                 profile: PersonProfile | None = None, adapt: bool = True) -> None:
        self.config = config
        self.kinds = kinds_of(config)
        self.profile = PersonProfile.neutral() if profile is None else profile
        self.joint: JointBelief | None = None
        self.known: JointBelief | None = None  # the profile's offset as known, for the silent
        if adapt and model.config.profile == "calibrated":
            model = person_model(model, self.profile)
            self.joint = trial_belief(model, self.profile, identifiable=self.kinds != "G")
        self.start: np.ndarray | None = None  # the goal belief a resumed trial started from
        self.silent = 0  # hovers left unanswered in this trial
        self.answered = False  # the person answered a hover in this trial
        self.model = model
        self.solver = Solver(model, solver_config, self.kinds, valid)
        self._belief = model.uniform()
        self.trace: list[Evidence] = []  # every step's whole observation, for `learned`
        self.step_index = 0
        self.last_action: Decision | None = None
        self.held_xy = held_xy
        self.done = False

    @property
    def planned(self) -> JointBelief | None:
        """The joint belief the trial plans on (None: not adapting)."""
        return self.joint if self.known is None else self.known

    def silent_person(self) -> bool:
        """The person is taken not to answer: `SILENT_HOVERS` hovers, none answered, in a
        trial whose configuration uses answers."""
        return (self.joint is not None and self.kinds != "G" and not self.answered
                and self.silent >= SILENT_HOVERS)

    @property
    def belief(self) -> np.ndarray:
        """The goal belief (the marginal of the joint one when adapting)."""
        joint = self.planned
        return self._belief if joint is None else joint.marginal

    @belief.setter
    def belief(self, b: np.ndarray) -> None:
        """Set the goal belief (a resumed trial); the hypotheses restart at the profile's."""
        self.model.check_belief(b)
        if self.joint is None:
            self._belief = b
        else:
            self.joint.reset(b)
            self.start, self.known = b, None

    def _replayed(self) -> JointBelief:
        """The belief with the profile's estimates as known after the trial's steps so far."""
        known = trial_belief(self.model, self.profile, identifiable=False)
        if self.start is not None:
            known.reset(self.start)
        for e in self.trace:
            known.update(self.usable(e.obs), e.hovered, e.held_xy)
        return known

    def learned(self) -> PersonProfile:
        """The person's profile after this trial's evidence (the profile itself when not
        adapting, or before any step)."""
        if self.joint is None:
            return self.profile
        return learn(self.profile, self.model, self.trace)

    @property
    def hovered(self) -> Cell | None:
        """The cell of the last step's hover, which a yes/no now answers."""
        a = self.last_action
        return a.cell if a is not None and a.kind == "hover" else None

    def usable(self, obs: Observation) -> Observation:
        """The observation with only the kinds this configuration uses."""
        return Observation(
            pointing=obs.pointing,
            answer=obs.answer if "Y" in self.kinds else None,
            refs=obs.refs if "R" in self.kinds else (),
            pointing_frames=obs.pointing_frames,
        )

    def preview(self, obs: Observation) -> np.ndarray:
        """The belief the step's observation so far would give, without committing it."""
        usable = self.usable(obs)
        answers = usable.answer is not None and self.hovered is not None
        joint = self.joint if answers else self.planned  # as `step` will plan
        if joint is not None:
            out: np.ndarray = joint.posterior(usable, self.hovered, self.held_xy).sum(axis=0)
            return out
        return self.model.update(self._belief, usable, self.hovered, self.held_xy)

    def arm_at(self, xy: XY | None) -> None:
        """Where the arm really holds the object (None: not over the table). After a hover
        the question is about the cell the arm reached, which safer actions may have moved."""
        self.held_xy = xy
        a = self.last_action
        if xy is not None and a is not None and a.kind == "hover":
            self.last_action = Decision("hover", self.model.grid.cell_of(xy), a.value)

    def step(self, obs: Observation, place_min: float | None = None) -> Decision:
        """Update the belief with the step's observation and decide; `place_min`, if given,
        is this step's PLACE precondition (`reach.Limits`' falling threshold)."""
        if self.done:
            raise RuntimeError("the trial is over: the object was placed")
        self.trace.append(Evidence(obs, self.hovered, self.held_xy))
        usable = self.usable(obs)
        if self.hovered is not None:
            self.answered = self.answered or usable.answer is not None
            self.silent += usable.answer is None
        if self.joint is not None:
            self.joint.update(usable, self.hovered, self.held_xy)
            if not self.silent_person():
                self.known = None
            elif self.known is None:
                self.known = self._replayed()
            else:
                self.known.update(usable, self.hovered, self.held_xy)
        else:
            self._belief = self.model.update(self._belief, usable, self.hovered, self.held_xy)
        decision = self.solver.decide(self.belief, self.held_xy, place_min)
        self.last_action = decision
        if decision.cell is not None:
            self.held_xy = self.model.grid.center(decision.cell)
        self.done = decision.kind == "place"
        self.step_index += 1
        return decision
