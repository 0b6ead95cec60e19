"""A step's observation window: one aggregated gesture per step, the latest answer, all
relations; and what the two profiles make of a long pointing."""

from __future__ import annotations

import numpy as np
import pytest

from placemate.processes.planner.model import ModelConfig, PlacementModel
from placemate.processes.planner.window import StepWindow
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Ref

pytestmark = pytest.mark.timeout(30)


def test_window_aggregates_a_step() -> None:
    w = StepWindow()
    assert w.empty and w.observation().pointing is None
    for target in [(0.50, 0.90), (0.52, 0.91), (0.49, 0.95), (1.10, 0.10)]:  # one stray frame
        w.add_pointing(target)
    w.add_expression(False, ())
    w.add_expression(True, (Ref("left", "cup"),))
    w.add_expression(None, (Ref("near", "robot"),))
    obs = w.observation()
    assert obs.pointing == pytest.approx((0.51, 0.905))
    assert obs.pointing_frames == 4
    assert obs.answer is True  # the latest yes/no of the step
    assert obs.refs == (Ref("left", "cup"), Ref("near", "robot"))
    w.clear()
    assert w.empty


def test_long_pointing_counts_once_calibrated_and_per_frame_paper() -> None:
    grid = Grid((1.135, 1.88), (9, 15))
    w = StepWindow()
    for _ in range(90):  # three seconds at 30 Hz
        w.add_pointing((0.55, 0.95))
    obs = w.observation()
    one = StepWindow()
    one.add_pointing((0.55, 0.95))
    single = one.observation()
    calibrated = PlacementModel(grid, {}, ModelConfig(profile="calibrated"))
    paper = PlacementModel(grid, {}, ModelConfig(profile="paper"))
    b = calibrated.uniform()
    assert np.allclose(calibrated.update(b, obs, None, None),
                       calibrated.update(b, single, None, None))
    assert paper.update(b, obs, None, None).max() > 0.99
    assert calibrated.update(b, obs, None, None).max() < 0.3
