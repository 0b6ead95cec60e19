"""The table grid: cells, centres, the cell of a point, index order, ADE and the nearest
valid cell of a mask, against hand computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from placemate.runtime.grid import Grid

pytestmark = pytest.mark.timeout(30)

# A 2 x 3 grid over a 0.4 m x 0.6 m table: 0.2 m cells, centres at x in {0.1, 0.3},
# y in {0.1, 0.3, 0.5}; index = ix * 3 + iy.
GRID = Grid((0.4, 0.6), (2, 3))
CENTERS = [(0.1, 0.1), (0.1, 0.3), (0.1, 0.5), (0.3, 0.1), (0.3, 0.3), (0.3, 0.5)]


def test_cells_centres_and_index_order() -> None:
    assert GRID.n == 6
    assert GRID.cell_size == pytest.approx((0.2, 0.2))
    assert np.allclose(GRID.centers, CENTERS)
    assert GRID.cells.tolist() == [[0, 0], [0, 1], [0, 2], [1, 0], [1, 1], [1, 2]]
    assert GRID.index((1, 2)) == 5 and GRID.cell(5) == (1, 2)
    assert GRID.center((1, 0)) == pytest.approx((0.3, 0.1))
    assert not GRID.centers.flags.writeable


def test_cell_of_a_point_clamps_to_the_edge() -> None:
    assert GRID.cell_of((0.25, 0.41)) == (1, 2)
    assert GRID.cell_of((-1.0, 9.0)) == (0, 2)  # off the table: the nearest edge cell
    points = np.array([[0.25, 0.41], [-1.0, 9.0], [0.0, 0.0], [0.4, 0.6]])
    assert GRID.cells_of(points).tolist() == [[1, 2], [0, 2], [0, 0], [1, 2]]


@given(st.floats(-1.0, 2.0), st.floats(-1.0, 2.0))
def test_cells_of_agrees_with_cell_of(x: float, y: float) -> None:
    assert tuple(GRID.cells_of(np.array([[x, y]]))[0]) == GRID.cell_of((x, y))


def test_ade_is_half_the_cell_diagonal() -> None:
    thesis = Grid((1.135, 1.88), (9, 15))
    assert thesis.ade == pytest.approx(0.0889, abs=2e-4)
    # No point of a cell is farther than ADE from its centre.
    corner = thesis.cell_size
    assert thesis.ade == pytest.approx(float(np.hypot(*corner)) / 2)


def test_bad_grids_and_cells_are_named() -> None:
    with pytest.raises(ValueError, match="grid size"):
        Grid((0.0, 1.0), (2, 2))
    with pytest.raises(ValueError, match="grid shape"):
        Grid((1.0, 1.0), (0, 2))
    with pytest.raises(ValueError, match="outside"):
        GRID.index((2, 0))


def test_nearest_valid_cell_is_nearest_in_metres() -> None:
    grid = Grid((1.135, 1.88), (9, 15))
    valid = np.zeros((9, 15), dtype=bool)
    valid[3, 3] = valid[3, 9] = True
    assert grid.nearest_valid(valid, (3, 5)) == (3, 3)
    assert grid.nearest_valid(valid, (3, 7)) == (3, 9)
    assert grid.nearest_valid(valid, (3, 9)) == (3, 9)
    # 0.5 m x 0.1 m cells: four cells along y are nearer than one along x.
    narrow = Grid((1.0, 1.0), (2, 10))
    mask = np.zeros((2, 10), dtype=bool)
    mask[1, 0] = mask[0, 4] = True
    assert narrow.nearest_valid(mask, (0, 0)) == (0, 4)
    # A tie goes to the lower index.
    row = Grid((0.2, 1.0), (1, 5))
    assert row.nearest_valid(np.array([[False, True, False, True, False]]), (0, 2)) == (0, 1)


def test_nearest_valid_names_what_is_wrong() -> None:
    grid = Grid((1.135, 1.88), (9, 15))
    with pytest.raises(ValueError, match="outside"):
        grid.nearest_valid(np.ones((9, 15), dtype=bool), (9, 0))
    with pytest.raises(ValueError, match="no valid cell"):
        grid.nearest_valid(np.zeros((9, 15), dtype=bool), (0, 0))
    with pytest.raises(ValueError, match="valid: shape"):
        grid.nearest_valid(np.ones((2, 2), dtype=bool), (0, 0))
