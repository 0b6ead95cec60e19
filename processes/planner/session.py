"""One trial of the planner process as pure logic: start, observations, steps, the arm's
reports, the end, the checkpoint and the resume from it, and the pacing of belief previews.

A `TrialSession` drives `TrialCore` (the belief and the solver) and the planner's `ArmLink`
(the command in flight), and steps the core through `reach.Limits`: what the arm cannot
reach (the offer of the nearest reachable cell) and the step limit.

Nothing here publishes, sets timers or touches files; time comes from the injected clocks of
`Setup`. The bus adapter (`main.py`) turns what the methods return into messages, timers and
the checkpoint file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from placemate.processes.planner.arm_link import ArmLink, Done
from placemate.processes.planner.checkpoint import Checkpoint
from placemate.processes.planner.model import PlacementModel
from placemate.processes.planner.profile import PersonProfile
from placemate.processes.planner.reach import NOTICE, Limits, Offer, Reach
from placemate.processes.planner.solver import Decision, SolverConfig
from placemate.processes.planner.trial import TrialCore
from placemate.processes.planner.window import StepWindow
from placemate.runtime.belief import confusion_degree, entropy
from placemate.runtime.grid import XY, Grid
from placemate.runtime.messages import Action, ArmState, Belief, Ref, TrialControl

ARM_AT_TOLERANCE = 0.05  # m: the arm holds the object where the trial assumes it
PREVIEW_MIN_GAP = 0.002  # s: at most one observation-driven preview per this interval


@dataclass(frozen=True)
class Setup:
    """What every trial of one planner shares."""

    model: PlacementModel
    solver_config: Callable[[int], SolverConfig]  # per trial number
    valid: np.ndarray | None  # the cells the arm reaches (HOVER/PLACE only there), or None: all
    pointing_margin: float  # m: how far off the table a pointing still counts
    held: str  # the held object's name (for the questions)
    clock: Callable[[], float]  # monotonic seconds
    wall: Callable[[], float]  # UNIX seconds
    max_steps: int = 150  # a trial not placed after this many steps ends (aborted, reason max_steps)
    reach: Reach | None = None  # when to offer the nearest reachable cell; None: never
    adapt: bool = True  # learn the person (their pointing, answers, references): `docs/planner.md`

    @property
    def grid(self) -> Grid:
        return self.model.grid


@dataclass(frozen=True)
class Step:
    """A committed step: its index, the decision (a "home" at the step limit), the belief it
    ends with, and the offer a hover or place at the nearest reachable cell makes."""

    index: int
    decision: Decision
    belief: np.ndarray
    offer: Offer | None = None

    @property
    def moves(self) -> bool:
        """The decision sends the arm somewhere (a hover, a place or home)."""
        return self.decision.kind != "wait"


@dataclass(frozen=True)
class End:
    """How the trial ended: "placed" (at xy) or "aborted", and why (`TrialEvent.reason`)."""

    kind: str
    xy: XY | None
    reason: str


def held_xy(state: ArmState, grid: Grid) -> XY | None:
    """The held object's table xy, if the arm holds it over the table."""
    x, y = state.ee[0], state.ee[1]
    if not state.holding or not (0 <= x <= grid.size[0] and 0 <= y <= grid.size[1]):
        return None
    return (x, y)


def belief_message(trial: int, step: int, grid: Grid, b: np.ndarray, committed: bool) -> Belief:
    i = int(np.argmax(b))
    return Belief(
        trial=trial,
        step=step,
        shape=grid.shape,
        probs=b.astype("<f4").tobytes(),
        argmax=grid.cell(i),
        p_max=float(min(1.0, b[i])),
        entropy=entropy(b),
        confusion=confusion_degree(b),
        committed=committed,
    )


def action_message(trial: int, step: int, grid: Grid, d: Decision, held: str,
                   offer: Offer | None = None) -> Action:
    xy = None if d.cell is None else grid.center(d.cell)
    question = {"hover": f"Should I put the {held} here?",
                "wait": f"Where should I put the {held}?"}.get(d.kind)
    say = None
    if offer is not None and d.kind == "hover":
        say = NOTICE
    elif d.kind == "home":
        say = f"After {step + 1} steps I still cannot tell where you want the {held}; I am taking it back."
    return Action(trial=trial, step=step, kind=d.kind, cell=d.cell, xy=xy, question=question, say=say,
                  unreachable=None if offer is None else offer.goal)


class TrialSession:
    """The running trial. Its arm commands go through `link`: a command the session assigns
    is outstanding there, and goes out when the adapter sends it (after the checkpoint)."""

    def __init__(self, setup: Setup, control: TrialControl, core: TrialCore, link: ArmLink,
                 started: float, started_wall: float) -> None:
        self.setup = setup
        self.control = control  # the trial's start (for the checkpoint and for late joiners)
        self.core = core
        self.link = link
        self.started = started  # monotonic
        self.started_wall = started_wall  # UNIX time, kept across planner restarts
        self.window = StepWindow()
        self._preview = core.belief
        self._dirty = True  # the preview needs recomputing
        self.check_arm = False  # the arm is back from a restart: check it holds the object where assumed
        self.limits = Limits(core, setup.reach, setup.max_steps)

    @classmethod
    def begin(cls, setup: Setup, control: TrialControl, link: ArmLink,
              held: XY | None, profile: PersonProfile | None = None) -> TrialSession:
        """A new trial (`trial/control start`): a uniform belief, the person's profile (None:
        the neutral prior); the arm is to go home."""
        core = TrialCore(setup.model, setup.solver_config(control.trial), control.config,
                         setup.valid, held, profile, adapt=setup.adapt)
        session = cls(setup, control, core, link, setup.clock(), setup.wall())
        session.command("home", None)
        return session

    @classmethod
    def resume(cls, setup: Setup, cp: Checkpoint, link: ArmLink,
               profile: PersonProfile | None = None) -> TrialSession:
        """Go on with a checkpoint's trial: its belief, step and start time, and its command
        in flight outstanding again (the adapter resends it, or opens the step's window); the
        person's profile restarts the pointing hypotheses (the checkpoint has the goal belief)."""
        core = TrialCore(setup.model, setup.solver_config(cp.control.trial), cp.control.config,
                         setup.valid, cp.held_xy, profile, adapt=setup.adapt)
        core.belief, core.step_index, core.last_action, core.done = (cp.belief, cp.step,
                                                                      cp.last_action, cp.done)
        elapsed = max(0.0, setup.wall() - cp.started)
        link.restore(cp.pending, cp.next_id)
        return cls(setup, cp.control, core, link, setup.clock() - elapsed, cp.started)

    @property
    def trial(self) -> int:
        return self.control.trial

    @property
    def step_index(self) -> int:
        return self.core.step_index

    def duration(self) -> float:
        return self.setup.clock() - self.started

    @property
    def offer(self) -> Offer | None:
        """The last action's offer of the nearest reachable cell, if it made one."""
        return self.limits.offer

    def last_action(self) -> Decision | None:
        """The last action as it was published: a home once the step limit is reached."""
        return self.limits.last_action()

    def checkpoint(self) -> Checkpoint:
        """What a restarted planner needs to go on with this trial (the adapter saves it)."""
        c = self.core
        return Checkpoint(control=self.control, started=self.started_wall, step=c.step_index,
                          belief=c.belief, last_action=c.last_action, held_xy=c.held_xy,
                          done=c.done, pending=self.link.pending, next_id=self.link.next_id)

    # --- observations ---

    def add_pointing(self, target: XY) -> bool:
        """Take a pointing into the step's window; False (and ignored) if it is farther off
        the table than `pointing_margin`."""
        x, y = target
        m = self.setup.pointing_margin
        size = self.setup.grid.size
        if not (-m <= x <= size[0] + m and -m <= y <= size[1] + m):
            return False
        self.window.add_pointing(target)
        self._dirty = True
        return True

    def add_expression(self, affirm: bool | None, refs: tuple[Ref, ...]) -> None:
        self.window.add_expression(affirm, refs)
        self._dirty = True

    def preview(self) -> np.ndarray:
        """The belief the open window's observations so far give (recomputed only after new ones)."""
        if self._dirty:
            self._preview = (self.core.preview(self.window.observation()) if not self.window.empty
                             else self.core.belief)
            self._dirty = False
        return self._preview

    # --- steps and the arm ---

    def command(self, kind: str, xy: XY | None) -> None:
        """Make `kind` at `xy` the outstanding arm command (the adapter checkpoints, then sends it)."""
        self.link.assign(kind, xy)
        self.check_arm = False  # the new command puts the arm where the trial wants it

    def step(self) -> Step:
        """Close the step's window: update, plan, commit; a hover, place or home becomes the
        outstanding arm command. A yes to an offer places there; a belief that holds the goal
        out of reach makes an offer; the step limit takes the object home."""
        obs = self.window.observation()
        self.window.clear()
        decision = self.limits.step(obs)
        self._preview = self.core.belief
        self._dirty = False
        step = Step(self.core.step_index - 1, decision, self.core.belief, self.offer)
        if step.moves:
            self.command(decision.kind, None if decision.cell is None else self.setup.grid.center(decision.cell))
        return step

    def arm_done(self, done: Done, state: ArmState) -> End | None:
        """The arm finished the outstanding command: how the trial ends, or None when it goes
        on (the object is where the arm reports it; the adapter opens the next window)."""
        kind = done.command.kind
        if kind == "home" and self.limits.at_limit:
            return End("aborted", None, "max_steps")  # home or not, the trial is over
        if not done.ok and kind != "hover":
            return End("aborted", None, "arm_failed")  # a failed hover leaves the object held: go on
        if kind == "place":
            reason = "nearest_reachable" if self.offer is not None else "goal"
            return End("placed", state.placed or state.target or done.command.xy, reason)
        held = held_xy(state, self.setup.grid)
        if kind == "hover" and held is not None and state.target is not None:
            held = state.target  # where the arm really hovers, after its safer actions
        self.core.arm_at(held)
        return None

    def arm_restarted(self) -> bool:
        """The arm came back from a restart. True: resend the outstanding command (same id:
        the arm runs it unless it had completed it). False: none is outstanding, so the
        next arm state is checked against where the trial holds the object (`misplaced`)."""
        if self.link.pending is not None:
            return True
        self.check_arm = True
        return False

    def misplaced(self, state: ArmState) -> XY | None:
        """After an arm restart, with no command outstanding: where to hover again if the
        trial assumes the object held over the table (after a hover) and the arm is not there
        (a restarted simulation is at neutral); None if it is, or nothing is to be checked."""
        if not self.check_arm or self.link.pending is not None or state.busy:
            return None
        self.check_arm = False
        want = self.core.held_xy
        if want is None:
            return None
        at = held_xy(state, self.setup.grid)
        if at is not None and math.dist(at, want) <= ARM_AT_TOLERANCE:
            return None
        return want


class PreviewPacer:
    """Coalesces observation-driven previews: one is published right after the observations
    already queued on the loop, so a burst costs one, and at most one per PREVIEW_MIN_GAP
    however fast observations come."""

    def __init__(self, clock: Callable[[], float], min_gap: float = PREVIEW_MIN_GAP) -> None:
        self.clock = clock
        self.min_gap = min_gap
        self.due = False  # a preview for new observations is posted or scheduled
        self.last = -math.inf  # when the last preview was published

    def request(self) -> float | None:
        """New observations: the seconds to wait before publishing a preview (0: right after
        the queued events), or None if one is already coming."""
        if self.due:
            return None
        self.due = True
        return max(0.0, self.last + self.min_gap - self.clock())

    def published(self) -> None:
        """A preview went out (the coming one, or the periodic one)."""
        self.last = self.clock()

    def fired(self) -> None:
        """The coming preview is being published now."""
        self.due = False
