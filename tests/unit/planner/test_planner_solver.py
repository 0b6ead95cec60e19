"""The belief sparse sampling solver: exact finite-horizon value iteration on a two-cell
problem, the sampled solver against the exact mode, determinism, candidate restrictions,
and the trial state machine."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from placemate.processes.planner.model import ModelConfig, Observation, PlacementModel
from placemate.processes.planner.solver import Decision, Solver, SolverConfig
from placemate.processes.planner.trial import TrialCore, kinds_of
from placemate.runtime.grid import Grid
from placemate.runtime.messages import Ref

pytestmark = pytest.mark.timeout(60)

TWO = Grid((0.2, 0.1), (2, 1))  # cells (0,0) and (1,0), centres 0.1 m apart along x
GAMMA = 0.9


def two_cell_generative(profile: str, cfg: ModelConfig) -> tuple[list[list[float]], float, float]:
    """By hand: p(points at cell j | goal g) for the two cells (the pointing likelihood at
    the cell centres, normalised over j), and p(yes | goal hovered), p(yes | elsewhere)."""
    centres = [(0.05, 0.05), (0.15, 0.05)]
    area = 0.2 * 0.1
    r = math.sqrt(2) * cfg.sigma
    # The calibrated Gaussian is renormalised to its mass within the pointing margin around
    # the 0.2 m x 0.1 m table.
    m = cfg.pointing_margin
    on_x = [0.5 * (math.erf((0.2 + m - x) / r) - math.erf((-m - x) / r)) for x, _ in centres]
    on_y = 0.5 * (math.erf((0.1 + m - 0.05) / r) - math.erf((-m - 0.05) / r))
    lik = [[0.0, 0.0], [0.0, 0.0]]  # lik[j][g]
    for j, (jx, jy) in enumerate(centres):
        for g, (gx, gy) in enumerate(centres):
            gauss = math.exp(-((jx - gx) ** 2 + (jy - gy) ** 2) / (2 * cfg.sigma**2))
            gauss /= 2 * math.pi * cfg.sigma**2
            lik[j][g] = gauss if profile == "paper" else (
                (1 - cfg.point_outlier) * gauss / (on_x[g] * on_y) + cfg.point_outlier / area)
    gen = [[lik[j][g] / (lik[0][g] + lik[1][g]) for j in range(2)] for g in range(2)]  # gen[g][j]
    if profile == "paper":
        return gen, 0.99, 0.01
    return gen, 1 - cfg.answer_error, cfg.answer_error


def value_iteration(m: PlacementModel, b: np.ndarray, depth: int, horizon: int,
                    use_answers: bool, place_min: float) -> dict[str, float]:
    """Plain finite-horizon value iteration over the belief MDP from `b`: every discrete
    observation (pointing at cell 0, 1 or not at all; no answer, no, yes) enumerated.
    PLACE applies only where the belief is at least `place_min`."""
    cfg = m.config
    gen, yes_hit, yes_miss = two_cell_generative(cfg.profile, cfg)
    c = int(np.argmax(b))
    good, bad = (4.0, -2.0) if horizon == 1 else (-1.0, -2.0)
    q = {
        "wait": -3.0,
        "hover": good * b[c] + bad * (1 - b[c]),
        "place": 5.0 * b[c] - 20.0 * (1 - b[c]) if b[c] >= place_min else -math.inf,
    }
    if depth == 1:
        return q
    prior = m.predict(b)
    for action in ("wait", "hover"):
        hovered = (c, 0) if action == "hover" else None
        future = 0.0
        pointings: list[tuple[int | None, list[float]]] = [
            (None, [1 - cfg.point_rate] * 2),
            *((j, [cfg.point_rate * gen[g][j] for g in range(2)]) for j in range(2)),
        ]
        rate = cfg.answer_rate if (use_answers and hovered is not None) else 0.0
        p_yes = [yes_hit if g == c else yes_miss for g in range(2)]
        answers: list[tuple[bool | None, list[float]]] = [
            (None, [1 - rate] * 2),
            (False, [rate * (1 - p_yes[g]) for g in range(2)]),
            (True, [rate * p_yes[g] for g in range(2)]),
        ]
        for j, pj in pointings:
            for ans, pa in answers:
                p_obs = sum(prior[g] * pj[g] * pa[g] for g in range(2))
                if p_obs == 0:
                    continue
                obs = Observation(pointing=None if j is None else TWO.center((j, 0)), answer=ans)
                child = m.update(b, obs, hovered, None)
                future += p_obs * max(value_iteration(m, child, depth - 1, horizon,
                                                      use_answers, place_min).values())
        q[action] += GAMMA * future
    return q


BELIEFS = [(0.5, 0.5), (0.7, 0.3), (0.2, 0.8), (0.9, 0.1), (0.96, 0.04), (0.995, 0.005)]


@pytest.mark.parametrize("profile", ["calibrated", "paper"])
@pytest.mark.parametrize("kinds", ["G", "GY"])
@pytest.mark.parametrize("horizon", [1, 2, 3])
@pytest.mark.parametrize("place_min", [0.0, 0.95])
def test_two_cell_exact_matches_value_iteration(profile: str, kinds: str, horizon: int,
                                                place_min: float) -> None:
    m = PlacementModel(TWO, {}, ModelConfig(profile=profile))
    solver = Solver(m, SolverConfig(horizon=horizon, exact=True, place_min=place_min), kinds)
    for pair in BELIEFS:
        b = np.array(pair)
        q_vi = value_iteration(m, b, horizon, horizon, "Y" in kinds, place_min)
        q = solver.q_values(b, None)  # [wait, hover argmax, place argmax]
        assert q == pytest.approx([q_vi["wait"], q_vi["hover"], q_vi["place"]], abs=1e-9)
        best = max(q_vi, key=lambda a: q_vi[a])
        d = solver.decide(b, None)
        assert d.kind == best
        assert d.value == pytest.approx(q_vi[best], abs=1e-9)
        if best != "wait":
            assert d.cell == (int(np.argmax(b)), 0)


def test_the_choices_change_with_the_belief() -> None:
    # The two-cell problem is not trivial: it hovers while unsure and places once sure.
    m = PlacementModel(TWO, {}, ModelConfig())
    solver = Solver(m, SolverConfig(horizon=2, exact=True), "GY")
    assert solver.decide(np.array([0.6, 0.4]), None).kind == "hover"
    assert solver.decide(np.array([0.999, 0.001]), None) == Decision(
        "place", (0, 0), pytest.approx(solver.q_values(np.array([0.999, 0.001]), None)[2]))
    # The calibrated profile places only from a belief of 0.95 on (the paper's rewards alone
    # would place from about 0.8); the paper profile keeps the thesis's solver as it is.
    assert solver.place_min == 0.95
    fairly_sure = np.array([0.9, 0.1])
    assert solver.decide(fairly_sure, None).kind == "hover"
    no_precondition = Solver(m, SolverConfig(horizon=2, exact=True, place_min=0.0), "GY")
    assert no_precondition.decide(fairly_sure, None).kind == "place"
    # A decision's own precondition (the step limit's falling one) replaces the configured one.
    assert solver.decide(fairly_sure, None, place_min=0.85).kind == "place"
    paper = PlacementModel(TWO, {}, ModelConfig(profile="paper"))
    assert Solver(paper, SolverConfig(), "GY").place_min == 0.0


@pytest.mark.parametrize("profile", ["calibrated", "paper"])
def test_two_cell_sampled_agrees_with_exact(profile: str) -> None:
    m = PlacementModel(TWO, {}, ModelConfig(profile=profile))
    exact = Solver(m, SolverConfig(horizon=2, exact=True), "GY")
    sampled = Solver(m, SolverConfig(horizon=2, width=40_000, seed=5), "GY")
    for pair in BELIEFS:
        b = np.array(pair)
        assert sampled.q_values(b, None) == pytest.approx(exact.q_values(b, None), abs=0.04)


def test_sampled_agrees_with_exact_with_speech_and_objects() -> None:
    grid = Grid((0.6, 0.6), (3, 3))
    m = PlacementModel(grid, {"cup": (0.1, 0.5)}, ModelConfig())
    exact = Solver(m, SolverConfig(horizon=2, exact=True), "GYR")
    sampled = Solver(m, SolverConfig(horizon=2, width=30_000, seed=1), "GYR")
    rng = np.random.default_rng(0)
    for _ in range(4):
        b = rng.dirichlet(np.full(grid.n, 0.3))
        held = (0.3, 0.3)
        q_exact = exact.q_values(b, held)
        assert sampled.q_values(b, held) == pytest.approx(q_exact, abs=0.05)


def run_trial(seed: int, config: str = "GYR") -> Iterator[tuple[Decision, np.ndarray]]:
    grid = Grid((1.135, 1.88), (9, 15))
    m = PlacementModel(grid, {"fork": (0.55, 0.95), "cup": (0.25, 1.60)}, ModelConfig())
    core = TrialCore(m, SolverConfig(horizon=3, width=4, seed=seed), config, held_xy=(0.4, 1.7))
    rng = np.random.default_rng(99)  # the observations are the same in every run
    goal = (0.62, 1.31)
    while not core.done and core.step_index < 25:
        answer = None
        if core.hovered is not None:
            answer = grid.cell_of(goal) == core.hovered
        pointing = tuple(rng.normal(goal, 0.15))
        refs = (Ref("right", "fork"),) if core.step_index % 3 == 0 else ()
        d = core.step(Observation(pointing=(pointing[0], pointing[1]), answer=answer, refs=refs))
        yield d, core.belief.copy()


def test_same_seed_same_actions() -> None:
    first = list(run_trial(seed=11))
    second = list(run_trial(seed=11))
    assert [d for d, _ in first] == [d for d, _ in second]
    assert all(np.array_equal(a, b) for (_, a), (_, b) in zip(first, second, strict=True))
    assert first[-1][0].kind == "place"


def test_trial_uses_only_the_configured_kinds() -> None:
    grid = Grid((1.135, 1.88), (9, 15))
    m = PlacementModel(grid, {"fork": (0.55, 0.95)}, ModelConfig())
    g_only = TrialCore(m, SolverConfig(), "G-HF")
    full = TrialCore(m, SolverConfig(), "GYR")
    obs = Observation(refs=(Ref("left", "fork"),))
    assert np.allclose(g_only.preview(obs), m.uniform())
    assert not np.allclose(full.preview(obs), m.uniform())
    assert kinds_of("GY-H") == "GY"
    with pytest.raises(ValueError, match="config"):
        kinds_of("XYZ")


def test_answer_refers_to_the_previous_hover() -> None:
    grid = Grid((1.135, 1.88), (9, 15))
    m = PlacementModel(grid, {}, ModelConfig())
    core = TrialCore(m, SolverConfig(horizon=2), "GY")
    first = core.step(Observation(pointing=(0.5, 0.9)))
    assert first.kind == "hover" and first.cell is not None
    assert core.held_xy == grid.center(first.cell)
    h = grid.index(first.cell)
    before = core.belief[h]
    second = core.step(Observation(answer=False))
    assert core.belief[h] < before
    assert second.cell != first.cell  # "no" moves the next hover elsewhere


def test_candidates_top_x_and_valid_cells() -> None:
    grid = Grid((0.6, 0.6), (3, 3))
    m = PlacementModel(grid, {}, ModelConfig())
    b = np.array([0.05, 0.3, 0.05, 0.05, 0.25, 0.05, 0.05, 0.15, 0.05])
    valid = np.ones((3, 3), dtype=bool)
    valid[0, 1] = False  # the argmax cell is out of reach
    d = Solver(m, SolverConfig(horizon=1), "GY", valid).decide(b, None)
    assert d.kind == "hover" and d.cell == (1, 1)
    wide = Solver(m, SolverConfig(horizon=1, top_x=0.34), "GY")  # ceil(0.34 * 9) = 4 cells
    q = wide.q_values(b, None)
    assert q.shape == (1 + 2 * 4,)
    with pytest.raises(ValueError, match="kinds"):
        Solver(m, SolverConfig(), "GR")
    with pytest.raises(ValueError, match="valid"):
        Solver(m, SolverConfig(), "G", np.zeros((3, 3), dtype=bool))
