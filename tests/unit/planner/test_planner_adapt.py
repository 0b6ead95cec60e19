"""Learning the person: the joint belief over pointing hypotheses and the goal, the profile
update at a trial's end, and the trial core that uses both."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from placemate.processes.planner.adapt import (
    Evidence,
    JointBelief,
    learn,
    person_model,
    trial_belief,
    within_cell,
)
from placemate.processes.planner.model import ModelConfig, Observation, PlacementModel
from placemate.processes.planner.profile import (
    ERROR_BOUNDS,
    OFFSETS,
    SPREADS,
    PersonProfile,
    hypothesis_arrays,
)
from placemate.processes.planner.solver import SolverConfig
from placemate.processes.planner.trial import SILENT_HOVERS, TrialCore
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Ref

pytestmark = pytest.mark.timeout(60)

GRID = Grid((1.135, 1.88), (9, 15))
OBJECTS = {"cup": (0.5, 0.5), "fork": (0.8, 1.4)}
MODEL = PlacementModel(GRID, OBJECTS, ModelConfig())


def profile_at(ox: float, oy: float, spread: float) -> PersonProfile:
    """A profile sure of one pointing hypothesis."""
    dx, dy, s = hypothesis_arrays()
    w = ((np.abs(dx - ox) < 1e-9) & (np.abs(dy - oy) < 1e-9) & (np.abs(s - spread) < 1e-9)).astype(float)
    return dataclasses.replace(PersonProfile.neutral("p"), weights=w + 1e-12)


def test_one_hypothesis_without_offset_is_the_models_own_update() -> None:
    joint = JointBelief(MODEL, (0.0,), (0.0,), (MODEL.config.sigma,), np.ones(1))
    belief = MODEL.uniform()
    steps = [
        (Observation(pointing=(0.3, 0.9)), None, None),
        (Observation(pointing=(0.35, 0.8), answer=False), (2, 7), (0.3, 0.9)),
        (Observation(answer=True, refs=(Ref("left", "fork"),)), (2, 6), (0.3, 0.8)),
        (Observation(refs=(Ref("front", "robot"),)), (2, 6), (0.3, 0.8)),
    ]
    for obs, hovered, held in steps:
        joint.update(obs, hovered, held)
        belief = MODEL.update(belief, obs, hovered, held)
        np.testing.assert_allclose(joint.marginal, belief, rtol=1e-9, atol=1e-12)


def test_a_streak_of_yeses_counts_less_than_independent_ones() -> None:
    """With ε_a unknown (Beta, the new person's prior), each yes over the same cell multiplies
    its odds by less than the one before: answers wrong under every other goal make a large
    ε_a likelier there. The first yes counts as the prior's mean says; a preview changes
    nothing."""
    wrong, right = PersonProfile.neutral().answer_errors
    joint = JointBelief(MODEL, (0.0,), (0.0,), (MODEL.config.sigma,), np.ones(1), (wrong, right))
    h, other = GRID.index((4, 7)), GRID.index((1, 1))
    yes = Observation(answer=True)
    joint.posterior(yes, (4, 7), None)
    assert not joint.wrong.any() and not joint.right.any()
    gains = []
    for _ in range(4):
        before = joint.marginal[h] / joint.marginal[other]
        joint.update(yes, (4, 7), None)
        gains.append(joint.marginal[h] / joint.marginal[other] / before)
    first = right / wrong
    assert gains[0] == pytest.approx(first, rel=0.02)  # the goal's transition aside
    assert all(later < earlier for earlier, later in zip(gains, gains[1:], strict=False))
    assert gains[-1] > (1.0 - ERROR_BOUNDS[1]) / ERROR_BOUNDS[1]  # the bound: never deaf
    assert joint.right[h] == 4 and joint.wrong[other] == 4


def test_the_answers_so_far_decide_what_the_next_yes_is_worth() -> None:
    """Against a goal it does not hover, a yes over cell h is worth (1 − ε_h) / ε_other, each
    ε the Beta predictive given the answers so far under that goal: after two noes elsewhere
    (right under both goals) a yes counts more than a first one, after a yes elsewhere (wrong
    under both) less."""
    counts = PersonProfile.neutral().answer_errors
    h, third = GRID.index((4, 7)), GRID.index((1, 1))

    def gain_after(answers: list[tuple[bool, tuple[int, int]]]) -> float:
        joint = JointBelief(MODEL, (0.0,), (0.0,), (MODEL.config.sigma,), np.ones(1), counts)
        for answer, cell in answers:
            joint.update(Observation(answer=answer), cell, None)
        before = joint.marginal[h] / joint.marginal[third]
        joint.update(Observation(answer=True), (4, 7), None)
        return float(joint.marginal[h] / joint.marginal[third] / before)

    wrong, right = counts
    first = gain_after([])
    assert first == pytest.approx(right / wrong, rel=0.02)  # the goal's transition aside
    after_noes = gain_after([(False, (2, 2)), (False, (6, 12))])
    assert after_noes == pytest.approx((right + 2) / wrong, rel=0.02)
    after_yes = gain_after([(True, (2, 2))])
    assert after_yes == pytest.approx((right / (wrong + right + 1)) / ((wrong + 1) / (wrong + right + 1)),
                                      rel=0.02)
    assert after_yes < first < after_noes


def test_a_yes_tells_the_offset_the_pointings_alone_cannot() -> None:
    """Pointing 8 cm in +x and -8 cm in y of the goal: pointings alone leave the offset at its
    prior; yes answers over the goal's cell pin it down (to within what the prior's pull
    toward no offset leaves after 26 pointings)."""
    goal = GRID.center((4, 7))
    aim = (goal[0] + 0.08, goal[1] - 0.08)
    joint = trial_belief(MODEL, PersonProfile.neutral(), identifiable=True)
    dx, dy, _ = hypothesis_arrays()
    for _ in range(6):
        joint.update(Observation(pointing=aim), None, None)
    w = joint.hypothesis_weights
    assert abs(w @ dx) < 0.01 and abs(w @ dy) < 0.01
    for _ in range(20):
        joint.update(Observation(pointing=aim, answer=True), (4, 7), goal)
    w = joint.hypothesis_weights
    assert w @ dx == pytest.approx(0.08, abs=0.02)
    assert w @ dy == pytest.approx(-0.08, abs=0.02)
    assert int(np.argmax(joint.marginal)) == GRID.index((4, 7))


def test_learn_keeps_the_offset_and_counts_a_misheard_answer() -> None:
    goal_cell = (3, 9)
    goal = GRID.center(goal_cell)
    aim = (goal[0] - 0.08, goal[1] + 0.04)
    trace = [Evidence(Observation(pointing=aim), None, None)]
    trace += [Evidence(Observation(pointing=aim, answer=True), goal_cell, goal) for _ in range(24)]
    # A "no" over the goal after many yeses over it: all but surely misheard.
    trace.append(Evidence(Observation(pointing=aim, answer=False), goal_cell, goal))
    before = PersonProfile.neutral("ann")
    after = learn(before, person_model(MODEL, before), trace)
    assert after.trials == 1 and after.person == "ann"
    # One trial cannot tell the person's offset from where in its cell the goal was: the
    # offset moves part of the way.
    ox, oy = after.offset()
    assert -0.08 < ox < -0.015 and 0.005 < oy < 0.04
    wrong = after.answer_errors[0] - before.answer_errors[0]
    right = after.answer_errors[1] - before.answer_errors[1]
    # Nearly all the belief ends on the goal (a little stays elsewhere: the goal may move,
    # and answers wrong under another goal say that ε_a would be large there, up to 0.3).
    assert wrong == pytest.approx(1.0, abs=0.15) and right == pytest.approx(24.0, abs=0.15)
    assert after.answers == (before.answers[0] + 25, before.answers[1])
    # About one wrong in 25 on top of the prior's 1.2 in 10.
    assert after.answer_error == pytest.approx(2.2 / 35.0, abs=0.005)


def test_trials_with_goals_all_over_their_cells_tell_the_persons_offset() -> None:
    """The person points 8 cm in -x and 4 cm in +y of goals anywhere in their cells (each
    trial one goal, a yes to its cell every step)."""
    p = PersonProfile.neutral("ann")
    places = [(-0.05, 0.03), (0.04, -0.05), (0.0, 0.0), (0.05, 0.05), (-0.03, -0.04),
              (0.02, -0.01), (-0.05, 0.05), (0.05, -0.03)]
    for i, (ux, uy) in enumerate(places):
        cell = (2 + i % 5, 3 + i)
        cx, cy = GRID.center(cell)
        aim = (cx + ux - 0.08, cy + uy + 0.04)
        trace = [Evidence(Observation(pointing=aim, answer=True), cell, (cx, cy))
                 for _ in range(20)]
        p = learn(p, person_model(MODEL, p), trace)
    ox, oy = p.offset()
    assert ox == pytest.approx(-0.08, abs=0.02) and oy == pytest.approx(0.04, abs=0.02)


def test_error_rates_stay_within_their_bounds_however_often_the_person_errs() -> None:
    # "Yes" to two cells far apart, in turn: half the answers must be wrong.
    cells = [(1, 2), (7, 12)]
    trace = [Evidence(Observation(answer=True), cells[i % 2], GRID.center(cells[i % 2]))
             for i in range(40)]
    p = PersonProfile.neutral("bob")
    for _ in range(5):
        p = learn(p, person_model(MODEL, p), trace)
    assert p.answer_error == ERROR_BOUNDS[1]
    assert p.trials == 5


def test_a_trials_offsets_add_where_in_its_cell_the_goal_is() -> None:
    """A person sure to point without offset: a trial's offsets spread over a cell's width
    (a 12.6 x 12.5 cm cell: the lattice's 0 and +-4 cm alike, +-8 cm a little)."""
    w = within_cell(profile_at(0.0, 0.0, SPREADS[0]).weights, GRID)
    dx, dy, s = hypothesis_arrays()
    on_x = [float(w[(np.abs(dx - o) < 1e-9) & (np.abs(dy) < 1e-9) & (s == SPREADS[0])][0])
            for o in OFFSETS]
    i = OFFSETS.index(0.0)
    assert on_x[i - 1] == pytest.approx(on_x[i], rel=1e-6) == pytest.approx(on_x[i + 1], rel=1e-6)
    assert 0 < on_x[i - 2] < 0.1 * on_x[i] and on_x[i - 3] < 1e-9
    assert w.sum() == pytest.approx(1.0)


def test_a_gesture_only_trial_applies_only_an_offset_the_profile_is_sure_of() -> None:
    unsure = PersonProfile.neutral()
    assert unsure.sure_offset() == (0.0, 0.0)
    sure = profile_at(0.08, -0.08, SPREADS[0])
    assert sure.sure_offset() == pytest.approx((0.08, -0.08), abs=1e-6)
    joint = trial_belief(MODEL, sure, identifiable=False)
    assert joint.hypothesis_weights.shape == (1,)


def test_a_learned_profile_sharpens_the_next_trial_with_pointing_alone() -> None:
    """With the person's offset known, a gesture-only trial aims at the right cell."""
    goal_cell = (4, 7)
    goal = GRID.center(goal_cell)
    aim = (goal[0] + 0.08, goal[1] - 0.08)
    beliefs = {}
    for name, profile in (("neutral", PersonProfile.neutral()),
                          ("learned", profile_at(0.08, -0.08, SPREADS[0]))):
        core = TrialCore(MODEL, SolverConfig(seed=1), "G", profile=profile)
        for _ in range(8):
            core.step(Observation(pointing=aim))
            if core.done:
                break
        beliefs[name] = core.belief
    assert int(np.argmax(beliefs["learned"])) == GRID.index(goal_cell)
    assert int(np.argmax(beliefs["neutral"])) != GRID.index(goal_cell)


def test_the_paper_profile_does_not_adapt() -> None:
    paper = PlacementModel(GRID, OBJECTS, ModelConfig(profile="paper"))
    profile = PersonProfile.neutral("carl")
    core = TrialCore(paper, SolverConfig(), "GY", profile=profile)
    assert core.joint is None and core.model is paper
    core.step(Observation(pointing=(0.5, 0.5)))
    assert core.learned() is profile


def test_a_resumed_belief_restarts_the_hypotheses_at_the_profile() -> None:
    core = TrialCore(MODEL, SolverConfig(), "GYR")
    belief = np.zeros(GRID.n)
    belief[GRID.index((2, 2))] = 1.0
    core.belief = belief
    np.testing.assert_allclose(core.belief, belief)
    assert core.joint is not None
    prior = within_cell(PersonProfile.neutral().weights, GRID)
    np.testing.assert_allclose(core.joint.hypothesis_weights, prior / prior.sum())
    with pytest.raises(ValueError, match="belief"):
        core.belief = np.zeros(GRID.n)


def test_a_profile_with_impossible_hypotheses_still_learns() -> None:
    """Weights of exactly 0 (a file may hold them) stay finite through a trial's update."""
    w = np.zeros_like(PersonProfile.neutral().weights)
    w[10] = 1.0
    p = dataclasses.replace(PersonProfile.neutral("dan"), weights=w)
    xy = GRID.center((3, 3))
    after = learn(p, person_model(MODEL, p), [Evidence(Observation(pointing=xy, answer=True),
                                                       (3, 3), xy)])
    assert np.all(np.isfinite(after.weights)) and after.weights.sum() == pytest.approx(1.0)


def test_a_person_who_never_answers_is_planned_for_as_in_a_gesture_only_trial() -> None:
    """A replayed person points at one cell and never answers: on the joint belief alone no
    cell could reach the PLACE precondition (every offset explains the pointings); after
    SILENT_HOVERS unanswered hovers the trial plans with the profile's offset as known, and
    places there."""
    goal = (4, 7)
    core = TrialCore(MODEL, SolverConfig(horizon=2, width=8, seed=0), "GYR")
    rng = np.random.default_rng(0)
    joint_max = []
    for _ in range(60):
        xy = GRID.center(goal) + 0.05 * rng.standard_normal(2)
        decision = core.step(Observation(pointing=(float(xy[0]), float(xy[1]))))
        assert core.joint is not None
        joint_max.append(float(core.joint.marginal.max()))
        if decision.kind == "place":
            break
    assert (decision.kind, decision.cell) == ("place", goal)
    assert core.silent >= SILENT_HOVERS and not core.answered and core.planned is core.known
    assert max(joint_max) < 0.95  # the joint belief alone would have kept asking


def test_an_answer_plans_on_the_joint_belief_again() -> None:
    core = TrialCore(MODEL, SolverConfig(horizon=1, width=4, seed=0), "GY")
    point = Observation(pointing=GRID.center((4, 7)))
    while core.silent < SILENT_HOVERS:
        if core.step(point).kind == "place":
            break
    assert core.silent >= SILENT_HOVERS and core.planned is core.known
    hovered = core.hovered
    assert hovered is not None
    core.step(dataclasses.replace(point, answer=hovered == (4, 7)))
    assert core.answered and core.known is None and core.planned is core.joint
    assert core.belief is core.joint.marginal  # type: ignore[union-attr]
