"""The heat map, the belief measures, the display state and the screen layout (no bus)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placemate.faces.draw import BACKGROUND
from placemate.processes.face.belief import BeliefError, belief_array, heat
from placemate.processes.face.compose import FACE_PANEL_W, SCREEN, Composer
from placemate.processes.face.heatmap import HeatMap, table_view
from placemate.processes.face.state import DisplayState, mode_of
from placemate.runtime.belief import confusion_degree, entropy
from placemate.runtime.messages import Belief, TrialControl, TrialEvent
from tests.support.beliefs import OBJECTS, belief_msg, hottest_box, inside, peaked, scene

pytestmark = pytest.mark.timeout(30)


@pytest.mark.parametrize("grid", [(9, 15), (18, 30)])
@pytest.mark.parametrize("cell", [(0, 0), (4, 7), (8, 14), (2, 11)])
def test_the_hottest_region_lies_in_the_peaked_cell(grid: tuple[int, int], cell: tuple[int, int]) -> None:
    cell = (min(cell[0], grid[0] - 1), min(cell[1], grid[1] - 1))
    hm = HeatMap(table_view((1.135, 1.88), grid, OBJECTS, "box"), (640, 568))
    img = hm.render(peaked(grid, cell))
    assert inside(hottest_box(img), hm.cell_rect(cell))


def test_the_view_is_the_persons_robot_edge_at_the_top_left_is_the_persons_left() -> None:
    hm = HeatMap(table_view((1.135, 1.88), (9, 15), (), "box"), (640, 568))
    near_robot_left = hm.to_px((0.05, 0.05))
    near_person_right = hm.to_px((1.10, 1.85))
    assert near_robot_left[0] < near_person_right[0] and near_robot_left[1] < near_person_right[1]
    x0, y0, x1, y1 = hm.cell_rect((8, 14))
    assert x0 <= near_person_right[0] < x1 and y0 <= near_person_right[1] < y1


def test_a_uniform_belief_renders_one_colour() -> None:
    grid = (9, 15)
    hm = HeatMap(table_view((1.135, 1.88), grid, (), "box"), (640, 568))
    img = hm.render(np.full(grid, 1.0 / 135, dtype=np.float32))
    colours = set()
    for ix in range(grid[0]):
        for iy in range(grid[1]):
            x0, y0, x1, y1 = hm.cell_rect((ix, iy))
            inner = img[y0 + 4 : y1 - 4, x0 + 4 : x1 - 4].reshape(-1, 3)
            colours |= {tuple(c) for c in inner}
    assert len(colours) == 1
    assert np.all(heat(np.full(grid, 1.0 / 135)) == 0.0)


def test_heat_runs_from_the_uniform_level_to_certainty() -> None:
    one_hot = np.zeros((9, 15))
    one_hot[3, 4] = 1.0
    h = heat(one_hot)
    assert h[3, 4] == pytest.approx(1.0) and h.sum() == pytest.approx(1.0)
    b = peaked((9, 15), (1, 1), 0.3)
    assert 0.0 < heat(b)[1, 1] < 1.0


def test_confusion_follows_entropy() -> None:
    uniform = np.full((9, 15), 1.0 / 135)
    one_hot = np.zeros((9, 15))
    one_hot[0, 0] = 1.0
    assert confusion_degree(uniform) == 119
    assert confusion_degree(one_hot) == 0
    degrees = [confusion_degree(peaked((9, 15), (4, 4), p)) for p in (0.01, 0.2, 0.5, 0.8, 0.99)]
    assert degrees == sorted(degrees, reverse=True) and len(set(degrees)) == 5
    b = peaked((9, 15), (4, 4), 0.5)
    assert confusion_degree(b) == round(119 * entropy(b) / math.log(135))


@pytest.mark.parametrize("values, fix", [
    ([math.nan] + [1.0 / 134] * 134, "NaN"),
    ([-0.5, 1.5] + [0.0] * 133, "negative"),
    ([0.0] * 135, "zero"),
    ([0.5] * 135, "sums to"),
])
def test_beliefs_that_cannot_be_shown_are_refused_and_change_nothing(values: list[float], fix: str) -> None:
    msg = belief_msg(peaked((9, 15), (1, 1)))
    bad = Belief(**{**msg.__dict__, "probs": np.asarray(values, dtype="<f4").tobytes()})
    with pytest.raises(BeliefError, match=fix):
        belief_array(bad)
    state = DisplayState(scene())
    state.on_belief(msg)
    before = state.probs.copy() if state.probs is not None else None
    with pytest.raises(BeliefError):
        state.on_belief(bad)
    assert before is not None and state.probs is not None
    assert np.array_equal(state.probs, before) and state.beliefs == 1


def test_the_configuration_decides_what_is_shown() -> None:
    assert [mode_of(c) for c in ("G", "GY", "GYR", "G-H", "GYR-H", "GY-HF", "GYR-HF")] == [
        "none", "none", "none", "H", "H", "HF", "HF"]
    state = DisplayState(scene(), mode="HF")
    state.on_control(TrialControl("start", 3, "GY-H", "simple"))
    assert state.mode == "H" and state.trial == 3
    state.on_control(TrialControl("start", 4, "G", "simple"))
    assert state.mode == "none"


def test_the_face_is_confused_by_the_belief_and_pleased_after_placing() -> None:
    state = DisplayState(scene(), mode="HF")
    assert state.face().emotion == "neutral"
    state.on_control(TrialControl("start", 1, "GYR-HF", "simple"))
    state.on_belief(belief_msg(np.full((9, 15), 1.0 / 135, dtype=np.float32)))
    assert (state.face().emotion, state.face().degree) == ("confusion", 119)
    state.on_belief(belief_msg(peaked((9, 15), (2, 2), 0.9)))
    assert state.face().degree == confusion_degree(peaked((9, 15), (2, 2), 0.9))
    state.on_event(TrialEvent(1, "placed", 5, (0.3, 0.4), 12.0))
    assert state.face().emotion == "pleased" and state.placed_xy == (0.3, 0.4)
    state.on_control(TrialControl("start", 2, "GYR-HF", "simple"))
    assert state.face().emotion == "neutral" and state.placed_xy is None


@pytest.mark.parametrize("mode", ["H", "HF"])
def test_the_screen_puts_the_peak_where_the_layout_says(mode: str) -> None:
    composer = Composer()
    state = DisplayState(scene(), mode=mode)
    state.on_belief(belief_msg(peaked((9, 15), (6, 3))))
    screen, _ = composer.render(state, 0.0)
    assert screen.shape == (SCREEN[1], SCREEN[0], 3)
    ox, oy = composer.heat_origin(state)
    x0, y0, x1, y1 = composer.heat_map(state, SCREEN[0] - ox).cell_rect((6, 3))
    assert inside(hottest_box(screen), (x0 + ox, y0 + oy, x1 + ox, y1 + oy))
    face_corner = screen[5, FACE_PANEL_W // 2]
    assert (mode == "HF") == (tuple(face_corner) == BACKGROUND)


def test_no_feedback_configuration_shows_no_heat() -> None:
    composer = Composer()
    state = DisplayState(scene(), mode="none")
    state.on_belief(belief_msg(peaked((9, 15), (6, 3))))
    screen, _ = composer.render(state, 0.0)
    red = screen[:, :, 2].astype(int) - screen[:, :, 1].astype(int)
    assert red.max() < 60


def test_the_held_object_and_a_new_grid_are_drawn() -> None:
    composer = Composer()
    state = DisplayState(scene(), mode="H", held_xy=(0.6, 0.9))
    a, _ = composer.render(state, 0.0)
    state.held_xy = (0.2, 1.5)
    b, _ = composer.render(state, 0.0)
    assert not np.array_equal(a, b)
    state.on_scene(scene((18, 30)))
    state.on_belief(belief_msg(peaked((18, 30), (17, 29))))
    c, _ = composer.render(state, 0.0)
    m = composer.heat_map(state, SCREEN[0])
    assert m.view.grid == (18, 30) and inside(hottest_box(c), m.cell_rect((17, 29)))
