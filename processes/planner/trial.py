"""One placement trial as a state machine, shared by the planner process and the evaluator.

Each `step(obs)` applies the belief update for the step's observation (a yes/no refers to
the previous step's hover), plans, and advances the step counter. The configuration
("G", "GY", "GYR", each optionally with "-H" / "-HF") decides which observation kinds count;
the display suffixes do not change the planner.
"""

from __future__ import annotations

import numpy as np

from placemate.processes.planner.model import Observation, PlacementModel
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
                 valid: np.ndarray | None = None, held_xy: XY | None = None) -> None:
        self.model = model
        self.config = config
        self.kinds = kinds_of(config)
        self.solver = Solver(model, solver_config, self.kinds, valid)
        self.belief = model.uniform()
        self.step_index = 0
        self.last_action: Decision | None = None
        self.held_xy = held_xy
        self.done = False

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
        return self.model.update(self.belief, self.usable(obs), self.hovered, self.held_xy)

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
        self.belief = self.model.update(self.belief, self.usable(obs), self.hovered, self.held_xy)
        decision = self.solver.decide(self.belief, self.held_xy)
        self.last_action = decision
        if decision.cell is not None:
            self.held_xy = self.model.grid.center(decision.cell)
        self.done = decision.kind == "place"
        self.step_index += 1
        return decision
