"""The simulated person: one model shared by the tracking and speech `sim` drivers (which
`drivers.sim.follower` keeps in step with the trial) and the in-process evaluator.

A person is built from a `Scenario` (goals over steps, a seed, behaviour parameters; drawn by
`drivers.sim.scenario`). At each step it may point (a target drawn around the goal with the
person's own bias, noise and outliers), answer the robot's last hover question (with a
mishearing rate) and say a referring expression (a relation that is true of the goal, or
with some rate a false one; relative to a scene object, or relative to the held object's
position: "a little to the left").
To the robot's offer of the nearest cell it reaches (a hover whose `Action.unreachable`
names the cell it cannot reach) it says yes when that cell is its goal's or a neighbour of it.
In the complex task the person is hesitant before the goal switch: it points at the first goal
but neither answers nor refers.

Everything is deterministic for (seed, step), and pointing and speech draw from separate
random streams, so the tracking driver can ask only `pointing(step)`, the speech driver only
`speech(step, action, held_xy)`, and both agree with `act`.

Directions are the person's (docs/architecture.md, Frames): left = -y, right = +y, front =
+x (closer to the person), behind = -x, on = within half a cell of the reference, near =
within one cell of it. The person says them in the `PLAIN` phrasebook (`runtime.vocabulary`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from placemate.runtime.grid import XY, Cell, Grid
from placemate.runtime.messages import DIRECTIONS, ROBOT_REF, Ref, Scenario
from placemate.runtime.vocabulary import PLAIN, sentence

# A target this far (m) off the table is still reported where it lands, as the tracker
# reports it (tracking's `edge_margin`, the planner's `pointing_margin`); one farther off is
# not seen.
REPORTED_MARGIN = 0.15
# Separate random streams per step (the third word of the seed sequence).
_POINT_STREAM = 1
_SPEECH_STREAM = 2


class ActionLike(Protocol):
    """The robot action the person responds to: a planner `Action` or a solver `Decision`.
    An `Action` may also carry `unreachable`: the hover is the robot's offer of the nearest
    cell it reaches, the belief holding the goal to be in that cell out of its reach."""

    @property
    def kind(self) -> str: ...

    @property
    def cell(self) -> Cell | None: ...


@dataclass(frozen=True)
class PersonParams:
    """How the simulated person behaves. Probabilities are per step; lengths in metres."""

    p_point: float = 0.8  # points at the table in a step
    point_sigma: float = 0.12  # pointing noise (std, each axis), as the thesis's model
    point_bias_x: float = 0.0  # systematic pointing offset along +x (toward the person)
    point_bias_y: float = 0.0  # systematic pointing offset along +y (the person's right)
    p_outlier: float = 0.0  # a pointing is an outlier drawn with outlier_sigma instead
    outlier_sigma: float = 0.5  # spread of outlier pointings around the goal
    p_answer: float = 0.9  # answers the question after a hover
    p_misheard: float = 0.0  # the answer arrives flipped (yes <-> no)
    p_refer: float = 0.5  # says a referring expression in a step
    p_wrong_ref: float = 0.0  # the referring expression is false of the goal
    p_attentive: float = 0.5  # refers to the held object's position, when it is over the table
    p_compound: float = 0.3  # a second relation joins the first ("... and in front of the fork")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"person.{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"person.{f.name}: must be finite, got {value}")
            if f.name.startswith("p_") and not 0.0 <= value <= 1.0:
                raise ValueError(f"person.{f.name}: a probability must be in [0, 1], got {value}")
            if f.name.endswith("_sigma") and value < 0.0:
                raise ValueError(f"person.{f.name}: must be >= 0, got {value}")
            if f.name.startswith("point_bias") and abs(value) > 1.0:
                raise ValueError(f"person.{f.name}: must be within [-1, 1] m, got {value}")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any]) -> PersonParams:
        """From a plain map (`Scenario.person`); missing keys take their defaults."""
        names = cls.field_names()
        for key in m:
            if key not in names:
                raise ValueError(f"person.{key}: unknown parameter; choose from {', '.join(names)}")
        values: dict[str, Any] = {}
        for key, value in m.items():
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"person.{key}: expected a number, got {value!r}")
            values[key] = float(value)
        return cls(**values)

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any] | str) -> PersonParams:
        """From `--person` text (`key=value,...`, optionally starting with a preset name such as
        `differs`) or a map of overrides."""
        if not isinstance(overrides, str):
            return cls.from_mapping(overrides)
        values: dict[str, Any] = {}
        for i, item in enumerate(p.strip() for p in overrides.split(",")):
            if not item:
                continue
            if "=" not in item:
                if i == 0 and item in PERSON_PRESETS:
                    values.update(PERSON_PRESETS[item])
                    continue
                raise ValueError(
                    f"person: {item!r} is neither key=value nor a preset; presets: "
                    f"{', '.join(PERSON_PRESETS)}; keys: {', '.join(cls.field_names())}"
                )
            key, _, text = item.partition("=")
            key = key.strip()
            try:
                values[key] = float(text)
            except ValueError:
                raise ValueError(f"person.{key}: expected a number, got {text.strip()!r}") from None
        return cls.from_mapping(values)

    def to_mapping(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}


# People unlike the planner's observation model, from mildly (`differs`) to the far ends of
# what real people vary in (`far`); docs/evaluation.md describes each.
_OFFSET = {"point_bias_x": 0.10, "point_bias_y": -0.08}
_UNRELIABLE = {"p_misheard": 0.15, "p_wrong_ref": 0.15, "p_answer": 0.7}
PERSON_PRESETS: dict[str, dict[str, float]] = {
    "model": {},
    "differs": {"point_bias_x": 0.05, "point_sigma": 0.18, "p_misheard": 0.1, "p_wrong_ref": 0.1},
    "offset": dict(_OFFSET),
    "unreliable": dict(_UNRELIABLE),
    "far": {**_OFFSET, "point_sigma": 0.2, "p_outlier": 0.15, **_UNRELIABLE},
}

_OPPOSITE = {"left": "right", "right": "left", "front": "behind", "behind": "front"}


def relation_holds(direction: str, goal: Sequence[float], ref: Sequence[float],
                   cell: float) -> bool:
    """Whether a person would call the goal point `direction` of the reference point (person's
    frame): clearly beyond it, by at least half a cell (`cell`: the cell's side, metres), for
    left/right/front/behind; within half a cell for on; within one cell for near."""
    dx, dy = goal[0] - ref[0], goal[1] - ref[1]
    margin = 0.5 * cell
    if direction == "left":
        return dy < -margin
    if direction == "right":
        return dy > margin
    if direction == "front":
        return dx > margin
    if direction == "behind":
        return dx < -margin
    if direction == "on":
        return math.hypot(dx, dy) <= margin
    if direction == "near":
        return math.hypot(dx, dy) <= cell
    raise ValueError(f"direction: unknown {direction!r}; choose from {', '.join(DIRECTIONS)}")


@dataclass(frozen=True)
class PersonAct:
    """What the person does in one step."""

    pointing: XY | None
    answer: bool | None
    refs: tuple[Ref, ...]
    text: str | None


class SimulatedPerson:
    def __init__(
        self,
        scenario: Scenario,
        objects: Mapping[str, Sequence[float]],
        grid: Grid,
        params: PersonParams | None = None,
    ) -> None:
        if not scenario.goals:
            raise ValueError("scenario.goals: needs at least one goal")
        self.scenario = scenario
        self.params = PersonParams.from_mapping(scenario.person) if params is None else params
        self.grid = grid
        self._goals = sorted(scenario.goals, key=lambda g: g.from_step)
        self._objects = {name: (float(xy[0]), float(xy[1])) for name, xy in objects.items()}
        self._cell = max(grid.cell_size)
        self._switch_step = self._goals[-1].from_step if len(self._goals) > 1 else 0

    def goal(self, step: int) -> XY:
        """The goal in force at `step` (the first goal before any later one starts)."""
        current = self._goals[0]
        for g in self._goals[1:]:
            if g.from_step <= step:
                current = g
        return current.xy

    def final_goal(self) -> XY:
        return self._goals[-1].xy

    def hesitant(self, step: int) -> bool:
        """Before the goal switch of a complex task: points, but neither answers nor refers."""
        return step < self._switch_step

    def _rng(self, step: int, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.scenario.seed, step, stream])

    def pointing(self, step: int) -> XY | None:
        """The point the person points at in `step`, or None (not pointing, or pointing more
        than `REPORTED_MARGIN` off the table, which the tracker does not report)."""
        p = self.params
        rng = self._rng(step, _POINT_STREAM)
        u_point, u_outlier = rng.random(2)
        noise = rng.standard_normal(2)
        if u_point >= p.p_point:
            return None
        sigma = p.outlier_sigma if u_outlier < p.p_outlier else p.point_sigma
        gx, gy = self.goal(step)
        x = gx + p.point_bias_x + sigma * float(noise[0])
        y = gy + p.point_bias_y + sigma * float(noise[1])
        tx, ty, m = *self.grid.size, REPORTED_MARGIN
        if not (-m <= x <= tx + m and -m <= y <= ty + m):
            return None
        return (x, y)

    def speech(
        self, step: int, action: ActionLike | None, held_xy: Sequence[float] | None
    ) -> tuple[str | None, bool | None, tuple[Ref, ...]]:
        """What the person says in `step`, in reply to the robot's last `action` with the held
        object at `held_xy` (None when it is not over the table): (text, answer, refs)."""
        p = self.params
        rng = self._rng(step, _SPEECH_STREAM)
        # Draw every number up front so that the stream does not depend on the branch taken.
        u_answer, u_misheard, u_refer, u_wrong, u_attentive, u_compound = rng.random(6)
        pick_first, pick_second = rng.random(2)
        if self.hesitant(step):
            return None, None, ()
        goal = self.goal(step)
        goal_cell = self.grid.cell_of(goal)
        answer: bool | None = None
        hovered = action.cell if action is not None and action.kind == "hover" else None
        if hovered is not None and u_answer < p.p_answer:
            # "I can't reach there; the nearest I can reach is here": the person takes the
            # offer when "there" is where they want the object, give or take a cell (they
            # cannot tell a cell from its neighbour at arm's length), as they would take a
            # hover over the goal itself.
            there = getattr(action, "unreachable", None)
            answer = tuple(hovered) == goal_cell or (
                there is not None and max(abs(there[0] - goal_cell[0]), abs(there[1] - goal_cell[1])) <= 1)
            if u_misheard < p.p_misheard:
                answer = not answer
        refs: tuple[Ref, ...] = ()
        if u_refer < p.p_refer:
            truthful = u_wrong >= p.p_wrong_ref
            if held_xy is not None and u_attentive < p.p_attentive:
                refs = self._robot_refs(goal, held_xy, truthful, u_compound)
            if not refs:
                refs = self._object_refs(goal, truthful, pick_first, pick_second, u_compound)
        return sentence(answer, refs, PLAIN), answer, refs

    def _robot_refs(self, goal: XY, held: Sequence[float], truthful: bool,
                    u_compound: float) -> tuple[Ref, ...]:
        """An attentive correction from the held object toward the goal, along the axis where
        they differ most (and, as a compound, along the other one too if it differs by more
        than half a cell); none when the object is already within half a cell of the goal."""
        dx, dy = goal[0] - held[0], goal[1] - held[1]
        margin = 0.5 * self._cell
        along_y = ("right" if dy > 0 else "left") if abs(dy) > margin else None
        along_x = ("front" if dx > 0 else "behind") if abs(dx) > margin else None
        ordered = [along_y, along_x] if abs(dy) >= abs(dx) else [along_x, along_y]
        directions = [d for d in ordered if d is not None]
        if not directions:
            return ()
        if not truthful:
            return (Ref(_OPPOSITE[directions[0]], ROBOT_REF),)
        if u_compound >= self.params.p_compound:
            directions = directions[:1]
        return tuple(Ref(d, ROBOT_REF) for d in directions)

    def _object_refs(
        self, goal: XY, truthful: bool, pick_first: float, pick_second: float, u_compound: float
    ) -> tuple[Ref, ...]:
        candidates = [
            Ref(direction, name)
            for name, xy in sorted(self._objects.items())
            for direction in DIRECTIONS
            if relation_holds(direction, goal, xy, self._cell) == truthful
        ]
        if not candidates:
            return ()
        first = candidates[int(pick_first * len(candidates))]
        if u_compound >= self.params.p_compound:
            return (first,)
        # A second relation about another object adds information; a wrong expression stays
        # a single wrong relation.
        others = [r for r in candidates if r.ref != first.ref] if truthful else []
        if not others:
            return (first,)
        return (first, others[int(pick_second * len(others))])

    def act(
        self, step: int, action: ActionLike | None, held_xy: Sequence[float] | None
    ) -> PersonAct:
        text, answer, refs = self.speech(step, action, held_xy)
        return PersonAct(pointing=self.pointing(step), answer=answer, refs=refs, text=text)

