"""The in-process evaluator steps a trial as the planner process does (`reach.Limits`): with
goals the arm cannot reach the robot offers the nearest reachable cell and a yes places
there; every trial ends at the step limit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from placemate.app.eval_cli import cli
from placemate.app.evaluation import EvalSettings, Evaluator, format_table, unreachable_goals
from placemate.drivers.sim.person import PersonParams, SimulatedPerson
from placemate.processes.planner.reach import NOTICE
from placemate.runtime.config import SceneConfig, TableConfig
from placemate.runtime.messages import Action

pytestmark = pytest.mark.timeout(60)

REACHED = np.zeros((9, 15), dtype=bool)
REACHED[:, :8] = True  # the arm reaches the cells with iy < 8


def evaluator(trials: int, max_steps: int = 150) -> Evaluator:
    settings = EvalSettings(configs=("GYR",), tasks=("simple",), goal_jitter=1.0, trials=trials,
                            max_steps=max_steps)
    return Evaluator(settings, valid=REACHED, goal_cells=~REACHED)


def test_an_unreachable_goal_is_offered_and_placed_at_the_nearest_reachable_cell() -> None:
    ev = evaluator(trials=10)
    rows, results = ev.run()
    for r in results:
        goal = ev.grid.cell_of(r.goal_xy)
        assert not REACHED[goal] and not r.reachable
        if r.placed:
            assert r.reason == "nearest_reachable" and REACHED[ev.grid.cell_of(r.placed_xy)]
            assert r.nearest == (ev.grid.cell_of(r.placed_xy) == ev.grid.nearest_valid(REACHED, goal))
    nearest = [r for r in results if r.nearest]
    assert len(nearest) >= 8
    assert rows[0].unreachable == 10 and rows[0].nearest == len(nearest)
    assert f"{len(nearest)} of 10 unreachable goals" in format_table(rows)


def test_the_step_limit_ends_an_evaluated_trial() -> None:
    r = evaluator(trials=1, max_steps=2).run_trial("GYR", "simple", 0)
    assert (r.placed, r.success, r.reason, r.steps) == (False, False, "max_steps", 2)


def test_reachable_goals_are_placed_for_the_goal() -> None:
    ev = Evaluator(EvalSettings(configs=("GYR",), tasks=("simple",), trials=5), valid=REACHED)
    for trial in range(5):
        r = ev.run_trial("GYR", "simple", trial)
        assert r.reachable and not r.nearest
        assert r.reason == ("goal" if r.placed else "max_steps")


def test_the_person_takes_an_offer_about_their_goal_and_declines_another() -> None:
    ev = evaluator(trials=1)
    scenario = ev.scenario("simple", 0)
    person = SimulatedPerson(scenario, ev.objects, ev.grid, PersonParams(p_answer=1.0))
    goal = ev.grid.cell_of(scenario.goals[0].xy)
    offered = ev.grid.nearest_valid(REACHED, goal)

    def offer(there: tuple[int, int]) -> Action:
        return Action(trial=0, step=0, kind="hover", cell=offered, xy=ev.grid.center(offered),
                      question="Should I put the box here?", say=NOTICE, unreachable=there)

    far = ((goal[0] + 4) % 9, goal[1])
    assert person.speech(1, offer(goal), None)[1] is True
    assert person.speech(2, offer(far), None)[1] is False
    plain = Action(trial=0, step=0, kind="hover", cell=offered, xy=ev.grid.center(offered),
                   question="Should I put the box here?")
    assert person.speech(3, plain, None)[1] is False  # a hover that is no offer: not the goal


def test_unreachable_goals_come_from_outside_the_clearance_map(tmp_path: Path) -> None:
    valid, goals, note = unreachable_goals(TableConfig(), SceneConfig(), tmp_path)
    assert valid.shape == (9, 15) and not (valid & goals).any() and (valid | goals).all()
    assert f"the {int(goals.sum())} cells the arm cannot reach" in note
    ev = Evaluator(EvalSettings(configs=("GYR",), tasks=("simple",), trials=3), valid=valid,
                   goal_cells=goals)
    for trial in range(3):
        assert not valid[ev.grid.cell_of(ev.scenario("simple", trial).goals[0].xy)]


def test_the_command_draws_goals_only_where_the_arm_cannot_reach(tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    assert cli(["--goals", "unreachable", "--configs", "GYR", "--tasks", "simple", "--trials", "2",
                "--goal-jitter", "1", "--quiet", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert "cells the arm cannot reach" in doc["goals"]
    (row,) = doc["results"]
    assert row["unreachable"] == 2 and row["nearest"] == sum(t["nearest"] for t in row["per_trial"])
