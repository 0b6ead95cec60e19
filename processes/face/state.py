"""What the display shows, kept from the messages it hears (no bus, no drawing).

The configuration of the running trial decides what is shown (docs/face.md): `-HF`
shows the heat map and the face, `-H` the heat map alone, any other configuration no
belief feedback at all (the neutral face). Before the first trial the display shows
what `initial` says.

The face follows the belief: confusion of degree round(119 H / log n) during a trial,
pleased after a placement until the next trial starts, neutral otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from placemate.processes.face.belief import belief_array
from placemate.runtime.belief import confusion_degree
from placemate.runtime.messages import Action, ArmState, Belief, Scene, TrialControl, TrialEvent

MODES = ("none", "H", "HF")


def mode_of(config: str) -> str:
    """The display mode a configuration names: 'HF', 'H' or 'none'."""
    if config.endswith("-HF"):
        return "HF"
    if config.endswith("-H"):
        return "H"
    return "none"


@dataclass(frozen=True)
class FaceChoice:
    emotion: str
    degree: int = 0


@dataclass
class DisplayState:
    """The display's picture of the world, updated by `on_*` (each says whether the
    picture changed)."""

    scene: Scene
    mode: str = "HF"
    probs: np.ndarray | None = None
    confusion: int = 119
    entropy: float = 0.0
    trial: int | None = None
    step: int | None = None
    config: str | None = None
    placed: bool = False
    action: str | None = None
    question: str | None = None
    say: str | None = None  # what the robot says with its action (it cannot reach there, it gives up)
    reason: str | None = None  # why the shown trial ended (`TrialEvent.reason`)
    held_xy: tuple[float, float] | None = None
    placed_xy: tuple[float, float] | None = None
    beliefs: int = 0

    def on_belief(self, msg: Belief) -> bool:
        """Raises BeliefError (changing nothing) for probabilities that cannot be shown."""
        probs = belief_array(msg)
        n = probs.size
        self.probs = probs
        self.confusion = confusion_degree(probs)
        self.entropy = min(msg.entropy, math.log(n)) if n > 1 else 0.0
        if msg.trial != self.trial:
            self.placed, self.placed_xy = False, None
        self.trial = msg.trial
        self.step = msg.step
        self.beliefs += 1
        return True

    def on_scene(self, msg: Scene) -> bool:
        if msg == self.scene:
            return False
        self.scene = msg
        if self.probs is not None and self.probs.shape != msg.grid:
            self.probs = None
        return True

    def on_arm_state(self, msg: ArmState) -> bool:
        xy = (round(msg.ee[0], 3), round(msg.ee[1], 3))
        held = xy if msg.holding else None
        if held == self.held_xy:
            return False
        self.held_xy = held
        return True

    def on_action(self, msg: Action) -> bool:
        text = msg.kind if msg.cell is None else f"{msg.kind} [{msg.cell[0]}, {msg.cell[1]}]"
        changed = (text, msg.question, msg.say, msg.trial, msg.step) != (self.action, self.question, self.say,
                                                                         self.trial, self.step)
        self.action, self.question, self.say = text, msg.question, msg.say
        self.trial, self.step = msg.trial, msg.step
        return changed

    def on_control(self, msg: TrialControl) -> bool:
        # A repeated start of the shown trial changes nothing (as at the planner).
        if msg.cmd == "start" and not (msg.trial == self.trial and msg.config == self.config):
            self.config = msg.config
            self.mode = mode_of(msg.config)
            self.trial = msg.trial
            self.step = 0
            self.placed = False
            self.placed_xy = None
            self.probs = None
            self.action = self.question = self.say = self.reason = None
            return True
        return False

    def on_event(self, msg: TrialEvent) -> bool:
        self.trial = msg.trial
        self.step = msg.step
        self.placed = msg.kind == "placed"
        self.placed_xy = msg.xy if self.placed else None
        self.reason = msg.reason
        return True

    def face(self) -> FaceChoice:
        if self.placed:
            return FaceChoice("pleased")
        if self.mode == "HF" and self.probs is not None:
            return FaceChoice("confusion", self.confusion)
        return FaceChoice("neutral")

    def status(self) -> dict[str, Any]:
        """The text the page shows beside the picture."""
        return {
            "trial": self.trial,
            "step": self.step,
            "config": self.config,
            "mode": self.mode,
            "action": self.action,
            "question": self.question,
            "say": self.say,
            "reason": self.reason,
            "confusion": self.confusion if self.probs is not None else None,
            "entropy": round(self.entropy, 4) if self.probs is not None else None,
            "placed": self.placed,
            "beliefs": self.beliefs,
        }
