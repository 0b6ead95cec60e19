"""A person played by a test on the bus: pointing at a cell and answering hovers."""

from __future__ import annotations

import threading

from placemate.runtime.grid import Grid
from placemate.runtime.messages import Action, Expression, Header, Pointing
from tests.support.harness import System

GRID = Grid((1.135, 1.88), (9, 15))


class Person:
    """Points at `pointing_cell` while `pointing` is set, and answers hovers: yes over
    `goal_cell`, no elsewhere."""

    def __init__(self, system: System, goal_cell: tuple[int, int],
                 pointing_cell: tuple[int, int]) -> None:
        self.system = system
        self.goal_cell = goal_cell
        self.pointing_cell = pointing_cell
        self.pointing = threading.Event()
        self.answering = threading.Event()
        self.answering.set()
        assert system.node is not None
        self.node = system.node
        self.node.every(0.05, self.point)
        self.node.subscribe(Action, self.on_action)

    def point(self) -> None:
        if self.pointing.is_set():
            x, y = GRID.center(self.pointing_cell)
            self.node.publish(Pointing(arm="right", origin=(1.6, 0.9, 1.3), target=(x + 0.02, y - 0.01),
                                       confidence=0.9))

    def on_action(self, msg: Action, header: Header) -> None:
        if msg.kind == "hover" and self.answering.is_set():
            yes = msg.cell == self.goal_cell
            self.node.publish(Expression(text="yes" if yes else "no", affirm=yes))
