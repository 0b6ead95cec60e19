"""The simulated person: parameters, determinism, streams, behaviour, sentences that parse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placemate.drivers.sim.person import (
    PERSON_PRESETS,
    REPORTED_MARGIN,
    PersonParams,
    SimulatedPerson,
    relation_holds,
)
from placemate.drivers.sim.scenario import make_scenario
from placemate.processes.speech.parser import parse
from placemate.runtime.config import DEFAULT_OBJECTS
from placemate.runtime.grid import Grid
from placemate.runtime.messages import ROBOT_REF, Action, Goal, Ref, Scenario

pytestmark = pytest.mark.timeout(30)

GRID = Grid((1.135, 1.88), (9, 15))
OBJECTS = {o.name: o.xy for o in DEFAULT_OBJECTS}


def hover(step: int, cell: tuple[int, int]) -> Action:
    return Action(0, step, "hover", cell, GRID.center(cell), "here?")


def person(goals: tuple[Goal, ...], seed: int = 7, **params: float) -> SimulatedPerson:
    scenario = Scenario(goals=goals, seed=seed, person=PersonParams(**params).to_mapping())
    return SimulatedPerson(scenario, OBJECTS, GRID)


def test_overrides_parse_presets_and_keys() -> None:
    p = PersonParams.from_overrides("differs, p_point=0.5")
    assert p.point_bias_x == 0.05 and p.point_sigma == 0.18 and p.p_misheard == 0.1
    assert p.p_wrong_ref == 0.1 and p.p_point == 0.5
    assert PersonParams.from_overrides("") == PersonParams()
    assert PersonParams.from_overrides({"p_refer": 1}) == PersonParams(p_refer=1.0)
    assert set(PERSON_PRESETS) >= {"model", "differs"}


@pytest.mark.parametrize(
    ("text", "names"),
    [
        ("p_pointt=0.5", "p_pointt"),
        ("p_point=lots", "p_point"),
        ("p_point=1.5", "p_point"),
        ("point_sigma=-0.1", "point_sigma"),
        ("nonsense", "preset"),
        ("p_point=nan", "p_point"),
    ],
)
def test_bad_overrides_name_the_key(text: str, names: str) -> None:
    with pytest.raises(ValueError, match=names):
        PersonParams.from_overrides(text)


def test_mapping_round_trip_and_rejects_non_numbers() -> None:
    p = PersonParams(p_point=0.3, point_bias_y=-0.02)
    assert PersonParams.from_mapping(p.to_mapping()) == p
    with pytest.raises(ValueError, match="person.p_answer"):
        PersonParams.from_mapping({"p_answer": "often"})
    with pytest.raises(ValueError, match="person.p_answer"):
        PersonParams.from_mapping({"p_answer": True})


def test_deterministic_and_streams_agree_with_act() -> None:
    scenario = make_scenario("complex", 11, None, GRID, PersonParams(p_refer=0.8))
    a = SimulatedPerson(scenario, OBJECTS, GRID)
    b = SimulatedPerson(scenario, OBJECTS, GRID)
    for step in range(30):
        action = hover(step, (step % 9, step % 15)) if step % 3 else None
        held = None if action is None else GRID.center((step % 9, step % 15))
        act = a.act(step, action, held)
        assert act == b.act(step, action, held)
        # Asking the streams alone, in another order, gives the same answers.
        assert b.speech(step, action, held) == (act.text, act.answer, act.refs)
        assert b.pointing(step) == act.pointing


def test_pointing_statistics_follow_the_parameters() -> None:
    goal = (0.55, 0.94)
    p = person((Goal(goal, 0),), p_point=0.7, point_sigma=0.05, point_bias_x=0.03,
               point_bias_y=-0.02)
    points = [p.pointing(s) for s in range(4000)]
    seen = np.array([xy for xy in points if xy is not None])
    assert abs(len(seen) / len(points) - 0.7) < 0.03
    offset = seen.mean(axis=0) - np.array(goal)
    assert np.allclose(offset, [0.03, -0.02], atol=0.005)
    assert np.allclose(seen.std(axis=0), [0.05, 0.05], atol=0.005)


def test_outliers_widen_the_tails() -> None:
    goal = (0.55, 0.94)
    calm = person((Goal(goal, 0),), p_point=1.0, point_sigma=0.05)
    wild = person((Goal(goal, 0),), p_point=1.0, point_sigma=0.05, p_outlier=0.2)

    def far(p: SimulatedPerson) -> float:
        pts = [p.pointing(s) for s in range(2000)]
        d = [math.dist(xy, goal) if xy is not None else math.inf for xy in pts]
        return sum(x > 0.25 for x in d) / len(d)

    assert far(calm) < 0.005
    assert far(wild) > 0.1


def test_pointing_far_off_the_table_is_not_seen() -> None:
    # As the tracker reports them: off the table within REPORTED_MARGIN, not beyond.
    p = person((Goal((0.02, 0.02), 0),), p_point=1.0, point_sigma=0.1)
    points = [p.pointing(s) for s in range(500)]
    assert any(xy is None for xy in points)
    assert any(xy is not None and min(xy) < 0 for xy in points)
    m = REPORTED_MARGIN
    for xy in points:
        if xy is not None:
            assert -m <= xy[0] <= 1.135 + m and -m <= xy[1] <= 1.88 + m


def test_answers_yes_only_over_the_goal_cell() -> None:
    goal_cell = (4, 7)
    p = person((Goal(GRID.center(goal_cell), 0),), p_answer=1.0, p_refer=0.0)
    assert p.speech(0, None, None) == (None, None, ())
    assert p.speech(1, hover(0, goal_cell), GRID.center(goal_cell))[:2] == ("yes", True)
    assert p.speech(2, hover(1, (4, 8)), GRID.center((4, 8)))[:2] == ("no", False)


def test_misheard_answers_flip_at_the_rate() -> None:
    goal_cell = (4, 7)
    p = person((Goal(GRID.center(goal_cell), 0),), p_answer=1.0, p_refer=0.0, p_misheard=0.2)
    answers = [p.speech(s, hover(s, goal_cell), None)[1] for s in range(3000)]
    assert abs(answers.count(False) / len(answers) - 0.2) < 0.03


def test_true_references_hold_and_wrong_ones_do_not() -> None:
    goal = (0.95, 0.30)
    cell = max(GRID.cell_size)
    honest = person((Goal(goal, 0),), p_refer=1.0, p_attentive=0.0, p_compound=0.5)
    liar = person((Goal(goal, 0),), p_refer=1.0, p_attentive=0.0, p_wrong_ref=1.0)
    two = 0
    for s in range(300):
        refs = honest.speech(s, None, None)[2]
        assert refs
        two += len(refs) == 2
        assert all(relation_holds(r.dir, goal, OBJECTS[r.ref], cell) for r in refs)
        wrong = liar.speech(s, None, None)[2]
        assert len(wrong) == 1
        assert not relation_holds(wrong[0].dir, goal, OBJECTS[wrong[0].ref], cell)
    assert 100 < two < 200


def test_relations_need_a_clear_margin() -> None:
    cell = 0.125
    spoon = (0.80, 1.45)
    assert relation_holds("left", (0.80, 1.38), spoon, cell)
    assert not relation_holds("left", (0.80, 1.40), spoon, cell)  # 5 cm: not clearly left
    assert relation_holds("front", (0.90, 1.45), spoon, cell)
    assert relation_holds("behind", (0.70, 1.45), spoon, cell)
    assert relation_holds("right", (0.10, 1.60), spoon, cell)
    assert relation_holds("on", (0.82, 1.47), spoon, cell)
    assert relation_holds("near", (0.88, 1.52), spoon, cell)
    assert not relation_holds("near", (0.95, 1.60), spoon, cell)
    with pytest.raises(ValueError, match="direction"):
        relation_holds("above", (0, 0), spoon, cell)


def test_attentive_corrections_point_from_the_held_object_to_the_goal() -> None:
    goal_cell = (6, 3)
    p = person((Goal(GRID.center(goal_cell), 0),), p_refer=1.0, p_attentive=1.0, p_answer=0.0,
               p_compound=0.0)
    assert p.speech(0, hover(0, (6, 9)), GRID.center((6, 9)))[2] == (Ref("left", ROBOT_REF),)
    assert p.speech(1, hover(0, (6, 1)), GRID.center((6, 1)))[2] == (Ref("right", ROBOT_REF),)
    assert p.speech(2, hover(0, (2, 3)), GRID.center((2, 3)))[2] == (Ref("front", ROBOT_REF),)
    assert p.speech(3, hover(0, (8, 4)), GRID.center((8, 4)))[2] == (Ref("behind", ROBOT_REF),)
    # Over the goal already: no correction, an object relation instead.
    refs = p.speech(4, hover(0, goal_cell), GRID.center(goal_cell))[2]
    assert refs and all(r.ref != ROBOT_REF for r in refs)
    both = person((Goal(GRID.center(goal_cell), 0),), p_refer=1.0, p_attentive=1.0,
                  p_compound=1.0)
    refs = both.speech(5, hover(0, (8, 9)), GRID.center((8, 9)))[2]
    assert refs == (Ref("left", ROBOT_REF), Ref("behind", ROBOT_REF))


def test_hesitant_before_the_switch_points_at_the_first_goal() -> None:
    first, second = (0.2, 0.3), (0.9, 1.6)
    p = person((Goal(first, 0), Goal(second, 4)), p_point=1.0, point_sigma=0.0, p_refer=1.0,
               p_answer=1.0)
    for step in range(4):
        assert p.hesitant(step) and p.goal(step) == first
        act = p.act(step, hover(step, GRID.cell_of(first)), first)
        assert act.pointing == first and act.answer is None and act.refs == () and act.text is None
    act = p.act(4, hover(4, GRID.cell_of(second)), second)
    assert not p.hesitant(4) and act.pointing == second and act.answer is True
    assert p.final_goal() == second


def test_every_sentence_parses_to_what_the_person_means() -> None:
    names = sorted(OBJECTS)
    rng = np.random.default_rng(0)
    for trial in range(20):
        scenario = make_scenario("simple", trial, None, GRID,
                                 PersonParams(p_refer=0.9, p_compound=0.5, p_wrong_ref=0.2))
        p = SimulatedPerson(scenario, OBJECTS, GRID)
        for step in range(20):
            cell = (int(rng.integers(9)), int(rng.integers(15)))
            text, answer, refs = p.speech(step, hover(step, cell), GRID.center(cell))
            if text is None:
                continue
            expression = parse(text, names)
            assert (expression.affirm, expression.refs) == (answer, refs), text
