"""The placement model's belief update against hand computations, per observation kind and
likelihood profile; the `paper` profile's flaw."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from placemate.processes.planner.model import ModelConfig, Observation, PlacementModel
from placemate.runtime.belief import confusion_degree
from placemate.runtime.grid import Grid
from placemate.runtime.messages import DIRECTIONS, Ref

pytestmark = pytest.mark.timeout(30)

# A 2 x 3 grid over a 0.4 m x 0.6 m table: 0.2 m cells, centres at x in {0.1, 0.3},
# y in {0.1, 0.3, 0.5}; index = ix * 3 + iy.
GRID = Grid((0.4, 0.6), (2, 3))
CENTERS = [(0.1, 0.1), (0.1, 0.3), (0.1, 0.5), (0.3, 0.1), (0.3, 0.3), (0.3, 0.5)]
PRIOR = np.array([0.3, 0.1, 0.1, 0.2, 0.2, 0.1])
N = 6


def model(profile: str, objects: dict[str, tuple[float, float]] | None = None,
          **kw: float) -> PlacementModel:
    return PlacementModel(GRID, objects or {}, ModelConfig(profile=profile, **kw))  # type: ignore[arg-type]


def predicted(b: np.ndarray, k: float = 0.995) -> list[float]:
    """Eq. 2 by hand: stay with k, else any other cell with (1-k)/(n-1)."""
    return [k * b[i] + sum((1 - k) / (N - 1) * b[j] for j in range(N) if j != i) for i in range(N)]


def normalised(values: list[float]) -> np.ndarray:
    total = sum(values)
    return np.array([v / total for v in values])


def test_transition_alone() -> None:
    m = model("calibrated")
    out = m.update(PRIOR, Observation(), None, None)
    assert np.allclose(out, predicted(PRIOR))


def on_table_mass(centre: float, side: float, sigma: float, margin: float = 0.15) -> float:
    """P(-margin <= centre + sigma * Z <= side + margin) for a standard normal Z."""
    r = math.sqrt(2) * sigma
    return 0.5 * (math.erf((side + margin - centre) / r) - math.erf((-margin - centre) / r))


@pytest.mark.parametrize("profile", ["calibrated", "paper"])
def test_pointing_update(profile: str) -> None:
    m = model(profile)
    target, sigma, frames = (0.12, 0.34), 0.12, 3
    lik = []
    for cx, cy in CENTERS:
        gauss = math.exp(-((cx - target[0]) ** 2 + (cy - target[1]) ** 2) / (2 * sigma**2))
        if profile == "paper":
            lik.append(gauss**frames)  # every frame counts (eq. 10 per frame)
        else:  # one aggregated target, a 10% outlier floor uniform over the 0.24 m^2 table,
            # the Gaussian renormalised to its mass within the pointing margin around the table
            # (targets farther off are never seen)
            on_table = on_table_mass(cx, 0.4, sigma) * on_table_mass(cy, 0.6, sigma)
            lik.append(0.9 * gauss / (2 * math.pi * sigma**2 * on_table) + 0.1 / 0.24)
    expected = normalised([p * q for p, q in zip(predicted(PRIOR), lik, strict=True)])
    out = m.update(PRIOR, Observation(pointing=target, pointing_frames=frames), None, None)
    assert np.allclose(out, expected)


@pytest.mark.parametrize(("profile", "answer", "hit", "miss"), [
    ("calibrated", True, 0.9, 0.1),
    ("calibrated", False, 0.1, 0.9),
    ("paper", True, 0.99, 0.01 / 5),  # eq. 6
    ("paper", False, 0.01, 0.99 / 5),  # eq. 7
])
def test_answer_update(profile: str, answer: bool, hit: float, miss: float) -> None:
    m = model(profile)
    hovered = (1, 1)  # index 4
    lik = [hit if i == 4 else miss for i in range(N)]
    expected = normalised([p * q for p, q in zip(predicted(PRIOR), lik, strict=True)])
    out = m.update(PRIOR, Observation(answer=answer), hovered, None)
    assert np.allclose(out, expected)


def test_answer_without_hover_is_ignored() -> None:
    m = model("calibrated")
    out = m.update(PRIOR, Observation(answer=True), None, None)
    assert np.allclose(out, predicted(PRIOR))


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


def test_referring_update_paper() -> None:
    # "left of the spoon and in front of the bowl": eq. 9 per relation, the two multiplied.
    m = model("paper", {"spoon": (0.25, 0.45), "bowl": (0.05, 0.25)})  # cells (1,2), (0,1)
    lo = 0.01 / 5
    left_of_spoon = [0.99 if iy < 2 else lo for _, iy in [GRID.cell(i) for i in range(N)]]
    front_of_bowl = [0.99 if ix > 0 else lo for ix, _ in [GRID.cell(i) for i in range(N)]]
    lik = [a * b for a, b in zip(left_of_spoon, front_of_bowl, strict=True)]
    expected = normalised([p * q for p, q in zip(predicted(PRIOR), lik, strict=True)])
    obs = Observation(refs=(Ref("left", "spoon"), Ref("front", "bowl")))
    out = m.update(PRIOR, obs, None, None)
    assert np.allclose(out, expected)


def test_referring_update_calibrated() -> None:
    # Soft boundaries: membership sigmoid((distance beyond the reference - half a cell) /
    # 0.04 m), the relation stated with 0.9 where it holds and 0.1 where it does not.
    spoon = (0.25, 0.45)
    m = model("calibrated", {"spoon": spoon})
    left = [0.1 + 0.8 * sigmoid((spoon[1] - cy - 0.1) / 0.04) for _, cy in CENTERS]
    near = [0.1 + 0.8 * math.exp(-((cx - spoon[0]) ** 2 + (cy - spoon[1]) ** 2) / (2 * 0.2**2))
            for cx, cy in CENTERS]
    lik = [a * b for a, b in zip(left, near, strict=True)]
    expected = normalised([p * q for p, q in zip(predicted(PRIOR), lik, strict=True)])
    obs = Observation(refs=(Ref("left", "spoon"), Ref("near", "spoon")))
    assert np.allclose(m.update(PRIOR, obs, None, None), expected)


@pytest.mark.parametrize("profile", ["calibrated", "paper"])
def test_attentive_reference_uses_the_held_position(profile: str) -> None:
    # "a little to the right" of the held object over cell (0, 1): right is +y.
    m = model(profile)
    held = (0.1, 0.3)
    out = m.update(PRIOR, Observation(refs=(Ref("right", "robot"),)), None, held)
    if profile == "paper":
        lik = [0.99 if GRID.cell(i)[1] > 1 else 0.01 / 5 for i in range(N)]
    else:
        lik = [0.1 + 0.8 * sigmoid((cy - held[1] - 0.1) / 0.04) for _, cy in CENTERS]
    expected = normalised([p * q for p, q in zip(predicted(PRIOR), lik, strict=True)])
    assert np.allclose(out, expected)
    # The held object's own cell is not to its right: "a little to the right" counts against it.
    here = GRID.index(GRID.cell_of(held))
    assert lik[here] < 0.2
    # Without a held position (or with an unknown object) the relation says nothing.
    nothing = Observation(refs=(Ref("right", "robot"), Ref("left", "teapot")))
    assert np.allclose(m.update(PRIOR, nothing, None, None), predicted(PRIOR))


def test_all_kinds_multiply() -> None:
    m = model("calibrated", {"spoon": (0.25, 0.45)})
    parts = [
        Observation(pointing=(0.3, 0.2)),
        Observation(answer=False),
        Observation(refs=(Ref("behind", "spoon"),)),
    ]
    ll = sum(m.loglik(o, (0, 0), None) for o in parts)
    together = Observation(pointing=(0.3, 0.2), answer=False, refs=(Ref("behind", "spoon"),))
    assert np.allclose(m.loglik(together, (0, 0), None), ll)


def test_paper_profile_flaw_no_raises_the_rejected_cell() -> None:
    # The printed eq. 7's flaw (docs/planner.md): with n > 100 cells it gives the rejected cell 0.01 but every
    # other cell 0.99 / (n - 1) < 0.01, so "no" raises the very cell the person rejected.
    grid = Grid((1.135, 1.88), (9, 15))
    hovered = (4, 7)
    h = grid.index(hovered)
    rng = np.random.default_rng(3)
    belief = rng.dirichlet(np.ones(grid.n))
    for profile, rises in (("paper", True), ("calibrated", False)):
        m = PlacementModel(grid, {}, ModelConfig(profile=profile))
        before = m.predict(belief)[h]
        after = m.update(belief, Observation(answer=False), hovered, None)[h]
        assert (after > before) == rises, profile


def test_paper_profile_one_phrase_all_but_decides() -> None:
    # Eq. 9's likelihood ratio is 0.99 / (0.01 / (n - 1)), about 13,000 at n = 135.
    grid = Grid((1.135, 1.88), (9, 15))
    objects = {"fork": (0.55, 0.95)}
    paper = PlacementModel(grid, objects, ModelConfig(profile="paper"))
    calibrated = PlacementModel(grid, objects, ModelConfig(profile="calibrated"))
    obs = Observation(refs=(Ref("on", "fork"),))
    fork = grid.index(grid.cell_of(objects["fork"]))
    assert paper.update(paper.uniform(), obs, None, None)[fork] > 0.98
    assert calibrated.update(calibrated.uniform(), obs, None, None)[fork] < 0.2


def test_bad_input_is_named() -> None:
    m = model("calibrated")
    with pytest.raises(ValueError, match="belief"):
        m.update(np.ones(5), Observation(), None, None)
    with pytest.raises(ValueError, match="pointing"):
        Observation(pointing=(float("nan"), 0.0))
    with pytest.raises(ValueError, match="profile"):
        ModelConfig(profile="thesis")
    with pytest.raises(ValueError, match="answer_error"):
        ModelConfig(answer_error=0.7)


@pytest.mark.parametrize("profile", ["calibrated", "paper"])
def test_lookahead_tables_match_the_update(profile: str) -> None:
    # The solver's precomputed tables hold the same likelihoods the update applies.
    m = model(profile, {"spoon": (0.25, 0.45)})
    robot = m.robot_relation_table()
    objects = m.object_relation_table
    for i, d in enumerate(("left", "right", "front", "behind", "on", "near")):
        assert np.allclose(objects[i], np.exp(m.loglik(Observation(refs=(Ref(d, "spoon"),)),
                                                       None, None)))
        for h in range(N):
            held = GRID.center(GRID.cell(h))
            ll = m.loglik(Observation(refs=(Ref(d, "robot"),)), None, held)
            assert np.allclose(robot[h, i], np.exp(ll))
    lik, gen = m.pointing_table
    for j in range(N):
        ll = m.loglik(Observation(pointing=GRID.center(GRID.cell(j))), None, None)
        assert np.allclose(lik[j] / lik[j].max(), np.exp(ll - ll.max()))
    assert np.allclose(gen.sum(axis=1), 1.0)


def test_calibrated_pointing_knows_the_tracker_sees_only_the_table() -> None:
    # A goal in a corner cell: the targets the tracker reports (those on the table or within
    # the 0.15 m margin around it) lean inward; the calibrated likelihood, renormalised to
    # that area, still finds the corner.
    grid = Grid((1.135, 1.88), (9, 15))
    m = PlacementModel(grid, {}, ModelConfig())
    goal = grid.center((0, 14))
    rng = np.random.default_rng(4)
    b = m.uniform()
    seen = 0
    while seen < 60:
        x, y = rng.normal(goal, 0.12)
        if -0.15 <= x <= 1.135 + 0.15 and -0.15 <= y <= 1.88 + 0.15:
            b = m.update(b, Observation(pointing=(float(x), float(y))), None, None)
            seen += 1
    assert grid.cell(int(np.argmax(b))) == (0, 14)
    assert m.on_table[grid.index((0, 14))] == pytest.approx(
        on_table_mass(goal[0], 1.135, 0.12) * on_table_mass(goal[1], 1.88, 0.12))


coords = st.tuples(st.floats(-0.2, 0.6), st.floats(-0.2, 0.8))
refs = st.lists(st.builds(Ref, st.sampled_from(DIRECTIONS), st.sampled_from(["spoon", "robot"])),
                max_size=3)


@settings(max_examples=60, deadline=None)
@given(
    profile=st.sampled_from(["calibrated", "paper"]),
    weights=st.lists(st.floats(0.0, 1.0), min_size=N, max_size=N).filter(lambda w: sum(w) > 0),
    pointing=st.none() | coords,
    frames=st.integers(1, 90),
    answer=st.none() | st.booleans(),
    said=refs,
    hovered=st.none() | st.sampled_from([GRID.cell(i) for i in range(N)]),
    held=st.none() | coords,
)
def test_every_update_is_a_distribution(profile: str, weights: list[float],
                                        pointing: tuple[float, float] | None, frames: int,
                                        answer: bool | None, said: list[Ref],
                                        hovered: tuple[int, int] | None,
                                        held: tuple[float, float] | None) -> None:
    m = model(profile, {"spoon": (0.25, 0.45)})
    obs = Observation(pointing=pointing, answer=answer, refs=tuple(said), pointing_frames=frames)
    out = m.update(np.array(weights), obs, hovered, held)
    assert out.shape == (N,) and np.all(np.isfinite(out)) and np.all(out >= 0)
    assert out.sum() == pytest.approx(1.0)
    assert 0 <= confusion_degree(out) <= 119
