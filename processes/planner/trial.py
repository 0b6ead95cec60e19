"""One placement trial as a state machine, shared by the planner process and the evaluator.

Each `step(obs)` applies the belief update for the step's observation (a yes/no refers to
the previous step's hover), plans, and advances the step counter. The configuration
("G", "GY", "GYR", each optionally with "-H" / "-HF") decides which observation kinds count;
the display suffixes do not change the planner.

Under the calibrated profile the trial adapts to the person (`adapt`): its belief is a
`JointBelief` over the pointing hypotheses and the goal, started from the person's
profile, its model carries the person's error rates, and `learned()` is the profile after
the trial. Under `paper` the thesis's model is kept as it is.
"""

from __future__ import annotations

import numpy as np

from placemate.processes.planner.adapt import Evidence, JointBelief, learn, person_model, trial_belief
from placemate.processes.planner.model import Observation, PlacementModel
from placemate.processes.planner.profile import PersonProfile
from placemate.processes.planner.solver import Decision, Solver, SolverConfig
from placemate.runtime.grid import XY, Cell
from placemate.runtime.messages import CONFIGS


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
        if adapt and model.config.profile == "calibrated":
            model = person_model(model, self.profile)
            self.joint = trial_belief(model, self.profile, identifiable=self.kinds != "G")
        self.model = model
        self.solver = Solver(model, solver_config, self.kinds, valid)
        self._belief = model.uniform()
        self.trace: list[Evidence] = []  # every step's whole observation, for `learned`
        self.step_index = 0
        self.last_action: Decision | None = None
        self.held_xy = held_xy
        self.done = False

    @property
    def belief(self) -> np.ndarray:
        """The goal belief (the marginal of the joint one when adapting)."""
        return self._belief if self.joint is None else self.joint.marginal

    @belief.setter
    def belief(self, b: np.ndarray) -> None:
        """Set the goal belief (a resumed trial); the hypotheses restart at the profile's."""
        self.model.check_belief(b)
        if self.joint is None:
            self._belief = b
        else:
            self.joint.reset(b)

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
        if self.joint is not None:
            out: np.ndarray = self.joint.posterior(self.usable(obs), self.hovered,
                                                   self.held_xy).sum(axis=0)
            return out
        return self.model.update(self._belief, self.usable(obs), self.hovered, self.held_xy)

    def arm_at(self, xy: XY | None) -> None:
        """Where the arm really holds the object (None: not over the table). After a hover
        the question is about the cell the arm reached, which safer actions may have moved."""
        self.held_xy = xy
        a = self.last_action
        if xy is not None and a is not None and a.kind == "hover":
            self.last_action = Decision("hover", self.model.grid.cell_of(xy), a.value)

    def step(self, obs: Observation) -> Decision:
        if self.done:
            raise RuntimeError("the trial is over: the object was placed")
        self.trace.append(Evidence(obs, self.hovered, self.held_xy))
        if self.joint is not None:
            self.joint.update(self.usable(obs), self.hovered, self.held_xy)
        else:
            self._belief = self.model.update(self._belief, self.usable(obs), self.hovered,
                                             self.held_xy)
        decision = self.solver.decide(self.belief, self.held_xy)
        self.last_action = decision
        if decision.cell is not None:
            self.held_xy = self.model.grid.center(decision.cell)
        self.done = decision.kind == "place"
        self.step_index += 1
        return decision
