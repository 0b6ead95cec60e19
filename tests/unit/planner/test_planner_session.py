"""One planner trial (`TrialSession`) on fake clocks: start, observations, steps, the arm's
reports, the end, the checkpoint and the resume from it, and preview pacing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placemate.processes.planner.arm_link import ArmLink
from placemate.processes.planner.checkpoint import Checkpoint, Pending
from placemate.processes.planner.model import ModelConfig, PlacementModel
from placemate.processes.planner.session import (
    End,
    PreviewPacer,
    Setup,
    TrialSession,
    action_message,
    belief_message,
    held_xy,
)
from placemate.processes.planner.solver import SolverConfig
from placemate.runtime.grid import Grid
from placemate.runtime.messages import ArmState, Ref, TrialControl

pytestmark = pytest.mark.timeout(60)

GRID = Grid((1.135, 1.88), (9, 15))
MODEL = PlacementModel(GRID, {"bowl": (0.30, 0.45), "cup": (0.25, 1.60)}, ModelConfig())
LEFT_HALF = np.zeros(GRID.shape, dtype=bool)
LEFT_HALF[:, :8] = True  # the arm reaches the cells with iy < 8
START = TrialControl(cmd="start", trial=4, config="GY", task="simple")
WALL0 = 1765530000.0


class Clocks:
    """A monotonic and a wall clock that the test moves together."""

    def __init__(self) -> None:
        self.now = 50.0

    def monotonic(self) -> float:
        return self.now

    def wall(self) -> float:
        return WALL0 + self.now


def setup(clocks: Clocks, valid: np.ndarray | None = LEFT_HALF) -> Setup:
    return Setup(MODEL, lambda trial: SolverConfig(horizon=1, width=4, seed=trial), valid, 0.15, "box",
                 clock=clocks.monotonic, wall=clocks.wall)


def arm_state(last_id: int | None, ee: tuple[float, float, float], holding: bool = True, ok: bool = True,
              target: tuple[float, float] | None = None,
              placed: tuple[float, float] | None = None) -> ArmState:
    return ArmState(joints={}, ee=ee, holding=holding, busy=False, last_id=last_id, last_ok=ok,
                    error=None if ok else "unreachable", target=target, placed=placed)


def begin(clocks: Clocks, valid: np.ndarray | None = LEFT_HALF) -> tuple[TrialSession, ArmLink]:
    link = ArmLink(clocks.monotonic, 1000, timeout=30.0)
    return TrialSession.begin(setup(clocks, valid), START, link, None), link


def finish(t: TrialSession, link: ArmLink, ee: tuple[float, float, float], **kw: object) -> End | None:
    """The arm reports the outstanding command done at `ee`."""
    p = link.pending
    assert p is not None
    link.send()
    state = arm_state(p.id, ee, **kw)  # type: ignore[arg-type]
    done = link.on_state(state)
    assert done is not None
    return t.arm_done(done, state)


def test_a_trial_begins_uniform_with_the_arm_sent_home() -> None:
    t, link = begin(Clocks())
    assert np.allclose(t.core.belief, 1 / GRID.n) and t.step_index == 0
    assert link.pending == Pending(1000, "home", None)
    cp = t.checkpoint()
    assert (cp.control, cp.started, cp.step, cp.pending, cp.next_id) == (START, WALL0 + 50.0, 0,
                                                                        Pending(1000, "home", None), 1001)


def test_pointings_far_off_the_table_are_not_taken() -> None:
    t, _ = begin(Clocks())
    assert t.add_pointing((-0.1, 0.5)) and t.add_pointing((1.135 + 0.15, 1.88))  # within the margin
    assert not t.add_pointing((-0.2, 0.5)) and not t.add_pointing((0.5, 2.1))
    assert len(t.window.targets) == 2


def test_the_preview_follows_the_window_and_is_recomputed_only_after_new_observations() -> None:
    t, _ = begin(Clocks())
    assert np.allclose(t.preview(), 1 / GRID.n)
    t.add_pointing(GRID.center((3, 5)))
    first = t.preview()
    assert GRID.cell(int(np.argmax(first))) == (3, 5)
    assert t.preview() is first
    t.add_expression(None, (Ref("near", "bowl"),))
    assert t.preview() is not first


def test_a_step_hovers_only_where_the_arm_reaches() -> None:
    clocks = Clocks()
    for valid, hovered_at in ((None, (3, 12)), (LEFT_HALF, None)):
        t, link = begin(clocks, valid)
        assert finish(t, link, (0.38, 1.77, 0.12)) is None  # home done
        for _ in range(5):
            t.add_pointing(GRID.center((3, 12)))
        step = t.step()
        assert step.index == 0 and step.moves and step.decision.kind == "hover"
        cell = step.decision.cell
        assert cell is not None
        if hovered_at is not None:
            assert cell == hovered_at
        else:
            assert LEFT_HALF[cell]
        assert link.pending is not None and link.pending.kind == "hover"
        assert link.pending.xy == GRID.center(cell)
        assert t.window.empty and np.array_equal(t.preview(), step.belief)


def test_after_a_hover_the_object_is_where_the_arm_reports_it() -> None:
    t, link = begin(Clocks())
    finish(t, link, (0.38, 1.77, 0.12))
    t.add_pointing(GRID.center((3, 5)))
    step = t.step()
    assert step.decision.cell == (3, 5)
    # Safer actions moved the hover one cell over: the next yes/no is about that cell.
    moved = GRID.center((4, 5))
    assert finish(t, link, (moved[0], moved[1], 0.3), target=moved) is None
    assert t.core.held_xy == moved and t.core.hovered == (4, 5)


def test_the_trial_ends_placed_where_the_object_came_to_rest_or_aborted_on_a_failed_place() -> None:
    for kw, end in (({"placed": (0.45, 0.7)}, End("placed", (0.45, 0.7), "goal")),
                    ({}, End("placed", (0.5, 0.6), "goal")),  # no report of where: the commanded xy
                    ({"ok": False}, End("aborted", None, "arm_failed"))):
        t, link = begin(Clocks())
        finish(t, link, (0.38, 1.77, 0.12))
        t.command("place", (0.5, 0.6))
        assert finish(t, link, (0.5, 0.6, 0.3), holding=False, **kw) == end


def test_a_failed_hover_goes_on() -> None:
    t, link = begin(Clocks())
    finish(t, link, (0.38, 1.77, 0.12))
    t.command("hover", (0.5, 0.6))
    assert finish(t, link, (0.38, 1.77, 0.12), ok=False) is None


def test_after_an_arm_restart_the_object_is_put_back_where_the_trial_holds_it() -> None:
    t, link = begin(Clocks())
    assert t.arm_restarted()  # the home command is outstanding: resend it
    finish(t, link, (0.38, 1.77, 0.12))
    t.add_pointing(GRID.center((3, 5)))
    t.step()
    finish(t, link, (0.44, 0.69, 0.3))  # the hover is done
    at = (0.44, 0.69)
    assert t.misplaced(arm_state(None, (0.38, 1.77, 0.12))) is None  # nothing to check yet
    assert not t.arm_restarted()
    assert t.misplaced(arm_state(None, (0.44, 0.70, 0.3))) is None  # it is there
    assert not t.arm_restarted()
    assert t.misplaced(arm_state(None, (0.38, 1.77, 0.12))) == at  # at neutral: hover again
    assert t.misplaced(arm_state(None, (0.38, 1.77, 0.12))) is None  # checked once
    assert not t.arm_restarted()
    t.command("hover", at)  # a new command puts the arm where the trial wants it
    assert t.misplaced(arm_state(None, (0.38, 1.77, 0.12))) is None


def test_a_checkpoint_resumes_into_the_same_trial_with_its_command_in_flight() -> None:
    clocks = Clocks()
    t, link = begin(clocks)
    finish(t, link, (0.38, 1.77, 0.12))
    t.add_pointing(GRID.center((3, 5)))
    step = t.step()
    clocks.now += 7.0
    saved = t.checkpoint()
    cp = Checkpoint.from_json(saved.to_json(), GRID.shape)  # as the file would give it back
    # The restarted planner's clocks: monotonic from another origin, the same wall clock.
    clocks.now += 2.0
    restarted = Clocks()
    restarted.now = clocks.now
    new_link = ArmLink(lambda: 0.0, 10, timeout=30.0)
    r = TrialSession.resume(setup(restarted), cp, new_link)
    assert r.trial == 4 and r.step_index == 1 and r.core.last_action == step.decision
    assert np.allclose(r.core.belief, t.core.belief) and r.core.held_xy == t.core.held_xy
    assert new_link.pending == link.pending and new_link.next_id == link.next_id
    assert r.duration() == pytest.approx(9.0)  # counted from the original start
    assert r.checkpoint().started == t.started_wall


def test_messages_of_a_step() -> None:
    b = np.full(GRID.n, 1 / GRID.n)
    b[17] += 0.1
    b /= b.sum()
    m = belief_message(4, 2, GRID, b, committed=True)
    assert m.argmax == GRID.cell(17) and m.committed and m.shape == (9, 15)
    assert math.isclose(sum(np.frombuffer(m.probs, dtype="<f4")), 1.0, rel_tol=1e-5)
    t, _ = begin(Clocks())
    t.add_pointing(GRID.center((3, 5)))
    d = t.step().decision
    a = action_message(4, 0, GRID, d, "box")
    assert (a.kind, a.cell, a.xy, a.question) == ("hover", (3, 5), GRID.center((3, 5)),
                                                  "Should I put the box here?")
    assert held_xy(arm_state(None, (0.5, 0.6, 0.3)), GRID) == (0.5, 0.6)
    assert held_xy(arm_state(None, (0.5, 0.6, 0.3), holding=False), GRID) is None
    assert held_xy(arm_state(None, (-0.2, 0.6, 0.3)), GRID) is None


def test_previews_of_a_burst_coalesce_and_keep_a_minimum_gap() -> None:
    clocks = Clocks()
    pacer = PreviewPacer(clocks.monotonic, min_gap=0.002)
    assert pacer.request() == 0.0  # right after the queued observations
    assert pacer.request() is None  # the rest of the burst rides on it
    pacer.fired()
    pacer.published()
    clocks.now += 0.0005
    assert pacer.request() == pytest.approx(0.0015)  # not sooner than the gap
    assert pacer.request() is None
    pacer.fired()
    clocks.now += 0.0015
    pacer.published()
    clocks.now += 0.01
    assert pacer.request() == 0.0
