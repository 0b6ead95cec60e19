"""Trial scenarios: goals drawn among the valid cells, the goal switch of the complex task."""

from __future__ import annotations

import numpy as np
import pytest

from placemate.drivers.sim.person import PersonParams
from placemate.drivers.sim.scenario import make_scenario
from placemate.runtime.grid import Grid

pytestmark = pytest.mark.timeout(30)

GRID = Grid((1.135, 1.88), (9, 15))


def test_make_scenario_draws_valid_goals() -> None:
    valid = np.zeros((9, 15), dtype=bool)
    valid[2:4, 5:7] = True
    switches = set()
    for seed in range(200):
        sc = make_scenario("complex", seed, valid, GRID, PersonParams())
        assert len(sc.goals) == 2 and sc.goals[0].from_step == 0
        cells = [GRID.cell_of(g.xy) for g in sc.goals]
        assert all(valid[c] for c in cells) and cells[0] != cells[1]
        switches.add(sc.goals[1].from_step)
        assert PersonParams.from_mapping(sc.person) == PersonParams()
    assert switches == {3, 4, 5, 6}
    simple = make_scenario("simple", np.random.default_rng(3), None, GRID)
    assert len(simple.goals) == 1
    one = np.zeros((9, 15), dtype=bool)
    one[0, 0] = True
    with pytest.raises(ValueError, match="needs 2 valid cells"):
        make_scenario("complex", 0, one, GRID)
    with pytest.raises(ValueError, match="does not match"):
        make_scenario("simple", 0, valid[:, :3], GRID)
    with pytest.raises(ValueError, match="task"):
        make_scenario("hard", 0, None, GRID)
