"""The in-process evaluation: intervals, trials, the table, the JSON and the plots."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from placemate.app.eval_cli import cli
from placemate.app.evaluation import (
    ArmModel,
    EvalSettings,
    Evaluator,
    arm_model,
    constant_motion_time,
    format_table,
    reachable_cells,
    results_json,
    t_interval,
    wilson,
)
from placemate.drivers.sim.person import PersonParams
from placemate.runtime.config import SceneConfig, TableConfig

pytestmark = pytest.mark.timeout(60)


def test_wilson_matches_the_textbook_values() -> None:
    iv = wilson(40, 50)
    assert iv.mean == 0.8
    assert iv.low == pytest.approx(0.6696, abs=1e-4) and iv.high == pytest.approx(0.8876, abs=1e-4)
    assert wilson(50, 50).low == pytest.approx(0.9287, abs=1e-4) and wilson(50, 50).high == 1.0
    assert wilson(0, 50).low == 0.0 and wilson(0, 50).high == pytest.approx(0.0713, abs=1e-4)
    with pytest.raises(ValueError, match="successes"):
        wilson(3, 2)


def test_t_interval_matches_the_textbook_values() -> None:
    iv = t_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    half = 2.7764451 * math.sqrt(2.5) / math.sqrt(5)
    assert iv.mean == 3.0
    assert iv.low == pytest.approx(3.0 - half) and iv.high == pytest.approx(3.0 + half)
    assert t_interval([0.0, 0.0, 9.0], floor=0.0).low == 0.0
    assert t_interval([2.0]) == t_interval([2.0, 2.0])
    assert t_interval([1.0, math.nan, 3.0]) == t_interval([1.0, 3.0])
    empty = t_interval([math.nan])
    assert math.isnan(empty.mean) and empty.to_json() == {"mean": None, "low": None, "high": None}


def test_constant_motion_model_grows_with_distance() -> None:
    near = constant_motion_time("hover", (0.0, 0.0, 0.15), (0.1, 0.0, 0.15))
    far = constant_motion_time("hover", (0.0, 0.0, 0.15), (1.0, 0.0, 0.15))
    assert 0 < near < far
    assert constant_motion_time("place", (0, 0, 0.15), (0, 0, 0.15)) > near


def test_trials_are_deterministic_paired_and_measured() -> None:
    settings = EvalSettings(configs=("G", "GYR"), tasks=("complex",), trials=4, seed=3)
    ev = Evaluator(settings, arm=ArmModel())
    assert ev.scenario("complex", 2) == Evaluator(settings).scenario("complex", 2)
    a = [ev.run_trial("GYR", "complex", i) for i in range(4)]
    b = [Evaluator(settings).run_trial("GYR", "complex", i) for i in range(4)]
    assert a == b
    for r in a:
        assert r.steps >= 1
        assert r.time_s >= r.steps * settings.step_period
        goal = ev.scenario("complex", r.trial).goals[-1].xy
        assert r.goal_xy == goal
        assert r.error_cm == pytest.approx(100 * math.dist(goal, r.placed_xy))
        assert r.success == (r.placed and r.error_cm <= 100 * ev.grid.ade + 1e-9)


def test_a_trial_that_never_places_is_a_failure() -> None:
    settings = EvalSettings(configs=("G",), tasks=("simple",), trials=3, max_steps=1)
    rows, results = Evaluator(settings).run()
    assert all(not r.placed and not r.success and r.steps == 1 for r in results)
    assert rows[0].unplaced == 3 and rows[0].success.mean == 0.0


def test_speech_helps_the_default_person() -> None:
    settings = EvalSettings(configs=("GYR",), tasks=("simple",), trials=20)
    rows, _ = Evaluator(settings).run()
    assert rows[0].success.mean >= 0.95
    assert rows[0].steps.mean <= 8


def test_progress_and_table() -> None:
    settings = EvalSettings(configs=("GY",), tasks=("simple", "complex"), trials=2)
    seen: list[tuple[int, int, str]] = []
    rows, results = Evaluator(settings).run(lambda d, t, label: seen.append((d, t, label)))
    assert [s[0] for s in seen] == [1, 2, 3, 4] and all(s[1] == 4 for s in seen)
    assert len(rows) == 2 and len(results) == 4
    table = format_table(rows, thesis=True)
    assert "simple" in table and "complex" in table and "thesis" in table
    doc = results_json(settings, rows)
    assert doc["profile"] == "calibrated" and doc["horizon"] == 2 and doc["width"] == 8
    assert doc["person"] == PersonParams().to_mapping()
    assert {r["task"] for r in doc["results"]} == {"simple", "complex"}


def test_reachable_goals_come_from_the_clearance_map(tmp_path: Path) -> None:
    valid, note = reachable_cells(TableConfig(), SceneConfig(), tmp_path)
    assert valid is not None and valid.shape == (9, 15) and 2 <= valid.sum() < valid.size
    assert "clearance map" in note
    settings = EvalSettings(tasks=("complex",), trials=10)
    ev = Evaluator(settings, valid=valid, arm=arm_model())
    for trial in range(10):
        for goal in ev.scenario("complex", trial).goals:
            assert valid[ev.grid.cell_of(goal.xy)]
    result = ev.run_trial("GYR", "complex", 0)
    assert valid[ev.grid.cell_of(result.placed_xy)]


def test_cli_writes_json_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out.json"
    plots = tmp_path / "plots"
    code = cli(["--configs", "G,GYR", "--tasks", "simple", "--trials", "3", "--goals", "all",
                "--person", "differs,p_refer=0.7", "--json", str(out), "--plots", str(plots)])
    assert code == 0
    captured = capsys.readouterr()
    assert captured.out.splitlines()[0].startswith("task")
    assert "3/6" in captured.err or "6/6" in captured.err
    doc = json.loads(out.read_text())
    assert set(doc) >= {"profile", "horizon", "width", "person", "results"}
    assert doc["person"]["point_sigma"] == 0.18 and doc["person"]["p_refer"] == 0.7
    assert [r["config"] for r in doc["results"]] == ["G", "GYR"]
    for r in doc["results"]:
        assert r["trials"] == 3 and r["task"] == "simple"
        for key in ("success", "error_cm", "time_s", "steps"):
            assert set(r[key]) == {"mean", "low", "high"}
            assert r[key]["low"] <= r[key]["mean"] <= r[key]["high"]
        assert 0.0 <= r["success"]["mean"] <= 1.0
        assert [t["trial"] for t in r["per_trial"]] == [0, 1, 2]
        assert r["success"]["mean"] == sum(t["success"] for t in r["per_trial"]) / 3
    for name in ("error_histogram.png", "error_by_config.png", "error_vs_steps.png"):
        data = (plots / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--configs", "G,XY"], "configs"),
        (["--tasks", "hard"], "tasks"),
        (["--trials", "0"], "trials"),
        (["--person", "p_pointing=0.5"], "person.p_pointing"),
        (["--person", "p_point=2"], "person.p_point"),
        (["--goal-jitter", "3"], "goal_jitter"),
    ],
)
def test_cli_bad_input_exits_2_naming_the_field(
    args: list[str], names: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "never.json"
    assert cli([*args, "--json", str(out)]) == 2
    assert names in capsys.readouterr().err
    assert not out.exists()


def test_goal_jitter_moves_goals_off_the_centres() -> None:
    centred = Evaluator(EvalSettings(trials=5))
    jittered = Evaluator(EvalSettings(trials=5, goal_jitter=1.0))
    offsets = []
    for trial in range(5):
        for ev, off in ((centred, False), (jittered, True)):
            goal = ev.scenario("simple", trial).goals[0].xy
            d = math.dist(goal, ev.grid.center(ev.grid.cell_of(goal)))
            if off:
                offsets.append(d)
            else:
                assert d < 1e-9
    assert np.mean(offsets) > 0.01


def test_runtime_outcomes_become_the_same_metrics() -> None:
    from placemate.app.eval_runtime import result_of
    from placemate.app.trials import TrialJob, TrialOutcome
    from placemate.runtime.messages import Action, TrialEvent

    ev = Evaluator(EvalSettings(tasks=("complex",), trials=1))
    scenario = ev.scenario("complex", 0)
    goal = scenario.goals[-1].xy
    job = TrialJob(7, "GYR", "complex", scenario)
    near = (goal[0] + 0.03, goal[1] + 0.04)
    placed = result_of(TrialOutcome(job, TrialEvent(7, "placed", 9, near, 2.5)), ev.grid.ade, 10.0)
    assert placed.placed and placed.success and placed.steps == 9
    assert placed.error_cm == pytest.approx(5.0) and placed.time_s == pytest.approx(25.0)
    far = (goal[0] + 0.3, goal[1])
    missed = result_of(TrialOutcome(job, TrialEvent(7, "placed", 4, far, 1.0)), ev.grid.ade, 1.0)
    assert missed.placed and not missed.success and missed.error_cm == pytest.approx(30.0)
    actions = [Action(7, k, "wait", None, None, None) for k in range(3)]
    lost = result_of(TrialOutcome(job, None, actions, wall_s=4.0), ev.grid.ade, 10.0)
    assert not lost.placed and not lost.success and math.isnan(lost.error_cm)
    assert lost.steps == 3 and lost.time_s == pytest.approx(40.0)


def test_runtime_settings_reach_the_planner_and_arm(tmp_path: Path) -> None:
    from placemate.app.eval_runtime import runtime_sets
    from placemate.runtime.config import load_deploy

    path = tmp_path / "deploy.toml"
    path.write_text('[processes.planner]\n\n[processes.arm]\ndriver = "file"\n\n'
                    '[processes.speech]\ndriver = "sim"\ndelay = 0.2\n')
    deploy = load_deploy(str(path), [])
    sets = runtime_sets(EvalSettings(profile="paper", horizon=3, seed=5, step_period=2.0),
                        deploy, 4.0, reachable_only=True)
    assert "processes.planner.profile=paper" in sets and "processes.planner.horizon=3" in sets
    assert "processes.planner.seed=5" in sets and "processes.planner.step_period=0.5" in sets
    assert "processes.planner.reachable_only=true" in sets
    assert "processes.arm.time_scale=4.0" in sets
    assert "processes.speech.delay=0.05" in sets  # the sim speaker's only clock
    assert not any(s.startswith("processes.face") for s in sets)
    applied = load_deploy(str(path), sets)  # every override names a real key
    assert applied.processes["planner"].options.profile == "paper"
