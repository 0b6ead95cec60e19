"""Trial scenarios for the simulated person: where the goal is, when it moves, who the
person is. A scenario travels in `trial/control` (`Scenario`), so every process that
follows a trial sees the same one.
"""

from __future__ import annotations

import numpy as np

from placemate.drivers.sim.person import PersonParams
from placemate.runtime.grid import XY, Cell, Grid
from placemate.runtime.messages import Goal, Scenario


def _cell_point(grid: Grid, cell: Cell, rng: np.random.Generator, jitter: float) -> XY:
    """A point in a cell: its centre, moved uniformly by up to `jitter` half-cells per axis
    (1: anywhere in the cell, like tape put down at random)."""
    tx, ty = grid.size
    gx, gy = grid.shape
    u, v = rng.random(2)
    cx, cy = grid.center(cell)
    return (cx + jitter * (float(u) - 0.5) * tx / gx, cy + jitter * (float(v) - 0.5) * ty / gy)


def make_scenario(
    task: str,
    rng: np.random.Generator | int,
    valid_cells: np.ndarray | None,
    grid: Grid,
    params: PersonParams | None = None,
    jitter: float = 0.0,
) -> Scenario:
    """A trial's scenario: a goal in a cell drawn uniformly from the valid cells (all cells if
    None), at its centre or with `jitter` anywhere up to the whole cell; for the complex task a
    second goal in another valid cell from a step drawn uniformly from 3..6."""
    if not 0.0 <= jitter <= 1.0:
        raise ValueError(f"jitter: a fraction of the cell in [0, 1], got {jitter}")
    if task not in ("simple", "complex"):
        raise ValueError(f"task: unknown {task!r}; choose simple or complex")
    gen = np.random.default_rng(rng) if isinstance(rng, int) else rng
    shape = tuple(grid.shape)
    valid = np.ones(shape, dtype=bool) if valid_cells is None else np.asarray(valid_cells, bool)
    if valid.shape != shape:
        raise ValueError(f"valid_cells: shape {valid.shape} does not match the grid {shape}")
    cells = [(int(ix), int(iy)) for ix, iy in np.argwhere(valid)]
    needed = 2 if task == "complex" else 1
    if len(cells) < needed:
        raise ValueError(f"valid_cells: the {task} task needs {needed} valid cells, "
                         f"got {len(cells)}")
    first = cells[int(gen.integers(len(cells)))]
    goals = [Goal(_cell_point(grid, first, gen, jitter), 0)]
    if task == "complex":
        switch = int(gen.integers(3, 7))
        second = [c for c in cells if c != first][int(gen.integers(len(cells) - 1))]
        goals.append(Goal(_cell_point(grid, second, gen, jitter), switch))
    person = (PersonParams() if params is None else params).to_mapping()
    return Scenario(goals=tuple(goals), seed=int(gen.integers(1 << 32)), person=person)
