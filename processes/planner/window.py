"""A step's observation window: what the person did since the last decision, aggregated into
one `Observation` (the calibrated profile counts one gesture per step; the paper profile
counts every frame, so the frame count travels along)."""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field

from placemate.processes.planner.model import Observation
from placemate.runtime.grid import XY
from placemate.runtime.messages import Ref


@dataclass
class StepWindow:
    targets: list[XY] = field(default_factory=list)
    answer: bool | None = None
    refs: list[Ref] = field(default_factory=list)

    @property
    def empty(self) -> bool:
        return not self.targets and self.answer is None and not self.refs

    def add_pointing(self, target: XY) -> None:
        self.targets.append(target)

    def add_expression(self, affirm: bool | None, refs: tuple[Ref, ...]) -> None:
        # The latest yes/no of the step wins ("no... yes, there").
        if affirm is not None:
            self.answer = affirm
        self.refs.extend(refs)

    def observation(self) -> Observation:
        """The step's pointing is the per-axis median of its targets (robust to a stray frame)."""
        pointing = None
        if self.targets:
            pointing = (statistics.median(t[0] for t in self.targets),
                        statistics.median(t[1] for t in self.targets))
        return Observation(pointing=pointing, answer=self.answer, refs=tuple(self.refs),
                           pointing_frames=max(1, len(self.targets)))

    def clear(self) -> None:
        self.targets.clear()
        self.answer = None
        self.refs.clear()
