"""What the robot cannot do, as pure logic over a trial's `TrialCore`: reach everywhere, and
go on for ever.

Reach. Each cell the arm cannot reach has a nearest reachable cell (between centres, in
metres). When the belief's likeliest cell is out of reach, each unreachable cell's mass goes
to its nearest reachable cell; once one reachable cell holds `min_mass` of the belief so,
the robot is that sure it is the nearest it can get to the goal: it says it cannot reach
there and offers that cell (it hovers there), naming as the goal the likeliest of the
cells it is nearest to. (Offering the likeliest cell's own nearest reachable cell follows
a belief that has not yet settled among neighbouring unreachable cells whose nearest
reachable cells differ.) A yes to the hover accepts the offer and the robot places there;
the yes is an acceptance, not evidence that the goal is there, so the step's update leaves
it out. Without an answer the robot asks again; after a no it leaves that goal to the
solver's own hovers for the rest of the trial.

The step limit. A trial that has not placed after `max_steps` steps ends: the last step's
decision is "home" (the robot says so and takes the object home) instead of the solver's,
unless its best guess holds at least `PLACE_FLOOR` of the belief, which it places. Over the
last `PLACE_FALL` of the budget the PLACE precondition falls towards that floor.

Whether the last hover was an offer follows from the committed belief it was decided on,
so it survives a restart from the trial checkpoint (a restarted planner does not keep a
no, and may offer that goal once more). The planner process and the evaluator both step a
trial through `Limits`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from placemate.processes.planner.model import Observation
from placemate.processes.planner.solver import Decision
from placemate.processes.planner.trial import TrialCore
from placemate.runtime.grid import Cell, Grid

NOTICE = "I can't reach there; the nearest I can reach is here."
UNREACHABLE_MIN = 0.6  # the belief mass that makes one reachable cell the nearest to the goal
# Over the last PLACE_FALL of the step budget the PLACE precondition falls linearly from the
# solver's (0.95) to PLACE_FLOOR at the last step; there, a best guess that holds at least
# PLACE_FLOOR of the belief is placed rather than taken home.
PLACE_FALL = 1.0 / 3.0
PLACE_FLOOR = 0.5


@dataclass(frozen=True)
class Offer:
    """The nearest reachable cell `cell` to `goal`, the unreachable cell the belief favours."""

    cell: Cell
    goal: Cell


class Reach:
    def __init__(self, grid: Grid, valid: np.ndarray, min_mass: float) -> None:
        if tuple(valid.shape) != grid.shape:
            raise ValueError(f"valid: expected shape {grid.shape}, got {tuple(valid.shape)}")
        if not valid.any():
            raise ValueError("valid: no cell is reachable")
        if not 0.5 < min_mass <= 1.0:
            raise ValueError(f"unreachable_min: a probability in (0.5, 1], got {min_mass}")
        self.grid = grid
        self.valid = np.asarray(valid, dtype=bool)
        self.unreachable = ~self.valid.ravel()
        self.min_mass = min_mass
        # (n,) each cell's nearest reachable cell, by flat index (a reachable cell's: itself)
        self.nearest = np.array([grid.index(grid.nearest_valid(self.valid, grid.cell(i)))
                                 for i in range(grid.n)])

    def offer(self, belief: np.ndarray) -> Offer | None:
        """The offer a belief calls for, or None while the belief does not concentrate on
        cells the arm cannot reach that have one nearest reachable cell."""
        if self.valid[self.grid.cell(int(np.argmax(belief)))]:
            return None  # the likeliest cell is reachable: the solver goes there itself
        out = np.where(self.unreachable, belief, 0.0)
        mass = np.bincount(self.nearest, weights=out, minlength=self.grid.n)
        cell = int(np.argmax(mass))
        if float(mass[cell]) < self.min_mass * float(belief.sum()):
            return None
        goal = int(np.argmax(np.where(self.nearest == cell, out, -1.0)))
        return Offer(self.grid.cell(cell), self.grid.cell(goal))


class Limits:
    """Steps `core` with the offers of `reach` (None: the arm reaches everywhere) and the
    step limit on top of its solver's decisions."""

    def __init__(self, core: TrialCore, reach: Reach | None, max_steps: int) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1, got {max_steps}")
        self.core = core
        self.reach = reach
        self.max_steps = max_steps
        self.offer = self.offered()  # the last action's offer of the nearest reachable cell
        self.declined: Cell | None = None  # the goal whose offer the person said no to

    def offered(self) -> Offer | None:
        """The offer the last action made: a hover or place at the nearest reachable cell to
        the goal the committed belief (the one it was decided on) holds out of reach."""
        a = self.core.last_action
        if self.reach is None or a is None or a.kind not in ("hover", "place"):
            return None
        offer = self.reach.offer(self.core.belief)
        return offer if offer is not None and offer.cell == a.cell else None

    @property
    def at_limit(self) -> bool:
        """The step limit is reached without a place: the trial ends once the object is home."""
        return not self.core.done and self.core.step_index >= self.max_steps

    def last_action(self) -> Decision | None:
        """The last action as it was decided: a home once the step limit is reached."""
        a = self.core.last_action
        if a is not None and self.at_limit:
            return Decision("home", None, a.value)
        return a

    def step(self, obs: Observation) -> Decision:
        """`core.step(obs)`, then: a yes to the offer places there, a belief that holds the
        goal out of reach makes an offer, and the step limit turns anything but a place into
        "home". The step's offer is then `self.offer`."""
        core = self.core
        last = core.last_action
        answer = core.usable(obs).answer if last is not None and last.kind == "hover" else None
        accepted = self.offer if answer is True else None
        if accepted is not None:
            obs = dataclasses.replace(obs, answer=None)  # an acceptance, not evidence of the goal
        elif self.offer is not None and answer is False:
            self.declined = self.offer.goal  # the solver's own hovers go on from here
        held_before = core.held_xy
        decision = core.step(obs, self.place_min())
        self.offer = accepted if accepted is not None else self._offer_for(core.belief)
        if self.offer is not None:
            decision = self._override(Decision("place" if accepted else "hover", self.offer.cell,
                                               decision.value))
        elif self.at_limit and decision.kind != "place":
            guess = self.best_guess()
            if guess is not None:
                decision = self._override(Decision("place", guess, decision.value))
        if self.at_limit:
            # Nothing is left to answer: no hover for a yes or no to be about.
            core.last_action, core.held_xy = Decision("wait", None, decision.value), held_before
            decision, self.offer = Decision("home", None, decision.value), None
        return decision

    def place_min(self) -> float:
        """The PLACE precondition of the step about to be decided: the solver's until the
        last `PLACE_FALL` of the budget, then falling linearly to `PLACE_FLOOR` at the last
        step. Waiting costs the person's time, and the longer the robot has watched without
        becoming sure, the less another step can add (a profile with no precondition keeps
        none)."""
        base = self.core.solver.place_min
        span = max(1, round(PLACE_FALL * self.max_steps))
        done = self.core.step_index + 1 - (self.max_steps - span)  # of the span, this step included
        return min(base, base - (base - PLACE_FLOOR) * min(1.0, max(0.0, done / span)))

    def best_guess(self) -> Cell | None:
        """At the step limit: the likeliest cell the arm reaches, if it holds at least
        `PLACE_FLOOR` of the belief (more likely right than wrong); None: take it home."""
        core = self.core
        b = core.belief
        valid = core.solver.valid_mask
        best = int(np.argmax(b if valid is None else np.where(valid, b, -1.0)))
        return core.model.grid.cell(best) if b[best] >= PLACE_FLOOR * b.sum() else None

    def _offer_for(self, belief: np.ndarray) -> Offer | None:
        offer = None if self.reach is None else self.reach.offer(belief)
        return None if offer is None or offer.goal == self.declined else offer

    def _override(self, d: Decision) -> Decision:
        """Make `d` (at a cell) the step's decision in place of the solver's."""
        assert d.cell is not None
        self.core.last_action = d
        self.core.held_xy = self.core.model.grid.center(d.cell)
        self.core.done = d.kind == "place"
        return d
