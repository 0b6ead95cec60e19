"""What the arm cannot do (`reach`) and the step limit, in one planner trial on fake clocks:
the robot offers the nearest reachable cell when the belief holds the goal out of reach,
places there after a yes, and ends a trial at `max_steps` by taking the object home (or by
placing its best guess, which the falling PLACE precondition leads to)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from placemate.processes.planner.arm_link import ArmLink
from placemate.processes.planner.model import ModelConfig, Observation, PlacementModel
from placemate.processes.planner.reach import NOTICE, PLACE_FLOOR, UNREACHABLE_MIN, Limits, Offer, Reach
from placemate.processes.planner.session import End, TrialSession, action_message
from placemate.processes.planner.solver import SolverConfig
from placemate.processes.planner.trial import TrialCore
from placemate.runtime.messages import Action, Header, decode, encode
from tests.unit.planner.test_planner_session import GRID, LEFT_HALF, MODEL, START, Clocks, finish, setup

pytestmark = pytest.mark.timeout(60)

HOME_EE = (0.38, 1.77, 0.12)
GOAL = (3, 12)  # out of reach: the arm reaches iy < 8
NEAREST = (3, 7)


def begin(clocks: Clocks, max_steps: int = 150) -> tuple[TrialSession, ArmLink]:
    s = dataclasses.replace(setup(clocks), max_steps=max_steps, reach=Reach(GRID, LEFT_HALF, UNREACHABLE_MIN))
    link = ArmLink(clocks.monotonic, 1000, timeout=30.0)
    t = TrialSession.begin(s, START, link, None)
    assert finish(t, link, HOME_EE) is None
    return t, link


def at(cell: tuple[int, int]) -> tuple[float, float, float]:
    x, y = GRID.center(cell)
    return (x, y, 0.15)


def point_until_offer(t: TrialSession, link: ArmLink, limit: int = 10) -> int:
    """Point at GOAL step after step, saying no to every hover, until the robot offers."""
    for i in range(limit):
        for _ in range(5):
            t.add_pointing(GRID.center(GOAL))
        if t.core.hovered is not None:
            t.add_expression(False, ())
        step = t.step()
        if step.decision.cell is not None:
            assert finish(t, link, at(step.decision.cell)) is None
        if step.offer is not None:
            return i
    raise AssertionError(f"no offer after {limit} steps")


def test_the_offer_is_the_reachable_cell_nearest_to_an_unreachable_argmax() -> None:
    reach = Reach(GRID, LEFT_HALF, 0.9)
    b = np.full(GRID.n, 0.01 / GRID.n)
    b[GRID.index(GOAL)] += 0.99
    assert reach.offer(b) == Offer(NEAREST, GOAL)
    b = np.full(GRID.n, 1.0 / GRID.n)
    assert reach.offer(b) is None  # most cells are out of reach, but the mass is not concentrated
    b = np.full(GRID.n, 0.01 / GRID.n)
    b[GRID.index((3, 5))] += 0.99
    assert reach.offer(b) is None  # the likeliest cell is reachable
    with pytest.raises(ValueError, match="unreachable_min"):
        Reach(GRID, LEFT_HALF, 0.4)


def test_the_robot_says_it_cannot_reach_and_places_at_the_nearest_cell_after_a_yes() -> None:
    t, link = begin(Clocks())
    point_until_offer(t, link)
    assert t.offer == Offer(NEAREST, GOAL)
    assert link.pending is None  # the hover is done
    a = action_message(START.trial, t.step_index - 1, GRID, t.core.last_action, "box", t.offer)  # type: ignore[arg-type]
    assert (a.kind, a.cell, a.unreachable, a.say) == ("hover", NEAREST, GOAL, NOTICE)
    assert a.question == "Should I put the box here?"
    assert decode(Action, encode(a, Header(1.0, "planner", 0)))[1] == a
    t.add_pointing(GRID.center(GOAL))
    t.add_expression(True, ())
    step = t.step()
    assert (step.decision.kind, step.decision.cell, step.offer) == ("place", NEAREST, Offer(NEAREST, GOAL))
    assert link.pending is not None and link.pending.kind == "place"
    assert link.pending.xy == pytest.approx(GRID.center(NEAREST))
    # The yes accepted the offer: it is no evidence that the goal is there.
    assert GRID.cell(int(np.argmax(step.belief))) == GOAL
    end = finish(t, link, at(NEAREST), holding=False)
    assert end == End("placed", GRID.center(NEAREST), "nearest_reachable")


def test_no_answer_keeps_the_offer_and_a_no_leaves_that_goal_to_the_solver() -> None:
    t, link = begin(Clocks())
    point_until_offer(t, link)
    t.add_pointing(GRID.center(GOAL))
    step = t.step()  # no answer: the robot asks again
    assert step.decision.kind == "hover" and step.offer == Offer(NEAREST, GOAL)
    assert finish(t, link, at(NEAREST)) is None
    for _ in range(3):
        t.add_pointing(GRID.center(GOAL))
        t.add_expression(False, ())
        step = t.step()
        assert step.offer is None and step.decision.kind != "place"
        if step.decision.cell is not None:
            assert LEFT_HALF[step.decision.cell]
            assert finish(t, link, at(step.decision.cell)) is None


def test_the_offer_survives_a_restart_from_the_checkpoint() -> None:
    clocks = Clocks()
    t, link = begin(clocks)
    point_until_offer(t, link)
    back = TrialSession.resume(t.setup, t.checkpoint(), ArmLink(clocks.monotonic, 5000, timeout=30.0))
    assert back.offer == Offer(NEAREST, GOAL)
    back.add_expression(True, ())
    assert back.step().decision.kind == "place"


def test_at_the_step_limit_the_robot_says_so_goes_home_and_the_trial_ends_aborted() -> None:
    clocks = Clocks()
    t, link = begin(clocks, max_steps=3)
    kinds = []
    for _ in range(3):
        step = t.step()  # nobody says or points anything
        kinds.append(step.decision.kind)
        if step.decision.kind == "hover" and step.decision.cell is not None:
            assert finish(t, link, at(step.decision.cell)) is None
    assert kinds[-1] == "home" and "home" not in kinds[:-1] and step.index == 2
    assert link.pending is not None and (link.pending.kind, link.pending.xy) == ("home", None)
    a = action_message(START.trial, step.index, GRID, step.decision, "box", step.offer)
    assert (a.kind, a.cell, a.xy, a.question) == ("home", None, None, None)
    last = t.last_action()  # what a process that comes back mid-trial is told
    assert last is not None and last.kind == "home"
    assert a.say is not None and "3 steps" in a.say
    # A restart while the arm goes home ends the trial the same way.
    back = TrialSession.resume(t.setup, t.checkpoint(), ArmLink(clocks.monotonic, 5000, timeout=30.0))
    assert finish(back, back.link, HOME_EE) == End("aborted", None, "max_steps")
    assert finish(t, link, HOME_EE, ok=False) == End("aborted", None, "max_steps")


def test_a_place_at_the_last_step_is_not_cut_short() -> None:
    t, link = begin(Clocks(), max_steps=1)
    b = np.full(GRID.n, 0.001 / GRID.n)
    b[GRID.index((3, 5))] += 0.999
    t.core.belief = b
    step = t.step()
    assert step.decision.kind == "place" and step.decision.cell == (3, 5)


def test_the_offer_adds_up_the_unreachable_cells_that_share_a_nearest_reachable_cell() -> None:
    """A belief not yet settled between two unreachable neighbours: offered when both have
    the same nearest reachable cell, not while they have different ones."""
    reach = Reach(GRID, LEFT_HALF, UNREACHABLE_MIN)
    b = np.full(GRID.n, 0.01 / GRID.n)
    b[GRID.index((3, 12))] += 0.5
    b[GRID.index((3, 13))] += 0.49  # the same row: both nearest to (3, 7)
    assert reach.offer(b) == Offer(NEAREST, GOAL)
    b = np.full(GRID.n, 0.01 / GRID.n)
    b[GRID.index((3, 12))] += 0.5
    b[GRID.index((4, 12))] += 0.49  # the next row: nearest to (4, 7)
    assert reach.offer(b) is None


def test_the_place_precondition_falls_over_the_last_third_of_the_step_budget() -> None:
    core = TrialCore(MODEL, SolverConfig(), "G")
    limits = Limits(core, None, 30)
    thresholds = []
    for _ in range(30):
        thresholds.append(limits.place_min())
        core.step_index += 1
    assert thresholds[:20] == [0.95] * 20  # the solver's own until the last 10 steps
    assert thresholds[20:] == sorted(thresholds[20:], reverse=True)
    assert thresholds[20] < 0.95 and thresholds[-1] == pytest.approx(PLACE_FLOOR)
    paper = TrialCore(PlacementModel(GRID, {}, ModelConfig(profile="paper")), SolverConfig(), "G")
    assert Limits(paper, None, 30).place_min() == 0.0  # no precondition stays none


def test_at_the_step_limit_a_best_guess_is_placed_not_taken_home() -> None:
    goal = GRID.center((2, 5))
    sure = Limits(TrialCore(MODEL, SolverConfig(), "G"), None, 3)
    for _ in range(3):
        d = sure.step(Observation(pointing=goal))
    # Three pointings leave the belief short of 0.95 but more likely right than wrong.
    assert 0.5 < float(sure.core.belief.max()) < 0.95
    assert (d.kind, d.cell, sure.core.done, sure.at_limit) == ("place", (2, 5), True, False)
    unsure = Limits(TrialCore(MODEL, SolverConfig(), "G"), None, 3)
    for _ in range(3):
        d = unsure.step(Observation())
    assert d.kind == "home" and unsure.at_limit
