"""The table grid: the table's top cut into cells, the one cell arithmetic every layer uses.

The table frame has x along the table's depth (away from the robot, toward the person) and
y along its width; a table of `size` (Tx, Ty) metres is cut into `shape` (Gx, Gy) cells.
Cell [ix, iy] covers x in [ix Tx/Gx, (ix + 1) Tx/Gx) and likewise in y. Arrays over the
cells are row-major: cell [ix, iy] is index ix * Gy + iy, and a (Gx, Gy) mask indexes as
mask[ix, iy].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

Cell = tuple[int, int]
XY = tuple[float, float]


@dataclass(frozen=True)
class Grid:
    """The table `size` (Tx, Ty) in metres cut into `shape` (Gx, Gy) cells."""

    size: tuple[float, float]
    shape: tuple[int, int]

    def __post_init__(self) -> None:
        if len(self.size) != 2 or not all(math.isfinite(s) and s > 0 for s in self.size):
            raise ValueError(f"grid size: needs two positive metres (Tx, Ty), got {self.size}")
        if len(self.shape) != 2 or min(self.shape) < 1:
            raise ValueError(f"grid shape: needs two cell counts >= 1 (Gx, Gy), got {self.shape}")

    @property
    def n(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def cell_size(self) -> tuple[float, float]:
        return (self.size[0] / self.shape[0], self.size[1] / self.shape[1])

    @property
    def ade(self) -> float:
        """The accepted discretization error: half the cell diagonal, the farthest any point
        of a cell is from its centre (8.89 cm on the thesis's grid, the figure it states;
        its formula (1) as printed lacks the 1/2; docs/design-notes.md)."""
        dx, dy = self.cell_size
        return 0.5 * math.hypot(dx, dy)

    @cached_property
    def centers(self) -> np.ndarray:
        """(n, 2) cell centres, row-major."""
        dx, dy = self.cell_size
        ix, iy = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        out = np.stack([(ix.ravel() + 0.5) * dx, (iy.ravel() + 0.5) * dy], axis=1)
        out.setflags(write=False)
        return out

    @cached_property
    def cells(self) -> np.ndarray:
        """(n, 2) integer cell coordinates [ix, iy], row-major."""
        ix, iy = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        out = np.stack([ix.ravel(), iy.ravel()], axis=1)
        out.setflags(write=False)
        return out

    def cell_of(self, xy: Sequence[float]) -> Cell:
        """The cell containing `xy`; points off the table go to the nearest edge cell."""
        dx, dy = self.cell_size
        ix = min(max(int(math.floor(xy[0] / dx)), 0), self.shape[0] - 1)
        iy = min(max(int(math.floor(xy[1] / dy)), 0), self.shape[1] - 1)
        return (ix, iy)

    def cells_of(self, points: np.ndarray) -> np.ndarray:
        """(m, 2) integer cells [ix, iy] containing the (m, 2) `points`, clamped like `cell_of`."""
        dx, dy = self.cell_size
        ix = np.clip(np.floor(points[:, 0] / dx), 0, self.shape[0] - 1)
        iy = np.clip(np.floor(points[:, 1] / dy), 0, self.shape[1] - 1)
        out: np.ndarray = np.stack([ix, iy], axis=1).astype(np.int64)
        return out

    def center(self, cell: Sequence[int]) -> XY:
        dx, dy = self.cell_size
        return ((cell[0] + 0.5) * dx, (cell[1] + 0.5) * dy)

    def contains(self, cell: Sequence[int]) -> bool:
        return 0 <= cell[0] < self.shape[0] and 0 <= cell[1] < self.shape[1]

    def index(self, cell: Sequence[int]) -> int:
        """The row-major index of `cell`; raises ValueError for a cell off the grid."""
        if not self.contains(cell):
            raise ValueError(f"cell {list(cell)} is outside the {self.shape[0]}x{self.shape[1]} grid")
        return int(cell[0]) * self.shape[1] + int(cell[1])

    def cell(self, index: int) -> Cell:
        return (int(index) // self.shape[1], int(index) % self.shape[1])

    def nearest_valid(self, valid: np.ndarray, cell: Sequence[int]) -> Cell:
        """The cell of the (Gx, Gy) mask `valid` nearest to `cell` (itself if valid), by the
        distance between centres in metres; ties go to the lower index. Raises ValueError
        for a cell off the grid, a mask of another shape, or a mask with no valid cell."""
        if tuple(valid.shape) != self.shape:
            raise ValueError(f"valid: shape {tuple(valid.shape)} does not match the "
                             f"{self.shape[0]}x{self.shape[1]} grid")
        if not self.contains(cell):
            raise ValueError(f"cell {list(cell)} is outside the {self.shape[0]}x{self.shape[1]} grid")
        ix, iy = int(cell[0]), int(cell[1])
        if valid[ix, iy]:
            return (ix, iy)
        cells = np.argwhere(valid)
        if len(cells) == 0:
            raise ValueError("the clearance map has no valid cell: the arm reaches none of the table")
        dx, dy = self.cell_size
        d2 = ((cells[:, 0] - ix) * dx) ** 2 + ((cells[:, 1] - iy) * dy) ** 2
        best = cells[int(np.argmin(d2))]
        return (int(best[0]), int(best[1]))
